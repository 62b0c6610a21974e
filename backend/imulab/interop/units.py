"""What units another tool's capture is in, found from the data itself.

imu_tk's file layout (time, x, y, z per row) is written in raw unsigned 16-bit counts (its
Xsens sample) and in SI units (m/s², rad/s) by the forks that record from ROS. At rest an
accelerometer reads gravity, which tells counts, g and m/s² apart. A gyroscope reads nothing
at rest, so its units are found from motion: between two still intervals the rotation the
gyroscope integrates must turn gravity from the first interval's direction into the next's;
only one of deg/s and rad/s does.

Timestamps: Unix-epoch stamps at 10 ms resolution repeat at 100 Hz; a capture whose stamps
repeat or go back is put on the uniform grid that fits them best.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from imulab.calibration.static_detection import still_intervals
from imulab.data.sweep_csv import SweepCsvError
from imulab.interop.unit_choices import UNIT_CHOICES
from imulab.so3 import compose_in_order, matrices_from_rotvecs

Arr = NDArray[np.float64]
AccUnits = Literal["counts", "g", "m/s2"]
GyroUnits = Literal["counts", "deg/s", "rad/s"]
G_MPS2 = 9.80665
GRAVITY_TOLERANCE = 0.3  # |a| at rest within 30 % of 1 g in a unit: that unit
MIN_TURN_DEG = 10.0  # a transition that turns gravity less says little about the scale
MAX_RESIDUAL_DEG = 15.0  # the right hypothesis predicts the next gravity direction this well


class UnitsError(SweepCsvError):
    """The capture's units cannot be told from the data: the message says what was seen."""


@dataclass(frozen=True)
class Units:
    acc: AccUnits
    gyro: GyroUnits
    found: str  # what the data showed, in words (or "given" when the operator named them)


def parse_units(spec: str) -> Units | None:
    """`--units`: "auto" (None: detect), "counts", or "ACC,GYRO" (e.g. "m/s2,rad/s")."""
    if spec == "auto":
        return None
    if spec == "counts":
        return Units("counts", "counts", "given")
    if spec not in UNIT_CHOICES:
        raise UnitsError(f"--units {spec!r}: one of {', '.join(UNIT_CHOICES)}")
    acc, gyro = spec.split(",")
    return Units(acc, gyro, "given")  # type: ignore[arg-type]


def uniform_times(t_raw: Arr) -> tuple[Arr, str | None]:
    """Seconds from the start; stamps that repeat or go back are replaced by the uniform
    grid that fits them best (and the note says so)."""
    t = t_raw - t_raw[0]
    steps = np.diff(t)
    if len(t) < 3 or (steps > 0).all():
        return t, None
    index = np.arange(len(t))
    slope, offset = np.polyfit(index, t, 1)
    if not slope > 0:
        raise SweepCsvError("the capture's timestamps do not advance")
    grid = offset + slope * index
    repeats = int(np.sum(steps == 0))
    resolution = float(np.min(steps[steps > 0])) if (steps > 0).any() else 0.0
    note = (
        f"timestamps at {resolution * 1000:.3g} ms resolution with {repeats} repeated: put on a "
        f"uniform {1 / slope:.4g} Hz grid"
    )
    return grid - grid[0], note


def _is_unsigned_counts(values: Arr) -> bool:
    return bool(
        np.all(values == np.round(values))
        and values.min() >= 0
        and values.max() <= 65535
        and 16384 < float(np.median(values)) < 49152
    )


