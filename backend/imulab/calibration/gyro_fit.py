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

from imulab.calibration import priors
from imulab.calibration.poses import PoseStats
from imulab.calibration.thermal import (
    GYRO_LINEAR_SIGMA_DPS_PER_C,
    SIGNIFICANT,
    ThermalDesign,
    bias_at,
)
from imulab.data.sweep_csv import SweepData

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
    thermal: ThermalDesign | None = None
    thermal_coeffs: Arr | None = None  # (order, 3) °/s/°C^k
    thermal_std: Arr | None = None

    def bias_at(self, temp_c: Arr) -> Arr:
        """(n, 3) the bias at each temperature (°C), °/s."""
        return bias_at(self.bias, self.thermal, self.thermal_coeffs, temp_c)


def _bayes_linear(
    X: Arr, y: Arr, sigma: float | Arr, prior_mean: Arr, prior_sigma: Arr
) -> tuple[Arr, Arr]:
    """Posterior mean and covariance of β in y = X β + ε, ε ~ N(0, σ²), β ~ N(μ, diag(s²))."""
    w = 1.0 / np.broadcast_to(np.asarray(sigma, dtype=float), y.shape) ** 2
    info = (X.T * w) @ X + np.diag(1.0 / prior_sigma**2)
    cov = np.linalg.inv(info)
    mean = cov @ ((X.T * w) @ y + prior_mean / prior_sigma**2)
    return np.asarray(mean, dtype=float), np.asarray(cov, dtype=float)


@dataclass(frozen=True)
class GyroStatic:
    """The static poses' part of the model: bias (+ its temperature polynomial) and K."""

    bias: Arr
    bias_std: Arr
    K: Arr
    K_std: Arr
    thermal: ThermalDesign | None
    thermal_coeffs: Arr  # (order, 3)
    thermal_std: Arr

    def bias_at(self, temp_c: Arr) -> Arr:
        return bias_at(self.bias, self.thermal, self.thermal_coeffs, temp_c)


def fit_gyro_static(
    stats: PoseStats, acc_cal: Arr, thermal: ThermalDesign | None = None, lower: bool = True
) -> GyroStatic:
    """Bias, its temperature polynomial (where `thermal` says) and K from per-pose mean rates
    and calibrated acceleration (g). With `lower`, an order whose highest coefficients the
    data do not show (all within SIGNIFICANT σ of 0) is lowered, down to 1."""
    order = thermal.order if thermal is not None else 0
    powers = thermal.powers(stats.temp_c) if thermal is not None else np.zeros((len(stats), 0))
    X = np.column_stack([np.ones(len(stats)), acc_cal, powers])
    sigma = stats.mean_sigma(stats.gyro_noise_dps)
    prior_mean = np.zeros(4 + order)
    thermal_sigma = (
        thermal.prior_sigma(GYRO_LINEAR_SIGMA_DPS_PER_C) if thermal is not None else np.zeros(0)
    )
    prior_sigma = np.array(
        [priors.GYRO_BIAS_SIGMA_DPS, *[priors.GYRO_G_SENSITIVITY_SIGMA] * 3, *thermal_sigma]
    )
    coef, coef_std = np.zeros((3, 4 + order)), np.zeros((3, 4 + order))
    for axis in range(3):
        mean, cov = _bayes_linear(X, stats.gyro_dps[:, axis], sigma, prior_mean, prior_sigma)
        coef[axis], coef_std[axis] = mean, np.sqrt(np.diag(cov))
    if thermal is not None and order > 1 and lower:
        top = np.abs(coef[:, -1] / coef_std[:, -1])
        if top.max() < SIGNIFICANT:
            return fit_gyro_static(stats, acc_cal, thermal.lower())
    return GyroStatic(
        bias=coef[:, 0],
        bias_std=coef_std[:, 0],
        K=coef[:, 1:4],
        K_std=coef_std[:, 1:4],
        thermal=thermal,
        thermal_coeffs=coef[:, 4:].T,
        thermal_std=coef_std[:, 4:].T,
    )


def unwrapped_rotvec_deg(dR: Arr, near_deg: Arr) -> Arr:
    """(n, 3) each rotation dR[k] as the rotation vector (deg) of the turn nearest near_deg[k].

    A rotation matrix knows its angle only modulo 360°: scipy's rotation vector is the turn
    of at most 180°, but a joint that turns 240° one way ends where a 120° turn the other way
    would. A single joint's turn about its axis n by φ is equally φ n + 360° k n; the k whose
    vector is nearest the gyroscope's own integral (within a few % of the truth) is the turn
    the rig made."""
    theta = np.degrees(Rotation.from_matrix(dR).as_rotvec())
    angle = np.linalg.norm(theta, axis=1, keepdims=True)
    axis = theta / np.where(angle > 0, angle, 1.0)
    turns = np.array([-2.0, -1.0, 0.0, 1.0, 2.0])
    options = theta[:, None, :] + 360.0 * turns[None, :, None] * axis[:, None, :]
    best = np.argmin(np.linalg.norm(options - near_deg[:, None, :], axis=2), axis=1)
    return np.asarray(options[np.arange(len(theta)), best], dtype=np.float64)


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
    thermal: ThermalDesign | None = None,
    lower_unseen_orders: bool = True,
    joint_gain_std: float = 0.0,
) -> GyroSolution:
    """The whole gyroscope model.

    acc_cal_of: calibrated acceleration per static pose (stats order); acc_cal_rows: the
    same for every row of `data`; R_world_imu: the rig's IMU orientation per pose index;
    thermal: the bias's temperature polynomial to fit (its order may come down);
    joint_gain_std: σ of the joints' gains (the rig fit's): each move's rotation is the
    joint's turn times its gain, so that σ is a floor under the matrix's diagonal.
    """
    static = fit_gyro_static(stats, acc_cal_of, thermal, lower_unseen_orders)
    bias, bias_std, K, K_std = static.bias, static.bias_std, static.K, static.K_std
    bias_rows = static.bias_at(data.temp_c)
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
        rate = data.gyro_dps[rows] - bias_rows[rows] - acc_cal_rows[rows] @ K.T
        W.append(np.sum(rate[1:] * np.diff(data.t[rows])[:, None], axis=0))
        dR.append(R_world_imu[p_a].T @ R_world_imu[p_b])
    theta = unwrapped_rotvec_deg(np.array(dR), np.array(W)) if dR else np.zeros((0, 3))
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
        floor = np.radians(joint_noise_deg) * (1 - np.eye(3)) + joint_gain_std * np.eye(3)
        M_std = np.sqrt(M_std**2 + floor**2)
        residual_deg = sigma
    else:
        notes.append(
            f"gyroscope: {len(W)} single-joint rotations between poses were recorded "
            f"(at least {MIN_MOVES} are needed), so its scale and misalignment stay at the "
            "datasheet values (±3 %, ±2 %): record the moves (pose = -1 rows) to fit them"
        )
    return GyroSolution(
        bias,
        bias_std,
        M,
        M_std,
        M @ K,
        np.abs(M) @ K_std,
        len(W),
        residual_deg,
        notes,
        static.thermal,
        static.thermal_coeffs,
        static.thermal_std,
    )
