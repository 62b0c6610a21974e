"""An error-state Kalman filter of orientation and gyroscope bias, driven by the IMU's noise.

Nominal state: q, the unit quaternion (w, x, y, z) of R_world_imu, and the gyro bias b (°/s).
Error state (6): δθ, a small rotation on the body side (R = R̂ Exp(δθ)), and δb. Per sample:

    predict   R̂ ← R̂ Exp((ω − b) dt);  F = [[Exp((ω − b) dt)ᵀ, −I dt], [0, I]]
              Q = gyro noise (σ_g dt)² + its calibration's scale error (σ_s |ω| dt)², and the
              bias's random walk σ_w² dt
    update    gravity: z = a/|a|, h = R̂ᵀ e_z, H = [[h]×, 0]; the field likewise with the
              world field's direction, each with its measurement noise (the sensor's per-sample
              σ over the vector's length)

Each update is gated by its innovation (χ², 3 dof, 99.9 %): linear acceleration and magnetic
disturbances are rejected rather than believed. `sigma_deg` is the orientation's 1σ (the RMS
of the three error angles' σ) from the covariance. The world frame is whatever the references
are given in: the rig's, with the field the full fit found.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from imulab.fusion.triad import triad
from imulab.so3 import exp_rotvec, skew, wxyz_from_one_matrix

Arr = NDArray[np.float64]
G_MPS2 = 9.80665
GATE_CHI2 = 16.27  # χ²(3) at 99.9 %
UP = np.array([0.0, 0.0, 1.0])
RESTART_AFTER = 300  # gravity rejected this many samples in a row at 1 g: start again


@dataclass(frozen=True)
class EskfNoise:
    """Per-sample 1σ of the calibrated readings, and what the filter allows beyond them."""

    acc_g: float = 0.002
    gyro_dps: float = 0.065
    mag_uT: float = 0.3
    gyro_scale: float = 0.005  # the gyroscope calibration's scale and misalignment error
    bias_walk_dps: float = 1e-3  # °/s/√s: the gyro bias's random walk
    linear_acc_g: float = 0.003  # accelerations the turn rate does not tell
    lever_arm_m: float = 0.1  # how far the IMU may sit from the axes: ω² r of centripetal
    mag_model_uT: float = 0.5  # what the field model leaves (the rig's field, the site)
    initial_deg: float = 2.0
    initial_bias_dps: float = 0.05
    acc_norm_tolerance: float = 0.1  # gravity only near 1 g (before the gate)
    mag_norm_tolerance: float = 0.1  # the field only near its magnitude


@dataclass
class EskfFilter:
    """Feed calibrated samples in order; `q` is the current R_world_imu, `sigma_deg` its 1σ."""

    field_world: Arr  # µT, the Earth field in the world frame
    noise: EskfNoise = field(default_factory=EskfNoise)
    R: Arr = field(default_factory=lambda: np.eye(3))  # R_world_imu
    bias_dps: Arr = field(default_factory=lambda: np.zeros(3))
    P: Arr = field(default_factory=lambda: np.zeros((6, 6)))
    initialised: bool = False
    acc_rejected: int = 0
    mag_rejected: int = 0
    _rejected_in_a_row: int = 0

    def __post_init__(self) -> None:
        self._field_norm = float(np.linalg.norm(self.field_world))
        self._field_dir = np.asarray(self.field_world, dtype=float) / self._field_norm

    @property
    def q(self) -> Arr:
        return wxyz_from_one_matrix(self.R)

    @property
    def sigma_deg(self) -> float:
        return float(np.degrees(np.sqrt(np.trace(self.P[:3, :3]))))

    def _start(self, acc: Arr, mag: Arr) -> None:
        n = self.noise
        self.R = triad(acc, mag, UP, self._field_dir)
        self.P = np.diag(
            [np.radians(n.initial_deg) ** 2] * 3 + [np.radians(n.initial_bias_dps) ** 2] * 3
        )
        self.initialised = True
        self._rejected_in_a_row = 0

    def update(self, gyro_dps: Arr, acc_g: Arr, mag_uT: Arr, dt_s: float) -> Arr:
        """One step; returns q (w, x, y, z) of R_world_imu."""
        n = self.noise
        acc_norm = float(np.linalg.norm(acc_g))
        near_1g = abs(acc_norm - 1.0) <= n.acc_norm_tolerance
        if not self.initialised:
            if near_1g:  # start from TRIAD on the first sample that looks like gravity alone
                self._start(acc_g, mag_uT)
            return self.q
        omega = np.radians(np.asarray(gyro_dps) - self.bias_dps)
        self._predict(omega, dt_s)
        if near_1g:
            centripetal_g = n.lever_arm_m * float(omega @ omega) / G_MPS2
            sigma = float(np.linalg.norm([n.acc_g, n.linear_acc_g, centripetal_g])) / acc_norm
            if self._correct(acc_g / acc_norm, UP, sigma):
                self._rejected_in_a_row = 0
            else:
                self.acc_rejected += 1
                self._rejected_in_a_row += 1
                if self._rejected_in_a_row >= RESTART_AFTER:  # lost: start again from TRIAD
                    self._start(acc_g, mag_uT)
        mag_norm = float(np.linalg.norm(mag_uT))
        usable = abs(mag_norm / self._field_norm - 1.0) <= n.mag_norm_tolerance
        sigma_m = np.hypot(n.mag_uT, n.mag_model_uT) / max(mag_norm, 1e-9)
        if not (usable and self._correct(mag_uT / mag_norm, self._field_dir, sigma_m)):
            self.mag_rejected += 1
        return self.q

    def _predict(self, omega_rad: Arr, dt: float) -> None:
        n = self.noise
        step = exp_rotvec(omega_rad * dt)
        self.R = self.R @ step
        F = np.eye(6)
        F[:3, :3] = step.T
        F[:3, 3:] = -np.eye(3) * dt
        rate = float(np.linalg.norm(omega_rad))
        q_theta = (np.radians(n.gyro_dps) * dt) ** 2 + (n.gyro_scale * rate * dt) ** 2
        q_bias = np.radians(n.bias_walk_dps) ** 2 * dt
        Q = np.diag([q_theta] * 3 + [q_bias] * 3)
        self.P = F @ self.P @ F.T + Q

    def _correct(self, measured: Arr, reference_world: Arr, sigma: float) -> bool:
        """One unit-vector update; False (nothing changed) where the gate rejects it."""
        predicted = self.R.T @ reference_world
        H = np.zeros((3, 6))
        H[:, :3] = skew(predicted)
        y = measured - predicted
        S = H @ self.P @ H.T + sigma**2 * np.eye(3)
        # the radial direction carries no orientation: project it out before the χ² test
        S += np.outer(predicted, predicted)
        S_inv = np.linalg.inv(S)
        if float(y @ S_inv @ y) > GATE_CHI2:
            return False
        K = self.P @ H.T @ S_inv
        dx = K @ y
        self.R = self.R @ exp_rotvec(dx[:3])
        self.bias_dps = self.bias_dps + np.degrees(dx[3:])
        I_KH = np.eye(6) - K @ H
        self.P = I_KH @ self.P @ I_KH.T + sigma**2 * K @ K.T
        self.P = (self.P + self.P.T) / 2
        return True