def detect_units(t: Arr, acc: Arr, gyro: Arr) -> Units:
    """The capture's units (see the module's doc); UnitsError when it cannot tell."""
    if _is_unsigned_counts(acc) and _is_unsigned_counts(gyro):
        return Units("counts", "counts", "unsigned 16-bit counts around mid-scale")
    still = still_intervals(t, acc, gyro)
    if len(still) < 2:
        raise UnitsError(
            "cannot tell the capture's units: fewer than two still intervals were found (hold "
            "the IMU still between turns), or give --units"
        )
    rest = float(np.median(np.concatenate([np.linalg.norm(acc[s], axis=1) for s in still])))
    if abs(rest - 1.0) < GRAVITY_TOLERANCE:
        acc_units: AccUnits = "g"
    elif abs(rest / G_MPS2 - 1.0) < GRAVITY_TOLERANCE:
        acc_units = "m/s2"
    else:
        raise UnitsError(
            f"cannot tell the accelerometer's units: at rest it reads |a| = {rest:.4g}, "
            "neither ≈ 1 (g) nor ≈ 9.81 (m/s²) nor unsigned 16-bit counts; give --units"
        )
    gyro_units, words = _gyro_units(t, acc, gyro, still)
    unit_name = "g" if acc_units == "g" else "m/s²"
    return Units(acc_units, gyro_units, f"|a| = {rest:.4g} at rest ({unit_name}); {words}")


def _gyro_units(t: Arr, acc: Arr, gyro: Arr, still: list[slice]) -> tuple[GyroUnits, str]:
    """deg/s or rad/s: whichever turns gravity from each still interval into the next."""
    dt = (t[-1] - t[0]) / (len(t) - 1)  # not each stamp's step: stamps may repeat
    bias = np.mean(np.concatenate([gyro[s] for s in still]), axis=0)
    residuals: dict[GyroUnits, list[float]] = {"deg/s": [], "rad/s": []}
    for before, after in itertools.pairwise(still):
        g0 = np.mean(acc[before], axis=0)
        g1 = np.mean(acc[after], axis=0)
        g0, g1 = g0 / np.linalg.norm(g0), g1 / np.linalg.norm(g1)
        if np.degrees(np.arccos(np.clip(g0 @ g1, -1, 1))) < MIN_TURN_DEG:
            continue
        rates = gyro[before.stop - 1 : after.start + 1] - bias
        for units, scale in (("deg/s", np.pi / 180.0), ("rad/s", 1.0)):
            # body-frame increments, in order
            turn = compose_in_order(matrices_from_rotvecs(rates * scale * dt))
            predicted = turn.T @ g0
            residuals[units].append(  # type: ignore[index]
                float(np.degrees(np.arccos(np.clip(predicted @ g1, -1, 1))))
            )
    if len(residuals["deg/s"]) < 2:
        raise UnitsError(
            "cannot tell the gyroscope's units: fewer than two turns between still intervals "
            f"tilt gravity by more than {MIN_TURN_DEG:g}°; give --units"
        )
    median = {u: float(np.median(r)) for u, r in residuals.items()}
    best: GyroUnits = min(median, key=lambda u: median[u])
    other: GyroUnits = "rad/s" if best == "deg/s" else "deg/s"
    if median[best] > MAX_RESIDUAL_DEG or median[other] < 2 * median[best]:
        raise UnitsError(
            "cannot tell the gyroscope's units: integrated as deg/s its turns miss gravity by "
            f"{median['deg/s']:.3g}°, as rad/s by {median['rad/s']:.3g}° (median over "
            f"{len(residuals['deg/s'])} turns); give --units"
        )
    return best, (
        f"the gyroscope's turns match gravity's as {best} ({median[best]:.2g}° off, against "
        f"{median[other]:.3g}° as {other}, over {len(residuals[best])} turns)"
    )


def to_g_and_dps(
    acc: Arr, gyro: Arr, units: Units, acc_counts_per_g: float, gyro_counts_per_dps: float
) -> tuple[Arr, Arr]:
    """The capture in the sweep CSV's units (g, deg/s); counts are unsigned around 32768."""
    if units.acc == "counts":
        acc_g = (acc - 32768.0) / acc_counts_per_g
    else:
        acc_g = acc / G_MPS2 if units.acc == "m/s2" else acc
    if units.gyro == "counts":
        gyro_dps = (gyro - 32768.0) / gyro_counts_per_dps
    else:
        gyro_dps = np.degrees(gyro) if units.gyro == "rad/s" else gyro
    return acc_g, gyro_dps
