"""A Mahony complementary filter on calibrated readings, with gyro bias tracking and
magnetic-disturbance rejection.

State: q, the unit quaternion (w, x, y, z) of R_world_imu, and the gyro bias estimate. Each
step integrates the corrected rate ω + Kp·e + b, where e = Σ measured × predicted over the
reference directions (gravity 'up', and the Earth field when it looks undisturbed), and the
bias integrates Ki·e. The world frame is whatever the references are given in: the rig's,
with the field the full fit found.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from imulab.fusion.triad import triad
from imulab.rig.config import FusionConfig
from imulab.so3 import wxyz_from_matrix

Arr = NDArray[np.float64]


@dataclass(frozen=True)
class MahonyGains:
    """Defaults match the rig config's [fusion] table (FusionConfig)."""

    kp: float = 1.0  # 1/s: how fast gravity and the field pull the estimate
    ki: float = 0.02  # 1/s²: how fast the gyro bias estimate follows
    mag_norm_tolerance: float = 0.1  # reject the field when |m| is off by more than 10 %
    mag_dip_tolerance_deg: float = 5.0  # … or the dip angle by more than 5°
    acc_norm_tolerance: float = 0.1  # trust gravity only when |a| ≈ 1 g

    @classmethod
    def from_config(cls, config: FusionConfig) -> MahonyGains:
        return cls(**config.model_dump(exclude={"filter", "gyro_bias_walk_dps"}))


@dataclass
class MahonyFilter:
    """Feed calibrated samples in order; `q` is the current R_world_imu."""

    field_world: Arr  # µT, the Earth field in the world frame
    gains: MahonyGains = field(default_factory=MahonyGains)
    q: Arr = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    bias_dps: Arr = field(default_factory=lambda: np.zeros(3))
    initialised: bool = False
    mag_rejected: int = 0

    def __post_init__(self) -> None:
        self._field_norm = float(np.linalg.norm(self.field_world))
        self._field_dir = np.asarray(self.field_world) / self._field_norm
        self._dip = float(np.arcsin(-self._field_dir[2]))

    def _rotate_into_body(self, v: tuple[float, float, float]) -> tuple[float, float, float]:
        """R_world_imuᵀ v (a world vector in the IMU frame), by the quaternion directly."""
        w, x, y, z = self.q
        vx, vy, vz = v
        # t = 2 (q_vec × v); v' = v + w t + q_vec × t, for the conjugate rotation (−q_vec)
        tx, ty, tz = 2 * (-y * vz + z * vy), 2 * (-z * vx + x * vz), 2 * (-x * vy + y * vx)
        return (
            vx + w * tx + (-y * tz + z * ty),
            vy + w * ty + (-z * tx + x * tz),
            vz + w * tz + (-x * ty + y * tx),
        )

    def _start(self, acc: Arr, mag: Arr) -> None:
        """First sample: the TRIAD solution, so the filter need not converge from identity."""
        R_world_imu = triad(acc, mag, np.array([0.0, 0.0, 1.0]), self._field_dir)
        self.q = wxyz_from_matrix(R_world_imu)
        self.initialised = True

    def _field_usable(self, mag: Arr, acc: Arr) -> bool:
        g = self.gains
        norm = float(np.linalg.norm(mag))
        if abs(norm / self._field_norm - 1) > g.mag_norm_tolerance:
            return False
        dip = float(np.arcsin(np.clip(-(acc @ mag) / (np.linalg.norm(acc) * norm), -1, 1)))
        return abs(np.degrees(dip - self._dip)) <= g.mag_dip_tolerance_deg

    def update(self, gyro_dps: Arr, acc_g: Arr, mag_uT: Arr, dt_s: float) -> Arr:
        """One step; returns q (w, x, y, z) of R_world_imu."""
        if not self.initialised:
            # start from TRIAD on the first sample that looks like gravity alone
            if abs(float(np.linalg.norm(acc_g)) - 1.0) <= self.gains.acc_norm_tolerance:
                self._start(acc_g, mag_uT)
            return self.q
        ex = ey = ez = 0.0
        ax, ay, az = float(acc_g[0]), float(acc_g[1]), float(acc_g[2])
        acc_norm = math.sqrt(ax * ax + ay * ay + az * az)
        if abs(acc_norm - 1.0) <= self.gains.acc_norm_tolerance:
            ux, uy, uz = self._rotate_into_body((0.0, 0.0, 1.0))
            ax, ay, az = ax / acc_norm, ay / acc_norm, az / acc_norm
            ex, ey, ez = ay * uz - az * uy, az * ux - ax * uz, ax * uy - ay * ux
        if self._field_usable(mag_uT, acc_g):
            m = mag_uT / np.linalg.norm(mag_uT)
            hx, hy, hz = self._rotate_into_body(tuple(self._field_dir))
            ex += m[1] * hz - m[2] * hy
            ey += m[2] * hx - m[0] * hz
            ez += m[0] * hy - m[1] * hx
        else:
            self.mag_rejected += 1
        ki, kp = self.gains.ki, self.gains.kp
        self.bias_dps -= np.degrees(ki * dt_s) * np.array([ex, ey, ez])
        bx, by, bz = self.bias_dps
        gx = math.radians(gyro_dps[0] - bx) + kp * ex
        gy = math.radians(gyro_dps[1] - by) + kp * ey
        gz = math.radians(gyro_dps[2] - bz) + kp * ez
        w, x, y, z = self.q
        h = 0.5 * dt_s  # q̇ = ½ q ⊗ (0, ω)
        w, x, y, z = (
            w - h * (x * gx + y * gy + z * gz),
            x + h * (w * gx + y * gz - z * gy),
            y + h * (w * gy - x * gz + z * gx),
            z + h * (w * gz + x * gy - y * gx),
        )
        n = math.sqrt(w * w + x * x + y * y + z * z)
        self.q = np.array([w / n, x / n, y / n, z / n])
        return self.q
