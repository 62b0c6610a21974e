"""Gyroscope: bias and g-sensitivity from the static poses, scale and misalignment from the
rotations between poses.

Model (contract): ω = M_g (raw − b_g) − G acc, written here as ω = M_g (raw − b_g − K acc)
with G = M_g K. At rest ω = 0, so each pose's mean raw rate is b_g + K acc (linear).
Between two poses the rig turns the IMU by a rotation the kinematics know; for a move of
one joint (a fixed axis in the IMU frame) the integral of ω over the move is that
rotation's vector θ, so θ = M_g ∫ (raw − b_g − K acc) dt, linear in M_g.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from imulab.acquisition.sweep_csv import SweepData
from imulab.calibration import priors
from imulab.calibration.poses import PoseStats

Arr = NDArray[np.float64]
MIN_MOVE_DEG = 2.0
MAX_OTHER_JOINT_DEG = 0.5  # a move of one joint only: its axis is fixed in the IMU frame
MIN_MOVES = 12


@dataclass(frozen=True)
class GyroSolution:
    bias: Arr
    bias_std: Arr
    matrix: Arr
    matrix_std: Arr
    g_sensitivity: Arr
    g_sensitivity_std: Arr
    moves_used: int
    move_residual_deg: float | None
    notes: list[str]


def _bayes_linear(
    X: Arr, y: Arr, sigma: float | Arr, prior_mean: Arr, prior_sigma: Arr
) -> tuple[Arr, Arr]:
    """Posterior mean and covariance of β in y = X β + ε, ε ~ N(0, σ²), β ~ N(μ, diag(s²))."""
    w = 1.0 / np.broadcast_to(np.asarray(sigma, dtype=float), y.shape) ** 2
    info = (X.T * w) @ X + np.diag(1.0 / prior_sigma**2)
    cov = np.linalg.inv(info)
    mean = cov @ ((X.T * w) @ y + prior_mean / prior_sigma**2)
    return np.asarray(mean, dtype=float), np.asarray(cov, dtype=float)


def fit_gyro_static(stats: PoseStats, acc_cal: Arr) -> tuple[Arr, Arr, Arr, Arr]:
    """(bias, bias_std, K, K_std) from per-pose mean rates and calibrated acceleration (g)."""
    X = np.column_stack([np.ones(len(stats)), acc_cal])
    sigma = stats.mean_sigma(stats.gyro_noise_dps)
    prior_mean = np.zeros(4)
    prior_sigma = np.array([priors.GYRO_BIAS_SIGMA_DPS, *[priors.GYRO_G_SENSITIVITY_SIGMA] * 3])
    bias, bias_std = np.zeros(3), np.zeros(3)
    K, K_std = np.zeros((3, 3)), np.zeros((3, 3))
    for axis in range(3):
        mean, cov = _bayes_linear(X, stats.gyro_dps[:, axis], sigma, prior_mean, prior_sigma)
        std = np.sqrt(np.diag(cov))
        bias[axis], bias_std[axis] = mean[0], std[0]
        K[axis], K_std[axis] = mean[1:], std[1:]
    return bias, bias_std, K, K_std


def moves(data: SweepData) -> list[tuple[int, int, slice]]:
    """(pose before, pose after, rows from the last static sample before to the first after)."""
    pose = data.pose
    edges = np.flatnonzero(np.diff(pose) != 0) + 1
    starts = np.concatenate([[0], edges])
    ends = np.concatenate([edges, [len(pose)]])
    runs = list(zip(pose[starts], starts, ends, strict=True))
    moves = []
    for (p_a, _, end_a), (p_mid, _, _), (p_b, start_b, _) in zip(
        runs, runs[1:], runs[2:], strict=False
    ):
        if p_a >= 0 and p_mid == -1 and p_b >= 0 and data.mount[end_a - 1] == data.mount[start_b]:
            moves.append((int(p_a), int(p_b), slice(end_a - 1, start_b + 1)))
    return moves


def fit_gyro(
    data: SweepData,
    stats: PoseStats,
    acc_cal_of: Arr,
    acc_cal_rows: Arr,
    R_world_imu: dict[int, Arr],
    joint_noise_deg: float,
) -> GyroSolution:
    """The whole gyroscope model.

    acc_cal_of: calibrated acceleration per static pose (stats order); acc_cal_rows: the
    same for every row of `data`; R_world_imu: the rig's IMU orientation per pose index.
    """
    bias, bias_std, K, K_std = fit_gyro_static(stats, acc_cal_of)
    notes: list[str] = []
    index = {int(p): i for i, p in enumerate(stats.pose)}
    W, dR = [], []
    for p_a, p_b, rows in moves(data):
        dq = np.abs(stats.q_deg[index[p_b]] - stats.q_deg[index[p_a]])
        if min(dq) > MAX_OTHER_JOINT_DEG or max(dq) < MIN_MOVE_DEG:
            continue
        # Each line carries the mean rate since the previous one (the firmware averages),
        # so the rotation is the sum of rate × interval over the lines after the last
        # static sample of the first pose.
        rate = data.gyro_dps[rows] - bias - acc_cal_rows[rows] @ K.T
        W.append(np.sum(rate[1:] * np.diff(data.t[rows])[:, None], axis=0))
        dR.append(R_world_imu[p_a].T @ R_world_imu[p_b])
    theta = np.degrees(Rotation.from_matrix(np.array(dR)).as_rotvec()) if dR else np.zeros((0, 3))
    M = np.eye(3)
    M_std = np.where(np.eye(3) == 1, priors.GYRO_SCALE_SIGMA, priors.GYRO_CROSS_SIGMA)
    residual_deg: float | None = None
    if len(W) >= MIN_MOVES:
        Wm, Th = np.array(W), np.array(theta)
        sigma = 0.5  # deg per move to start; re-estimated from the residuals
        for _ in range(2):
            rows_fit = [
                _bayes_linear(Wm, Th[:, i], sigma, np.eye(3)[i], M_std[i]) for i in range(3)
            ]
            M = np.array([m for m, _ in rows_fit])
            resid = Th - Wm @ M.T
            sigma = float(np.sqrt(np.mean(resid**2)))
        M_std = np.array([np.sqrt(np.diag(c)) for _, c in rows_fit])
        # The rotation axes in the IMU frame are known only as well as the joint angles,
        # and that error (gear play, offsets) is shared by many moves instead of averaging
        # out: it is a floor under the misalignment terms' uncertainty.
        floor = np.radians(joint_noise_deg) * (1 - np.eye(3))
        M_std = np.sqrt(M_std**2 + floor**2)
        residual_deg = sigma
    else:
        notes.append(
            f"gyroscope: {len(W)} single-joint rotations between poses were recorded "
            f"(at least {MIN_MOVES} are needed), so its scale and misalignment stay at the "
            "datasheet values (±3 %, ±2 %): record the moves (pose = -1 rows) to fit them"
        )
    return GyroSolution(
        bias, bias_std, M, M_std, M @ K, np.abs(M) @ K_std, len(W), residual_deg, notes
    )
