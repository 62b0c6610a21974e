"""imu_tk's capture files (acc.mat, gyro.mat) to the sweep CSV.

imu_tk (Tedaldi et al., ICRA 2014) stores each sensor as text, four columns per row: time
[s], x, y, z — in raw unsigned 16-bit counts (its own Xsens sample) or, as the forks that
record from ROS write them, in m/s² and rad/s with Unix-epoch stamps. The units are found
from the data (`imulab.interop.units`) unless given; counts are converted with nominal
figures only (zero at mid-scale; the sensitivities are options). The still intervals become
poses. There is no magnetometer and no rig: those columns stay empty.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from imulab.calibration.static_detection import label_poses
from imulab.data.sweep_csv import Row, SweepCsvError, SweepData
from imulab.interop.unit_choices import CountsToUnits
from imulab.interop.units import Units, detect_units, to_g_and_dps, uniform_times

Arr = NDArray[np.float64]
NOMINAL_COUNTS = CountsToUnits()


def _read_matrix(path: str | Path, what: str) -> Arr:
    try:
        data = np.loadtxt(path, ndmin=2)
    except OSError as exc:
        raise SweepCsvError(f"cannot read {what} file {path}: {exc.strerror}") from exc
    except ValueError as exc:
        raise SweepCsvError(f"{what} file {path} is not a numeric table: {exc}") from exc
    if data.shape[1] != 4 or len(data) == 0:
        raise SweepCsvError(
            f"{what} file {path} must have 4 columns (t, x, y, z); it has {data.shape[1]}"
        )
    if not np.isfinite(data).all():
        raise SweepCsvError(f"{what} file {path} holds NaN or infinite values")
    return data


@dataclass(frozen=True)
class Imported:
    rows: list[Row]
    units: Units
    notes: list[str]  # what the import found and did, for the operator


def read_imu_tk(
    acc_path: str | Path,
    gyro_path: str | Path,
    counts: CountsToUnits = NOMINAL_COUNTS,
    units: Units | None = None,
) -> Imported:
    """Sweep rows (COLUMNS order) from imu_tk's two files, sampled at the same times;
    `units` None finds them from the data."""
    acc = _read_matrix(acc_path, "accelerometer")
    gyro = _read_matrix(gyro_path, "gyroscope")
    if len(acc) != len(gyro) or not np.allclose(acc[:, 0], gyro[:, 0]):
        raise SweepCsvError(
            "the accelerometer and gyroscope files are not sampled at the same "
            "times (imu_tk writes them row for row)"
        )
    t, timing = uniform_times(acc[:, 0])
    units = units or detect_units(t, acc[:, 1:], gyro[:, 1:])
    acc_g, gyro_dps = to_g_and_dps(
        acc[:, 1:], gyro[:, 1:], units, counts.acc_counts_per_g, counts.gyro_counts_per_dps
    )
    pose = label_poses(t, acc_g, gyro_dps)
    notes = [f"units: accelerometer {units.acc}, gyroscope {units.gyro} ({units.found})"]
    notes += [timing] if timing else []
    rows = SweepData.without_rig(t, pose, acc_g, gyro_dps, str(acc_path)).rows()
    return Imported(rows, units, notes)


def import_imu_tk(
    acc_path: str | Path, gyro_path: str | Path, counts: CountsToUnits = NOMINAL_COUNTS
) -> list[Row]:
    """Sweep rows from imu_tk's two files, their units found from the data."""
    return read_imu_tk(acc_path, gyro_path, counts).rows
