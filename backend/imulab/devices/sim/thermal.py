"""The simulated IMU die's temperature, and what it does to the biases.

From power-on (simulated t = 0) the die warms from `die_start_c` by its own dissipation and
by the servos' heat, each a first-order rise:
    T(t) = T_start + ΔT_self (1 − e^(−t/τ_self)) + ΔT_servo (1 − e^(−t/τ_servo))   (°C)
and each bias follows a polynomial in the temperature about the part's reference T₀:
    b(T) = b + c₁ (T − T₀) + c₂ (T − T₀)²          (per axis, the sensor's raw units)
(the calibration contract's thermal form, evaluated here on its own: tests/test_sim_physics.py
checks the two agree).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from imulab.rig.config import SimulatorConfig

Arr = NDArray[np.float64]
TEMP_READ_NOISE_C = 0.05  # the TEMP_OUT reading's scatter about the die's temperature


class DieTemperature:
    """The die's true temperature (°C) at simulated time t."""

    def __init__(self, sim: SimulatorConfig) -> None:
        self._sim = sim

    @property
    def warms(self) -> bool:
        return self._sim.self_heating_c > 0 or self._sim.servo_heating_c > 0

    def servo_rise_c(self, t: float) -> float:
        """How far the servos' heat has raised the die by time t (°C)."""
        sim = self._sim
        return sim.servo_heating_c * (1.0 - math.exp(-max(t, 0.0) / sim.servo_heating_tau_s))

    def at(self, t: float) -> float:
        return float(self.at_times(np.array([t]))[0])

    def at_times(self, t: Arr) -> Arr:
        """The die's temperature (°C) at many instants (n,)."""
        sim = self._sim
        since_on = np.maximum(t, 0.0)
        own = sim.self_heating_c * (1.0 - np.exp(-since_on / sim.self_heating_tau_s))
        servos = sim.servo_heating_c * (1.0 - np.exp(-since_on / sim.servo_heating_tau_s))
        return np.asarray(sim.die_start_c + own + servos, dtype=np.float64)


def draw_thermal_coefficients(sim: SimulatorConfig, rng: np.random.Generator) -> tuple[Arr, Arr]:
    """(accelerometer g/°C^k, gyroscope °/s/°C^k), each (2, 3): rows c₁, c₂ per axis."""

    def draw(linear: float) -> Arr:
        c1 = rng.uniform(-linear, linear, 3)
        c2 = c1 * rng.uniform(-sim.thermal_curvature_per_c, sim.thermal_curvature_per_c, 3)
        return np.vstack([c1, c2])

    return draw(sim.acc_thermal_g_per_c), draw(sim.gyro_thermal_dps_per_c)


def thermal_offset(coeffs: Arr, temp_c: Arr | float, ref_c: float) -> Arr:
    """Σₖ coeffs[k−1] (T − T₀)^k: the bias's change (…, 3) at temp_c (…,) °C, per axis."""
    d = np.asarray(temp_c, dtype=float)[..., None] - ref_c
    powers = d[..., None, :] ** np.arange(1, len(coeffs) + 1)[:, None]  # (…, order, 1)
    return np.asarray((powers * np.asarray(coeffs)).sum(axis=-2), dtype=np.float64)
