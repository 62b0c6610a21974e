"""From the spooled topics to the sweep's rows, a chunk at a time (the bag import's later
steps; `rosbag_spool` read the bag).

1. The clock: the header stamps, unless the IMU's are zero or do not advance (or another
   topic's are zero or go back): then the bag's receive times, for every topic.
2. The IMU's samples in time order, each matched to the magnetometer and thermometer by
   time (linear interpolation between the two readings around it, the readings held in a
   window that moves with the chunk), those outside another topic's span dropped, written to
   a spool of finished samples in the contract's units.
3. The still intervals (`rosbag_still`), then the rows, a chunk of SweepData at a time.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from imulab.calibration.static_detection import threshold, window_samples
from imulab.data.sweep_csv import SweepData
from imulab.interop.rosbag_spool import Spool, TimeStats
from imulab.interop.rosbag_still import labels, percentile, spreads, still_runs
from imulab.interop.units import G_MPS2

Arr = NDArray[np.float64]
TESLA_TO_UT = 1e6
CHUNK = 8192  # samples a step holds at once (their rows as Python tuples take ~5 MB)
SAMPLE = np.dtype(
    [
        ("t", "<f8"),
        ("acc_g", "<f8", (3,)),
        ("gyro_dps", "<f8", (3,)),
        ("mag_uT", "<f8", (3,)),
        ("temp_c", "<f8"),
    ]
)


@dataclass(frozen=True)
class Clock:
    """Which times time the samples, from which instant (ns), and the uniform grid that
    replaces the IMU's when they repeat or go back ((slope s/sample, offset s), or None)."""

    header: bool
    first_ns: int
    grid: tuple[float, float] | None

    def seconds(self, block: NDArray[np.void]) -> Arr:
        ns = block["stamp_ns" if self.header else "bag_ns"]
        return np.asarray((ns - self.first_ns).astype(np.float64) / 1e9)


def uniform_grid(stats: TimeStats) -> tuple[tuple[float, float] | None, str | None]:
    """`units.uniform_times` from the running sums: None when every step advances, else the
    least-squares grid, and the note saying so."""
    if stats.count < 3 or not (stats.back or stats.repeats):
        return None, None
    slope, offset = stats.line()
    if not slope > 0:
        raise ValueError("the capture's timestamps do not advance")
    note = (
        f"timestamps at {stats.min_step_ns / 1e6:.3g} ms resolution with {stats.repeats} "
        f"repeated: put on a uniform {1 / slope:.4g} Hz grid"
    )
    return (slope, offset), note


class Matched:
    """Another topic's readings at the IMU's times, chunk by chunk in time order: only the
    readings around the current chunk are held."""

    def __init__(self, spool: Spool, clock: Clock, scale: float = 1.0) -> None:
        self._scale = scale
        self._blocks = spool.chunks(CHUNK)
        self._clock = clock
        self._t = np.empty(0)
        self._v = np.empty((0, spool.width))
        self._done = False

    def at(self, t: Arr) -> Arr:
        while not self._done and (len(self._t) == 0 or self._t[-1] < t[-1]):
            block = next(self._blocks, None)
            if block is None:
                self._done = True
                break
            self._t = np.concatenate([self._t, self._clock.seconds(block)])
            self._v = np.concatenate([self._v, block["v"] * self._scale])
        values = np.column_stack(
            [np.interp(t, self._t, self._v[:, i]) for i in range(self._v.shape[1])]
        )
        keep = max(int(np.searchsorted(self._t, t[-1], side="right")) - 1, 0)
        self._t, self._v = self._t[keep:], self._v[keep:]
        return values


@dataclass(frozen=True)
class Finished:
    """The finished samples' spool (SAMPLE records) and what the still detection needs."""

    path: Path
    count: int
    t_first: float
    t_last: float
    gyro: bool  # the IMU reports angular velocity

    def chunks(self) -> Iterator[NDArray[np.void]]:
        with self.path.open("rb") as f:
            while len(block := np.fromfile(f, dtype=SAMPLE, count=CHUNK)):
                yield block

    def read(self, start: int, n: int) -> NDArray[np.void]:
        with self.path.open("rb") as f:
            f.seek(start * SAMPLE.itemsize)
            return np.fromfile(f, dtype=SAMPLE, count=n)


def slack_s(imu: Spool, clock: Clock) -> float:
    """The IMU's median sample period (the slack allowed at another topic's span's ends)."""

    def steps() -> Iterator[Arr]:
        previous: float | None = None
        for block in imu.chunks(CHUNK):
            t = clock.seconds(block)
            yield np.diff(t, prepend=previous) if previous is not None else np.diff(t)
            previous = float(t[-1])

    n = len(imu) - 1
    return percentile(steps, n, 50.0) if n > 0 else 0.0


