"""A hand-held capture, simulated: the IMU held still in a few dozen orientations, turned by
hand between them, as imu_tk's and the ellipsoid method's users record without a rig.

The part's error model is the rig simulator's (`ImuErrorModel`), so a fit of the capture is
scored against the same truth. Between shots the box turns along the shortest path with a
smooth (raised-cosine) speed profile, about its own centre (no linear acceleration); the
gyroscope reports the mean rate over each sample interval, as the firmware's averaging does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation, Slerp

from imulab.devices.sim.error_model import ImuErrorModel

Arr = NDArray[np.float64]
EARTH_FIELD_WORLD_UT = np.array([26.9, -3.8, -12.7])  # Medellín, as the rig simulator's


@dataclass(frozen=True)
class HandheldCapture:
    """Samples in the sweep CSV's units; NaN columns for a sensor the part does not have."""

    t: Arr  # s from the start
    acc_g: Arr
    gyro_dps: Arr
    mag_uT: Arr
    still: NDArray[np.bool_]  # True while the box is held still
    model: ImuErrorModel
    R_world_imu: Rotation  # the true orientation of every sample


def handheld_capture(
    model: ImuErrorModel,
    rng: np.random.Generator,
    shots: int = 30,
    hold_s: float = 3.0,
    move_s: float = 1.5,
    rate_hz: float = 100.0,
    gyroscope: bool = True,
    magnetometer: bool = True,
    field_world_uT: Arr = EARTH_FIELD_WORLD_UT,
) -> HandheldCapture:
    """`shots` orientations (the first level, the rest uniformly random), each held `hold_s`."""
    orientations = Rotation.concatenate(
        [Rotation.identity(), Rotation.random(shots - 1, random_state=rng)]
    )
    # key times: hold, move, hold, move, … ; the path between holds is a slerp
    times, keys = [0.0], [orientations[0]]
    for k in range(shots):
        times.append(times[-1] + hold_s)
        keys.append(orientations[k])
        if k + 1 < shots:
            times.append(times[-1] + move_s)
            keys.append(orientations[k + 1])
    duration = times[-1]
    t = np.arange(0.0, duration, 1.0 / rate_hz)
    R = _pose(np.asarray(times), keys, t, hold_s, move_s)
    still = _is_still(t, hold_s, move_s)

    up_imu = R.inv().apply([0.0, 0.0, 1.0])
    field_imu = R.inv().apply(field_world_uT)
    # mean rate over each interval (t − dt, t]: the relative rotation's rotation vector / dt
    previous = _pose(np.asarray(times), keys, t - 1.0 / rate_hz, hold_s, move_s)
    omega_dps = np.degrees((previous.inv() * R).as_rotvec()) * rate_hz
    omega_dps[still & np.roll(still, 1)] = 0.0
    acc = np.array([model.raw_acc(a, rng) for a in up_imu])
    gyro = np.array([model.raw_gyro(w, a, rng) for w, a in zip(omega_dps, up_imu, strict=True)])
    mag = np.array([model.raw_mag(b, rng) for b in field_imu])
    nan = np.full_like(acc, np.nan)
    return HandheldCapture(
        t=t,
        acc_g=acc,
        gyro_dps=gyro if gyroscope else nan,
        mag_uT=mag if magnetometer else nan,
        still=still,
        model=model,
        R_world_imu=R,
    )


def _smooth(u: Arr) -> Arr:
    """0 → 1 with zero speed at both ends (a raised cosine)."""
    return (1.0 - np.cos(np.pi * np.clip(u, 0.0, 1.0))) / 2.0


def _pose(times: Arr, keys: list[Rotation], t: Arr, hold_s: float, move_s: float) -> Rotation:
    """The box's orientation at times t (before the start: the first orientation)."""
    period = hold_s + move_s
    t = np.clip(t, 0.0, times[-1])
    last = (len(keys) - 2) // 2
    shot = np.minimum((t // period).astype(int), last)
    u = _smooth((t - shot * period - hold_s) / move_s)  # 0 while holding, then 0 → 1
    quats = np.empty((len(t), 4))
    for s in np.unique(shot):  # one slerp per move, evaluated at all of its samples
        here = shot == s
        a, b = keys[2 * s + 1], keys[min(2 * s + 2, len(keys) - 1)]
        quats[here] = Slerp([0.0, 1.0], Rotation.concatenate([a, b]))(u[here]).as_quat()
    return Rotation.from_quat(quats)


def _is_still(t: Arr, hold_s: float, move_s: float) -> NDArray[np.bool_]:
    return np.asarray((t % (hold_s + move_s)) < hold_s)
