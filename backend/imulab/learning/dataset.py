"""Training data: static samples as inputs, measured joint angles as targets, split by pose.

The samples of one pose are near copies of each other, so a split by sample would test on
the training set; poses are shuffled (seeded) and dealt to train / validation / test.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from imulab.calibration.contract import Calibration
from imulab.calibration.poses import FitError
from imulab.data.sweep_csv import SweepData

Arr = NDArray[np.float64]
Inputs = Literal["raw", "calibrated"]
MIN_POSES = 20


@dataclass(frozen=True)
class Split:
    train: NDArray[np.bool_]
    validation: NDArray[np.bool_]
    test: NDArray[np.bool_]


def static_rows(data: SweepData) -> SweepData:
    """Only the static samples (the targets are known there)."""
    keep = data.pose >= 0
    if not data.has_joint_angles:
        raise FitError(f"{data.source} has no joint angles (q1, q2) to learn from")
    if not data.has_magnetometer:
        raise FitError(f"{data.source} has no magnetometer: q1 cannot be learned without it")
    return data.select(keep)


def features(data: SweepData, inputs: Inputs, cal: Calibration | None) -> Arr:
    """(n, 9) network inputs: acc, gyro, mag, raw or calibrated."""
    if inputs == "raw":
        return np.hstack([data.acc_g, data.gyro_dps, data.mag_uT])
    if cal is None:
        raise FitError("calibrated inputs need a calibration (--calibration cal.json)")
    return np.hstack(cal.apply(data.acc_g, data.gyro_dps, data.mag_uT, data.temp_c))


def split_by_pose(
    data: SweepData, seed: int, validation: float = 0.15, test: float = 0.15
) -> Split:
    """Masks over rows; every pose's samples go to one part only."""
    poses = np.unique(data.pose)
    if len(poses) < MIN_POSES:
        raise FitError(
            f"{data.source} has {len(poses)} poses; training needs at least "
            f"{MIN_POSES} to hold some out honestly"
        )
    order = np.random.default_rng(seed).permutation(poses)
    n_val, n_test = max(1, round(validation * len(poses))), max(1, round(test * len(poses)))
    val_poses, test_poses = order[:n_val], order[n_val : n_val + n_test]
    is_val, is_test = np.isin(data.pose, val_poses), np.isin(data.pose, test_poses)
    return Split(train=~(is_val | is_test), validation=is_val, test=is_test)
