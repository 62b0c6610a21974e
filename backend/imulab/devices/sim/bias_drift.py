"""The simulated IMU's biases wandering at rest: a random walk and a bias instability.

Per axis, each line (dt = 1/rate) the bias moves by
    walk += N(0, K √dt)                                   (bias random walk K: units/√s)
    gm    = φ gm + N(0, B √(1 − φ²)),  φ = exp(−dt/τc)     (Gauss–Markov: σ B, correlation τc)
and the reading is offset by walk + gm. The Allan deviation sees the walk as K √(τ/3) and the
Gauss–Markov term as a floor of about 0.62 B near τ ≈ 1.9 τc.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from imulab.rig.config import SimulatorConfig

Arr = NDArray[np.float64]


class BiasDrift:
    """The accelerometer's (g) and gyroscope's (°/s) bias offsets, line by line."""

    def __init__(self, sim: SimulatorConfig, rate_hz: float, rng: np.random.Generator) -> None:
        dt = 1.0 / rate_hz
        self._rng = rng
        self._walk_step = np.array([sim.acc_random_walk_g, sim.gyro_random_walk_dps]) * np.sqrt(dt)
        self._phi = float(np.exp(-dt / sim.bias_correlation_s))
        self._gm_step = np.array(
            [sim.acc_bias_instability_g, sim.gyro_bias_instability_dps]
        ) * np.sqrt(1.0 - self._phi**2)
        self._walk = np.zeros((2, 3))
        self._gm = np.zeros((2, 3))

    @property
    def active(self) -> bool:
        return bool(self._walk_step.any() or self._gm_step.any())

    def steps(self, n: int) -> tuple[Arr, Arr]:
        """(accelerometer offsets g, gyroscope offsets °/s), each (n, 3), for the next n
        lines, in one batch: each line's random walk and Gauss–Markov state carry on from
        the line before, across calls."""
        walk = (
            self._walk
            + np.cumsum(self._rng.normal(size=(n, 2, 3)), axis=0) * self._walk_step[:, None]
        )
        from scipy.signal import lfilter  # here: scipy.signal takes ~1 s to import

        shocks = self._rng.normal(size=(n, 2, 3)) * self._gm_step[:, None]
        # gm[i] = φ gm[i−1] + shock[i], from the state carried over
        gm = lfilter([1.0], [1.0, -self._phi], shocks, axis=0, zi=self._phi * self._gm[None])[0]
        self._walk, self._gm = walk[-1].copy(), gm[-1].copy()
        offset = walk + gm
        return offset[:, 0], offset[:, 1]
