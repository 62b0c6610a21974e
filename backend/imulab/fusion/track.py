"""A recording's fused track: the sample intervals from its timestamps, the sensors it has, the
world frame asked for, and the robust filter run over it in chunks (progress between them).

Without a magnetometer the heading is free (inclination only, flagged); without a gyroscope
the orientation is the accelerometer's and magnetometer's alone (the same core with a zero
rate and short time constants)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from imulab.fusion.robust import (
    HEADING_FREE,
    Q_NED_ENU,
    FusedTrack,
    RobustFilter,
    RobustParams,
    heading_offset,
)

Arr = NDArray[np.float64]
GAP_FACTOR = 5.0  # an interval this many times the typical one is a gap
GAP = 32  # flag: the sample follows a gap (the turn over it is unknown)
CHUNK = 100_000  # samples per call into the core between progress reports


class FusionInputError(ValueError):
    """A recording the filter cannot take: one line naming the problem."""


@dataclass(frozen=True)
class Intervals:
    dt_s: Arr
    nominal_s: float
    gaps: NDArray[np.bool_]

    @property
    def rate_hz(self) -> float:
        return 1.0 / self.nominal_s


def sample_intervals(t: Arr) -> Intervals:
    """Per-sample intervals from the timestamps: jitter kept as measured; a gap (over
    GAP_FACTOR × the median interval) integrates over one typical interval, flagged."""
    t = np.asarray(t, dtype=float)
    if len(t) < 2:
        raise FusionInputError("the recording has fewer than two samples")
    if not np.isfinite(t).all():
        row = int(np.flatnonzero(~np.isfinite(t))[0])
        raise FusionInputError(f"the time column is empty or not a number at data row {row + 1}")
    step = np.diff(t)
    back = np.flatnonzero(step <= 0)
    if len(back):
        i = int(back[0]) + 1
        raise FusionInputError(
            f"time is not increasing at data row {i + 1} (line {i + 2} of the CSV): "
            f"t = {t[i]:.6f} s after {t[i - 1]:.6f} s"
        )
    nominal = float(np.median(step))
    gaps = np.concatenate([[False], step > GAP_FACTOR * nominal])
    dt = np.concatenate([[nominal], step])
    dt[gaps] = nominal
    return Intervals(dt, nominal, gaps)


def world_rotation(frame: str, field_world_uT: Arr | None = None) -> Arr:
    """q_world_enu for the frame asked for: enu, ned, or rig (needs the rig's field)."""
    if frame == "enu":
        return np.array([1.0, 0.0, 0.0, 0.0])
    if frame == "ned":
        return Q_NED_ENU.copy()
    if frame == "rig":
        if field_world_uT is None:
            raise FusionInputError(
                "--frame rig needs the rig's field: a calibration from the full method"
            )
        return heading_offset(np.asarray(field_world_uT, dtype=float))
    raise FusionInputError(f"unknown --frame {frame!r}: enu, ned or rig")


def sensors_note(has_gyro: bool, has_mag: bool) -> str | None:
    if not has_gyro and not has_mag:
        raise FusionInputError("the recording has neither a gyroscope nor a magnetometer")
    if not has_gyro:
        return "no gyroscope: the orientation is the accelerometer's and magnetometer's alone"
    if not has_mag:
        return "no magnetometer: inclination only, the heading is free (flagged)"
    return None


def acc_mag_params(params: RobustParams) -> RobustParams:
    """Without a rate the state follows the references quickly."""
    return replace(params, tau_acc_s=0.2, tau_mag_s=0.2, mag_init_s=0.0)


def fuse_readings(
    t: Arr,
    gyro_dps: Arr,
    acc_g: Arr,
    mag_uT: Arr,
    q_world_enu: Arr | None = None,
    params: RobustParams | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[FusedTrack, Intervals, str | None]:
    """Calibrated readings (NaN columns for a sensor the part lacks) → the fused track, the
    intervals and a note on what the track can and cannot tell."""
    intervals = sample_intervals(t)
    has_gyro = bool(np.isfinite(gyro_dps).all())
    has_mag = bool(np.isfinite(mag_uT).all())
    note = sensors_note(has_gyro, has_mag)
    if not np.isfinite(acc_g).all():
        raise FusionInputError("the accelerometer columns are incomplete: no gravity to fuse")
    params = params or RobustParams()
    if not has_gyro:
        params, gyro_dps = acc_mag_params(params), np.zeros_like(acc_g)
    filt = RobustFilter(params, q_world_enu if q_world_enu is not None else np.eye(4)[0])
    n = len(intervals.dt_s)
    parts = []
    for start in range(0, n, CHUNK):
        end = min(n, start + CHUNK)
        parts.append(
            filt.run(
                gyro_dps[start:end],
                acc_g[start:end],
                mag_uT[start:end] if has_mag else None,
                intervals.dt_s[start:end],
            )
        )
        if progress is not None:
            progress(end, n)
    track = FusedTrack(
        np.concatenate([p.q for p in parts]),
        np.concatenate([p.sigma_deg for p in parts]),
        np.concatenate([p.flags for p in parts]).astype(np.int32),
    )
    track.flags[intervals.gaps] |= GAP
    if not has_mag:
        track.flags |= HEADING_FREE
    return track, intervals, note
