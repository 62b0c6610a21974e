"""A static capture's noise: checks that it is one (still, one rate, no gaps), then the Allan
deviation and noise terms of every axis of the accelerometer, gyroscope and magnetometer."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from imulab.data.sweep_csv import SweepData
from imulab.noise.allan import (
    AllanCurve,
    NoiseTerms,
    allan_deviation,
    capture_needed_s,
    fit_noise_terms,
)

Arr = NDArray[np.float64]
MIN_DURATION_S = 60.0
STILL_WINDOW_S = 1.0
MOVED_ACC_G = 0.01  # a 1 s mean off the capture's median by this much: it moved (0.6°)
MOVED_GYRO_DPS = 0.5
GAP_FACTOR = 1.5  # an interval this many times the median one is a gap
MAX_GAP_SHARE = 0.01  # more of the capture lost than this: refused
RATE_TOLERANCE = 0.02
AXES = "xyz"
# The MPU-9250 datasheet's noise densities (units/√Hz), for comparison on the plots.
DATASHEET_DENSITY = {"accelerometer": 300e-6, "gyroscope": 0.01}


class NoiseError(ValueError):
    """The capture cannot give a noise model; the message says why and what to do."""


@dataclass(frozen=True)
class SensorNoise:
    """One sensor's noise per axis, in the sweep CSV's units (g, °/s, µT)."""

    sensor: str
    unit: str
    terms: list[NoiseTerms]
    curves: list[AllanCurve]


@dataclass(frozen=True)
class NoiseReport:
    source: str
    rate_hz: float
    duration_s: float
    samples: int
    sensors: dict[str, SensorNoise]
    warnings: list[str] = field(default_factory=list)


def analyse_capture(data: SweepData) -> NoiseReport:
    """The noise report of a static capture; NoiseError where the capture cannot give one."""
    t = data.t
    if len(t) < 2 or not np.isfinite(t).all():
        raise NoiseError(f"{data.source}: the capture needs finite timestamps on every row")
    _check_still(t, data.acc_g, data.gyro_dps, data.source)  # a moving sweep: say that first
    rate, warnings = _rate_of(t, data.source)
    duration = float(t[-1] - t[0])
    if duration < MIN_DURATION_S:
        raise NoiseError(
            f"{data.source} lasts {duration:.0f} s; a noise analysis needs at least "
            f"{MIN_DURATION_S:.0f} s (and its random walk a capture of hours: "
            "`imulab noise` says how long from the white noise it measures)"
        )
    sensors: dict[str, SensorNoise] = {}
    columns = (
        ("accelerometer", "g", data.acc_g),
        ("gyroscope", "°/s", data.gyro_dps),
        ("magnetometer", "µT", data.mag_uT),
    )
    for sensor, unit, values in columns:
        if np.isnan(values).all():
            warnings.append(f"no {sensor} in {data.source}: its noise is not measured")
            continue
        if np.isnan(values).any():
            raise NoiseError(f"{data.source}: the {sensor} columns are empty on some rows")
        curves = [allan_deviation(values[:, i] - values[:, i].mean(), rate) for i in range(3)]
        terms = [fit_noise_terms(c) for c in curves]
        sensors[sensor] = SensorNoise(sensor, unit, terms, curves)
        if sensor != "magnetometer":
            warnings += _undetermined_walks(sensor, unit, terms, duration)
    return NoiseReport(data.source, rate, duration, len(t), sensors, warnings)


def _rate_of(t: Arr, source: str) -> tuple[float, list[str]]:
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0)
    if len(bad):
        i = int(bad[0]) + 1
        raise NoiseError(
            f"{source}: the timestamps repeat or go back at row {i} (t = {t[i]:.6f} s)"
        )
    step = float(np.median(dt))
    tenth = max(1, len(dt) // 10)
    first, last = float(np.median(dt[:tenth])), float(np.median(dt[-tenth:]))
    if abs(first - last) > RATE_TOLERANCE * step:
        raise NoiseError(
            f"{source}: the rate changes from {1 / first:.2f} Hz at the start to "
            f"{1 / last:.2f} Hz at the end; analyse each part on its own"
        )
    gaps = dt > GAP_FACTOR * step
    warnings = []
    if gaps.any():
        lost = float(np.sum(dt[gaps] - step))
        worst = int(np.argmax(dt))
        where = f"the longest {dt[worst]:.3f} s at t = {t[worst] - t[0]:.1f} s"
        if lost > MAX_GAP_SHARE * (t[-1] - t[0]):
            raise NoiseError(
                f"{source}: {int(gaps.sum())} gap(s) in the timestamps lose {lost:.1f} s "
                f"({where}); the Allan deviation needs an unbroken record"
            )
        warnings.append(
            f"{int(gaps.sum())} gap(s) in the timestamps ({lost:.2f} s lost, {where}): "
            "taken as uniformly sampled"
        )
    return 1.0 / step, warnings


def _check_still(t: Arr, acc_g: Arr, gyro_dps: Arr, source: str) -> None:
    """NoiseError naming where the IMU moved, if it did."""
    window = np.floor((t - t[0]) / STILL_WINDOW_S).astype(int)
    counts = np.bincount(window)
    full = counts > 0
    for values, limit, unit, what in (
        (acc_g, MOVED_ACC_G, "g", "accelerometer"),
        (gyro_dps, MOVED_GYRO_DPS, "°/s", "gyroscope"),
    ):
        if np.isnan(values).all():
            continue
        sums = np.stack([np.bincount(window, weights=values[:, i]) for i in range(3)], axis=1)
        means = sums[full] / counts[full][:, None]
        off = np.linalg.norm(means - np.median(means, axis=0), axis=1)
        moved = np.flatnonzero(off > limit)
        if len(moved):
            start, end = int(moved[0]), int(moved[-1]) + 1
            raise NoiseError(
                f"{source} is not static: the {what}'s 1 s means move by up to "
                f"{off.max():.3g} {unit} between t = {start * STILL_WINDOW_S:.0f} s and "
                f"{end * STILL_WINDOW_S:.0f} s; a noise capture needs the IMU still (cut that "
                "part, or record again)"
            )


def _undetermined_walks(
    sensor: str, unit: str, terms: list[NoiseTerms], duration_s: float
) -> list[str]:
    axes = [i for i, term in enumerate(terms) if not term.random_walk_determined]
    if not axes:
        return []
    bound = max(terms[i].random_walk_upper for i in axes)
    needed = max(capture_needed_s(terms[i].white, terms[i].random_walk_upper) for i in axes)
    return [
        f"the {sensor}'s bias random walk is not determined on "
        f"{', '.join(AXES[i] for i in axes)} by this {_span(duration_s)} capture: it is at most "
        f"{bound:.2g} {unit}/√s; a walk that large shows in a capture of {_span(needed)} or "
        "more (a ninth of it must reach twice the τ where the walk overtakes the white "
        "noise), a smaller one only in a longer capture"
    ]


def _span(seconds: float) -> str:
    return f"{seconds / 60:.0f} min" if seconds < 5400 else f"{seconds / 3600:.1f} h"
