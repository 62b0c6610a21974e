"""The simulated MPU-9250's true error model, drawn at datasheet level.

The part is kept as the datasheet describes a sensor, per sensor, in the IMU box's frame:
    raw_acc  = S_a C_a a + o_a(T)                   (g)
    raw_gyro = S_g C_g (ω + G a) + o_g(T)           (°/s; G the linear-acceleration sensitivity)
    raw_mag  = W m + h                              (µT; W the soft iron, h the hard iron)
with S a diagonal scale error, C the cross-axis sensitivity (the `response` S C), o the
zero-g / zero-rate offset, drifting with the die's temperature T as thermal.py says, and
a, ω, m the true specific force, rate and field. The calibration contract's form
(calibrated = M (raw − b)) is derived from it only to express the truth (`calibration_json`):
M = (S C)⁻¹, b = o. tests/test_sim_physics.py checks the contract's `apply` undoes it.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from imulab.devices.sim.thermal import thermal_offset

Arr = NDArray[np.float64]

# Per-sample noise: density × √(41 Hz digital low-pass bandwidth).
DLPF_BANDWIDTH_HZ = 41.0
ACC_NOISE_G = 300e-6 * np.sqrt(DLPF_BANDWIDTH_HZ)
GYRO_NOISE_DPS = 0.01 * np.sqrt(DLPF_BANDWIDTH_HZ)
MAG_NOISE_UT = 0.3


def _inv(M: Arr) -> Arr:
    return np.asarray(np.linalg.inv(M), dtype=np.float64)


def _matrix_json(a: Arr) -> list[list[float]]:
    return [[float(x) for x in row] for row in a]


@dataclass(frozen=True)
class ImuErrorModel:
    """True parameters, the datasheet's way: raw = response @ true + bias (+ noise)."""

    acc_response: Arr  # S C: what a true 1 g along each axis reads (columns), g/g
    acc_bias_g: Arr  # zero-g offset at the reference temperature
    gyro_response: Arr
    gyro_bias_dps: Arr  # zero-rate offset at the reference temperature
    gyro_g_sensitivity_dps_per_g: Arr  # G: rate sensed per g of specific force
    mag_response: Arr  # soft iron
    mag_bias_uT: Arr  # hard iron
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
            acc_response=response(0.03, 0.02),
            acc_bias_g=rng.uniform(-1.0, 1.0, 3) * np.array([0.060, 0.060, 0.080]),
            gyro_response=response(0.03, 0.02),
            gyro_bias_dps=rng.uniform(-5.0, 5.0, 3),
            gyro_g_sensitivity_dps_per_g=rng.uniform(-0.1, 0.1, (3, 3)),
            mag_response=soft_iron,
            mag_bias_uT=rng.uniform(-40.0, 40.0, 3),
        )

    # --- the contract's form of the same part, for scoring fits against ------------------
    @property
    def acc_matrix(self) -> Arr:
        """The contract's M_a (calibrated = M_a (raw − b_a)): the response's inverse."""
        return _inv(self.acc_response)

    @property
    def gyro_matrix(self) -> Arr:
        return _inv(self.gyro_response)

    @property
    def mag_matrix(self) -> Arr:
        return _inv(self.mag_response)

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

    # --- the forward model ----------------------------------------------------------------
    def acc_bias_at(self, temp_c: Arr | float | None) -> Arr:
        """The accelerometer's true bias (g), (3,) or (n, 3), at the die's temperature(s)
        (°C; None: the reference)."""
        if temp_c is None or not len(self.acc_thermal_g):
            return self.acc_bias_g
        return self.acc_bias_g + thermal_offset(self.acc_thermal_g, temp_c, self.thermal_ref_c)

    def gyro_bias_at(self, temp_c: Arr | float | None) -> Arr:
        """The gyroscope's true bias (°/s), (3,) or (n, 3), at the die's temperature(s)."""
        if temp_c is None or not len(self.gyro_thermal_dps):
            return self.gyro_bias_dps
        return self.gyro_bias_dps + thermal_offset(
            self.gyro_thermal_dps, temp_c, self.thermal_ref_c
        )

    def clean_acc(self, acc_true_g: Arr, temp_c: Arr | float | None = None) -> Arr:
        """Noise-free raw accelerometer (g), (…, 3), for the true specific force (g) in the
        box frame."""
        return np.asarray(acc_true_g @ self.acc_response.T + self.acc_bias_at(temp_c))

    def clean_gyro(
        self, omega_true_dps: Arr, acc_true_g: Arr, temp_c: Arr | float | None = None
    ) -> Arr:
        """Noise-free raw gyroscope (°/s), (…, 3), for the true rate, with g-sensitivity."""
        sensed = omega_true_dps + acc_true_g @ self.gyro_g_sensitivity_dps_per_g.T
        return np.asarray(sensed @ self.gyro_response.T + self.gyro_bias_at(temp_c))

    def clean_mag(self, field_true_uT: Arr) -> Arr:
        """Noise-free raw magnetometer (µT, accel axes), (…, 3), for the true field."""
        return np.asarray(field_true_uT @ self.mag_response.T + self.mag_bias_uT)

    def raw_acc(
        self, acc_true_g: Arr, rng: np.random.Generator, temp_c: float | None = None
    ) -> Arr:
        """Raw accelerometer (g) for the true specific force in the box frame (g), at the
        die's temperature (°C; None: the reference)."""
        clean = self.clean_acc(acc_true_g, temp_c)
        return clean + rng.normal(0.0, self.acc_noise_g, np.shape(clean))

    def raw_gyro(
        self,
        omega_true_dps: Arr,
        acc_true_g: Arr,
        rng: np.random.Generator,
        temp_c: float | None = None,
    ) -> Arr:
        """Raw gyroscope (deg/s) for the true rate, including g-sensitivity."""
        clean = self.clean_gyro(omega_true_dps, acc_true_g, temp_c)
        return clean + rng.normal(0.0, self.gyro_noise_dps, np.shape(clean))

    def raw_mag(self, field_true_uT: Arr, rng: np.random.Generator) -> Arr:
        """Raw magnetometer (µT, accel axes) for the true field in the box frame."""
        clean = self.clean_mag(field_true_uT)
        return clean + rng.normal(0.0, self.mag_noise_uT, np.shape(clean))

    def calibration_json(self) -> dict[str, Any]:
        """The exact calibration of this part (what a perfect fit would find), as the
        calibration contract's JSON (DESIGN.md, contract 2)."""

        def thermal(coeffs: Arr) -> dict[str, Any]:
            if not len(coeffs) or not np.any(coeffs):
                return {}
            return {"thermal": {"t_ref_c": self.thermal_ref_c, "coeffs": _matrix_json(coeffs)}}

        return {
            "format": "imulab-calibration",
            "version": 1,
            "accelerometer": {
                "unit": "g",
                "bias": self.acc_bias_g.tolist(),
                "matrix": _matrix_json(self.acc_matrix),
                **thermal(self.acc_thermal_g),
            },
            "gyroscope": {
                "unit": "deg/s",
                "bias": self.gyro_bias_dps.tolist(),
                "matrix": _matrix_json(self.gyro_matrix),
                "g_sensitivity": _matrix_json(self.gyro_g_sensitivity_dps_per_g),
                **thermal(self.gyro_thermal_dps),
            },
            "magnetometer": {
                "unit": "uT",
                "bias": self.mag_bias_uT.tolist(),
                "matrix": _matrix_json(self.mag_matrix),
            },
            "method": "simulator ground truth",
            "noise": {
                "acc_g": self.acc_noise_g,
                "gyro_dps": self.gyro_noise_dps,
                "mag_uT": self.mag_noise_uT,
            },
        }
