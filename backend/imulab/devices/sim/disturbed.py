"""Hand-held motion with the disturbances orientation filters meet off the rig, simulated with
known truth: a magnet passing by, bursts of linear acceleration, vibration and taps.

The readings are calibrated ones (°/s, g, µT) of an ideal part plus white noise and a constant
gyro bias: what a filter sees after the calibration. The world is ENU with y along magnetic
north. The box rests first (`rest_s`), then turns smoothly (a sum of sinusoids in its rate);
each disturbance lives in its own window so that tests can score before, during and after.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

Arr = NDArray[np.float64]
G_MPS2 = 9.80665
FIELD_ENU_UT = np.array([0.0, 22.0, -40.0])  # y north, pointing down: a mid-latitude field


@dataclass(frozen=True)
class Window:
    start_s: float
    end_s: float


@dataclass(frozen=True)
class Disturbances:
    """What happens when: a magnet passing (a field bump of `magnet_uT` in a fixed world
    direction), linear acceleration bursts (`burst_g` peak, whole sine periods so the box
    ends where it began), vibration (`vibration_g` at `vibration_hz`), taps (one-sample
    spikes of `tap_g`)."""

    magnet: list[Window] = field(default_factory=list)
    magnet_uT: float = 40.0
    bursts: list[Window] = field(default_factory=list)
    burst_g: float = 1.0
    burst_hz: float = 1.0
    vibration: list[Window] = field(default_factory=list)
    vibration_g: float = 0.5
    vibration_hz: float = 90.0
    taps_s: list[float] = field(default_factory=list)
    tap_g: float = 6.0


@dataclass(frozen=True)
class DisturbedMotion:
    t: Arr  # s
    gyro_dps: Arr
    acc_g: Arr
    mag_uT: Arr
    q_world_imu: Arr  # (n, 4) w, x, y, z: the truth, ENU ← sensor
    gyro_bias_dps: Arr


def _envelope(t: Arr, w: Window) -> Arr:
    """0 outside the window, a raised cosine up and down inside it."""
    u = np.clip((t - w.start_s) / (w.end_s - w.start_s), 0.0, 1.0)
    return np.asarray((1.0 - np.cos(2 * np.pi * u)) / 2.0)


def disturbed_motion(
    rng: np.random.Generator,
    disturbances: Disturbances,
    duration_s: float = 60.0,
    rate_hz: float = 200.0,
    rest_s: float = 3.0,
    turn_dps: float = 60.0,
    gyro_bias_dps: Arr | None = None,
    noise: tuple[float, float, float] = (0.05, 0.002, 0.3),  # °/s, g, µT per sample
) -> DisturbedMotion:
    """The motion and its readings; the box is still for `rest_s` and again for the last
    `rest_s` seconds."""
    dt = 1.0 / rate_hz
    t = np.arange(0.0, duration_s, dt)
    n = len(t)
    freqs = rng.uniform(0.05, 0.4, size=(3, 3))
    phases = rng.uniform(0, 2 * np.pi, size=(3, 3))
    ramp = np.clip((t - rest_s) / 1.0, 0, 1) * np.clip((duration_s - rest_s - t) / 1.0, 0, 1)
    omega_body = np.zeros((n, 3))
    for axis in range(3):
        s = np.sin(2 * np.pi * freqs[axis][:, None] * t + phases[axis][:, None]).sum(axis=0)
        omega_body[:, axis] = np.radians(turn_dps) / 2 * s * ramp
    # the truth: body-side integration at the samples, exact per step
    steps = Rotation.from_rotvec(omega_body * dt)
    R0 = Rotation.random(random_state=rng)
    R0 = Rotation.from_euler("z", R0.as_euler("zyx")[0])  # level, any heading
    quats = np.empty((n, 4))
    R = R0
    for i in range(n):
        if i:
            R = R * steps[i]
        quats[i] = R.as_quat()
    truth = Rotation.from_quat(quats)

    lin_world = np.zeros((n, 3))
    d = disturbances
    for w in d.bursts:
        inside = (t >= w.start_s) & (t < w.end_s)
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        wave = np.sin(2 * np.pi * d.burst_hz * (t - w.start_s)) * inside
        lin_world += d.burst_g * wave[:, None] * direction
    acc = truth.inv().apply(lin_world + np.array([0.0, 0.0, 1.0]))
    gyro = np.degrees(omega_body)
    for w in d.vibration:
        inside = ((t >= w.start_s) & (t < w.end_s)).astype(float)
        acc += (
            d.vibration_g
            * np.sin(2 * np.pi * d.vibration_hz * t)[:, None]
            * inside[:, None]
            * rng.normal(size=3)
        )
        gyro += 5.0 * np.sin(2 * np.pi * d.vibration_hz * t + 1.0)[:, None] * inside[:, None]
    for ts in d.taps_s:
        i = round(ts * rate_hz)
        acc[i : i + 2] += d.tap_g * rng.normal(size=3) / np.sqrt(3)
        gyro[i : i + 2] += 30.0 * rng.normal(size=3)
    field_world = np.tile(FIELD_ENU_UT, (n, 1))
    for w in d.magnet:
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        field_world += d.magnet_uT * _envelope(t, w)[:, None] * direction
    mag = truth.inv().apply(field_world)

    bias = np.array([0.4, -0.3, 0.2]) if gyro_bias_dps is None else np.asarray(gyro_bias_dps)
    g_n, a_n, m_n = noise
    q = quats[:, [3, 0, 1, 2]]
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    return DisturbedMotion(
        t=t,
        gyro_dps=gyro + bias + rng.normal(scale=g_n, size=(n, 3)),
        acc_g=acc + rng.normal(scale=a_n, size=(n, 3)),
        mag_uT=mag + rng.normal(scale=m_n, size=(n, 3)),
        q_world_imu=q,
        gyro_bias_dps=bias,
    )