def median_norm(spool: Spool, scale: float) -> float:
    """The median norm of a topic's vectors, times `scale`."""
    n = len(spool)

    def norms() -> Iterator[Arr]:
        for block in spool.chunks(CHUNK):
            yield np.asarray(np.linalg.norm(block["v"] * scale, axis=1))

    return percentile(norms, n, 50.0)


def finish_samples(
    imu: Spool,
    others: dict[str, Spool],
    clock: Clock,
    spans: dict[str, tuple[float, float]],
    path: Path,
) -> tuple[Finished, dict[str, int]]:
    """The IMU's samples in g, deg/s, µT and °C, matched to the other topics by time, those
    outside a topic's span (± `spans`) dropped; returns the spool and the drops per topic."""
    no_gyro = all(bool(np.all(b["v"][:, 6] == 1.0)) for b in imu.chunks(CHUNK))
    scales = {"mag": TESLA_TO_UT}
    matched = {name: Matched(s, clock, scales.get(name, 1.0)) for name, s in others.items()}
    dropped = dict.fromkeys(others, 0)
    count, t_first, t_last, index = 0, math.nan, math.nan, 0
    with path.open("wb") as out:
        for block in imu.chunks(CHUNK):
            t_raw = clock.seconds(block)
            i = np.arange(index, index + len(block), dtype=np.float64)
            index += len(block)
            t = t_raw if clock.grid is None else _on_grid(i, clock.grid)
            sample = np.empty(len(block), dtype=SAMPLE)
            sample["t"] = t
            sample["acc_g"] = block["v"][:, 0:3] / G_MPS2
            sample["gyro_dps"] = np.nan if no_gyro else np.degrees(block["v"][:, 3:6])
            sample["mag_uT"], sample["temp_c"] = np.nan, np.nan
            keep = np.ones(len(block), dtype=bool)
            for name, m in matched.items():
                values = m.at(t_raw)
                if name == "mag":
                    sample["mag_uT"] = values
                else:
                    sample["temp_c"] = values[:, 0]
                lo, hi = spans[name]
                inside = (t_raw >= lo) & (t_raw <= hi)
                dropped[name] += int(np.sum(~inside))
                keep &= inside
            sample = sample[keep]
            if len(sample):
                t_first = float(sample["t"][0]) if count == 0 else t_first
                t_last = float(sample["t"][-1])
                count += len(sample)
                sample.tofile(out)
    return Finished(path, count, t_first, t_last, not no_gyro), dropped


def _on_grid(i: Arr, grid: tuple[float, float]) -> Arr:
    slope, offset = grid
    return np.asarray((offset + slope * i) - (offset + slope * 0.0))


def pose_runs(done: Finished) -> list[tuple[int, int]]:
    """The still intervals of the finished samples, as `static_detection.label_poses`
    finds them, in bounded memory."""
    if done.count < 3 or not done.t_last > done.t_first:
        return []
    w = window_samples(done.count, done.t_first, done.t_last)
    columns = ["acc_g", "gyro_dps"] if done.gyro else ["acc_g"]

    def blocks(column: str) -> Iterator[tuple[Arr, int, int]]:
        for start in range(0, done.count, CHUNK):
            a, b = max(start - w, 0), min(start + CHUNK + w, done.count)
            values = np.ascontiguousarray(done.read(a, b - a)[column])
            yield values, start - a, b - min(start + CHUNK, done.count)

    thresholds = {}
    for column in columns:
        spread_chunks = lambda column=column: spreads(blocks(column), w)  # noqa: E731
        fifth = percentile(spread_chunks, done.count, 5.0)
        thresholds[column] = threshold(fifth)

    def quiet() -> Iterator[NDArray[np.bool_]]:
        per_column = [spreads(blocks(c), w) for c in columns]
        for parts in zip(*per_column, strict=True):
            flags = np.ones(len(parts[0]), dtype=bool)
            for column, spread in zip(columns, parts, strict=True):
                flags &= spread < thresholds[column]
            yield flags

    return still_runs(quiet(), w, lambda i: float(done.read(i, 1)["t"][0]))


def sweep_chunks(
    done: Finished, runs: list[tuple[int, int]], source: str, mag: bool
) -> Iterator[SweepData]:
    """The sweep a chunk at a time: mount 0, the still runs as poses, no joints."""
    first = 0
    for block in done.chunks():
        data = SweepData.without_rig(
            block["t"].copy(),
            labels(runs, first, len(block)),
            block["acc_g"].copy(),
            block["gyro_dps"].copy(),
            source,
            block["mag_uT"].copy() if mag else None,
        )
        data.temp_c[:] = block["temp_c"]
        first += len(block)
        yield data
