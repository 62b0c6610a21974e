"""The simulated MPU-9250's true error model, drawn at datasheet level.

Everything is kept in the calibration contract's form (calibrated = M @ (raw − b)), so the
truth of a simulated run *is* a calibration, and fits are scored against it directly. The
common frame is the IMU box's frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from imulab.calibration.contract import (
    Calibration,
    GyroCalibration,
    SensorCalibration,
    ThermalModel,
)
from imulab.devices.sim.thermal import thermal_offset

Arr = NDArray[np.float64]

# Per-sample noise: density × √(41 Hz digital low-pass bandwidth).
DLPF_BANDWIDTH_HZ = 41.0
ACC_NOISE_G = 300e-6 * np.sqrt(DLPF_BANDWIDTH_HZ)
GYRO_NOISE_DPS = 0.01 * np.sqrt(DLPF_BANDWIDTH_HZ)
MAG_NOISE_UT = 0.3


def _inv(M: Arr) -> Arr:
    return np.asarray(np.linalg.inv(M), dtype=np.float64)


@dataclass(frozen=True)
class ImuErrorModel:
    """True parameters; raw = inv(M) @ true + b (+ noise), per sensor."""

    acc_matrix: Arr
    acc_bias_g: Arr
    gyro_matrix: Arr
    gyro_bias_dps: Arr
    gyro_g_sensitivity_dps_per_g: Arr
    mag_matrix: Arr
    mag_bias_uT: Arr
    acc_noise_g: float = float(ACC_NOISE_G)
    gyro_noise_dps: float = float(GYRO_NOISE_DPS)
    mag_noise_uT: float = MAG_NOISE_UT
    # the biases' temperature polynomials (rows c₁, c₂, … per axis) about thermal_ref_c
    acc_thermal_g: Arr = field(default_factory=lambda: np.zeros((0, 3)))
    gyro_thermal_dps: Arr = field(default_factory=lambda: np.zeros((0, 3)))
    thermal_ref_c: float = 30.0

    @classmethod
    def draw(cls, rng: np.random.Generator) -> ImuErrorModel:
        """A part within the datasheet: ±3 % scale, ±2 % cross-axis, offsets, hard/soft iron."""

        def response(scale_err: float, cross: float) -> Arr:
            S = np.diag(1.0 + rng.uniform(-scale_err, scale_err, 3))
            C = np.eye(3) + rng.uniform(-cross, cross, (3, 3)) * (1.0 - np.eye(3))
            return S @ C

        soft = rng.uniform(-0.04, 0.04, (3, 3))
        soft_iron = (
            np.eye(3)
            + np.diag(rng.uniform(-0.08, 0.08, 3))
            + (soft + soft.T) / 2 * (1.0 - np.eye(3))
        )
        return cls(
            acc_matrix=_inv(response(0.03, 0.02)),
            acc_bias_g=rng.uniform(-1.0, 1.0, 3) * np.array([0.060, 0.060, 0.080]),
            gyro_matrix=_inv(response(0.03, 0.02)),
            gyro_bias_dps=rng.uniform(-5.0, 5.0, 3),
            gyro_g_sensitivity_dps_per_g=rng.uniform(-0.1, 0.1, (3, 3)),
            mag_matrix=_inv(soft_iron),
            mag_bias_uT=rng.uniform(-40.0, 40.0, 3),
        )

    def with_noise_scaled(self, factor: float) -> ImuErrorModel:
        """The same part with every sensor's noise times `factor`."""
        if factor == 1.0:
            return self
        return replace(
            self,
            acc_noise_g=self.acc_noise_g * factor,
            gyro_noise_dps=self.gyro_noise_dps * factor,
            mag_noise_uT=self.mag_noise_uT * factor,
        )

    def with_thermal(self, acc_g: Arr, gyro_dps: Arr, ref_c: float) -> ImuErrorModel:
        """The same part with biases that move with the die's temperature."""
        return replace(self, acc_thermal_g=acc_g, gyro_thermal_dps=gyro_dps, thermal_ref_c=ref_c)

    def acc_bias_at(self, temp_c: float | None) -> Arr:
        """The accelerometer's true bias (g) at the die's temperature."""
        if temp_c is None or not len(self.acc_thermal_g):
            return self.acc_bias_g
        return self.acc_bias_g + thermal_offset(self.acc_thermal_g, temp_c, self.thermal_ref_c)

    def gyro_bias_at(self, temp_c: float | None) -> Arr:
        """The gyroscope's true bias (°/s) at the die's temperature."""
        if temp_c is None or not len(self.gyro_thermal_dps):
            return self.gyro_bias_dps
        return self.gyro_bias_dps + thermal_offset(
            self.gyro_thermal_dps, temp_c, self.thermal_ref_c
        )

    def _inverse(self, name: str) -> Arr:
        """raw = M⁻¹ true + b: each matrix inverted once (the stream inverts it per line)."""
        cache: dict[str, Arr] = self.__dict__.setdefault("_inverses", {})
        if name not in cache:
            cache[name] = np.linalg.inv(getattr(self, name))
        return cache[name]

    def raw_acc(
        self, acc_true_g: Arr, rng: np.random.Generator, temp_c: float | None = None
    ) -> Arr:
        """Raw accelerometer (g) for the true specific force in the box frame (g), at the
        die's temperature (°C; None: the reference)."""
        clean = self._inverse("acc_matrix") @ acc_true_g + self.acc_bias_at(temp_c)
        return clean + rng.normal(0.0, self.acc_noise_g, 3)

    def raw_gyro(
        self,
        omega_true_dps: Arr,
        acc_true_g: Arr,
        rng: np.random.Generator,
        temp_c: float | None = None,
    ) -> Arr:
        """Raw gyroscope (deg/s) for the true rate, including g-sensitivity."""
        sensed = omega_true_dps + self.gyro_g_sensitivity_dps_per_g @ acc_true_g
        clean = self._inverse("gyro_matrix") @ sensed + self.gyro_bias_at(temp_c)
        return clean + rng.normal(0.0, self.gyro_noise_dps, 3)

    def raw_mag(self, field_true_uT: Arr, rng: np.random.Generator) -> Arr:
        """Raw magnetometer (µT, accel axes) for the true field in the box frame."""
        clean = self._inverse("mag_matrix") @ field_true_uT + self.mag_bias_uT
        return clean + rng.normal(0.0, self.mag_noise_uT, 3)

    def as_calibration(self) -> Calibration:
        """The exact calibration of this part (what a perfect fit would find)."""

        def lst(a: Arr) -> list[list[float]]:
            return [[float(x) for x in row] for row in a]

        def thermal(coeffs: Arr) -> ThermalModel | None:
            if not len(coeffs) or not np.any(coeffs):
                return None
            return ThermalModel(t_ref_c=self.thermal_ref_c, coeffs=lst(coeffs))

        return Calibration(
            accelerometer=SensorCalibration(
                unit="g",
                bias=self.acc_bias_g.tolist(),
                matrix=lst(self.acc_matrix),
                thermal=thermal(self.acc_thermal_g),
            ),
            gyroscope=GyroCalibration(
                unit="deg/s",
                bias=self.gyro_bias_dps.tolist(),
                matrix=lst(self.gyro_matrix),
                g_sensitivity=lst(self.gyro_g_sensitivity_dps_per_g),
                thermal=thermal(self.gyro_thermal_dps),
            ),
            magnetometer=SensorCalibration(
                unit="uT", bias=self.mag_bias_uT.tolist(), matrix=lst(self.mag_matrix)
            ),
            method="simulator ground truth",
            noise={
                "acc_g": self.acc_noise_g,
                "gyro_dps": self.gyro_noise_dps,
                "mag_uT": self.mag_noise_uT,
            },
        )
