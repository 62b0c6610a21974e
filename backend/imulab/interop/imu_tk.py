"""imu_tk's capture files (acc.mat, gyro.mat) to the sweep CSV.

imu_tk (Tedaldi et al., ICRA 2014) stores each sensor as text, four columns per row: time
[s], x, y, z in raw unsigned 16-bit counts. The counts are converted with nominal figures
only (zero at mid-scale; the sensitivities are options), and the still intervals become
poses. There is no magnetometer and no rig: those columns stay empty.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from imulab.acquisition.sweep_csv import Row, SweepCsvError, SweepData
from imulab.calibration.static_detection import label_poses

Arr = NDArray[np.float64]


@dataclass(frozen=True)
class CountsToUnits:
    """Nominal conversion of unsigned 16-bit counts."""

    zero_counts: float = 32768.0
    acc_counts_per_g: float = 4096.0  # an Xsens MTx: ±5 g over the ADC's 16 bits ≈ 4100
    gyro_counts_per_dps: float = 109.2  # ±300 °/s over 16 bits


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


def import_imu_tk(
    acc_path: str | Path, gyro_path: str | Path, units: CountsToUnits = CountsToUnits()
) -> list[Row]:
    """Sweep rows (COLUMNS order) from imu_tk's two files, sampled at the same times."""
    acc = _read_matrix(acc_path, "accelerometer")
    gyro = _read_matrix(gyro_path, "gyroscope")
    if len(acc) != len(gyro) or not np.allclose(acc[:, 0], gyro[:, 0]):
        raise SweepCsvError(
            "the accelerometer and gyroscope files are not sampled at the same "
            "times (imu_tk writes them row for row)"
        )
    t = acc[:, 0] - acc[0, 0]
    acc_g = (acc[:, 1:] - units.zero_counts) / units.acc_counts_per_g
    gyro_dps = (gyro[:, 1:] - units.zero_counts) / units.gyro_counts_per_dps
    pose = label_poses(t, acc_g, gyro_dps)
    return SweepData.without_rig(t, pose, acc_g, gyro_dps, str(acc_path)).rows()
