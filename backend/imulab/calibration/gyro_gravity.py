"""Gyroscope scale and misalignment without a rig, from the still intervals (imu_tk's way).

Between two still intervals the body turns by the integral of its rate. Turning the
gravity direction seen in the first interval by that rotation must give the direction seen
in the second; the gyroscope matrix M in ω = M (raw − b) is what makes it so. A turn about
the vertical leaves gravity alone and says nothing: only tilting motions count.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from imulab.calibration.gyro_fit import moves
from imulab.calibration.poses import PoseStats
from imulab.data.sweep_csv import SweepData
from imulab.so3 import compose_in_order, matrices_from_rotvecs

Arr = NDArray[np.float64]
MIN_TILT_DEG = 5.0  # a transition that changes gravity's direction less says little
MIN_TRANSITIONS = 6


@dataclass(frozen=True)
class GravityGyroFit:
    matrix: Arr
    matrix_std: Arr
    residual_deg: float
    transitions: int


def fit_gyro_from_gravity(
    data: SweepData, stats: PoseStats, acc_cal: Arr, bias: Arr
) -> GravityGyroFit | None:
    """M from the transitions between still intervals, or None with too few tilting ones.

    acc_cal: calibrated acceleration per pose (stats order).
    """
    index = {int(p): i for i, p in enumerate(stats.pose)}
    up = acc_cal / np.linalg.norm(acc_cal, axis=1, keepdims=True)
    steps, starts, ends = [], [], []
    for p_a, p_b, rows in moves(data):
        a, b = up[index[p_a]], up[index[p_b]]
        if np.degrees(np.arccos(np.clip(a @ b, -1, 1))) < MIN_TILT_DEG:
            continue
        dt = np.diff(data.t[rows])[:, None]
        steps.append((data.gyro_dps[rows][1:] - bias) * dt)  # deg per line, raw axes
        starts.append(a)
        ends.append(b)
    if len(steps) < MIN_TRANSITIONS:
        return None
    length = max(len(s) for s in steps)
    padded = np.zeros((length, len(steps), 3))  # zero steps after a transition ends
    for k, s in enumerate(steps):
        padded[: len(s), k] = s
    g_start, g_end = np.array(starts), np.array(ends)

    def residuals(p: Arr) -> Arr:
        M = p.reshape(3, 3)
        R = compose_in_order(matrices_from_rotvecs(np.radians(padded @ M.T)))  # (K, 3, 3)
        # gravity is fixed in the world: in the turned body it reads Rᵀ g
        return (np.einsum("kji,kj->ki", R, g_start) - g_end).ravel()

    result = least_squares(residuals, np.eye(3).ravel(), method="lm")
    dof = max(1, result.fun.size - 9)
    sigma2 = float(result.fun @ result.fun) / dof
    cov = np.linalg.inv(result.jac.T @ result.jac + 1e-12 * np.eye(9)) * sigma2
    return GravityGyroFit(
        matrix=result.x.reshape(3, 3),
        matrix_std=np.sqrt(np.clip(np.diag(cov), 0, None)).reshape(3, 3),
        residual_deg=float(np.degrees(np.sqrt(sigma2))),
        transitions=len(steps),
    )
