"""Still intervals of a capture too long to hold in memory, read a chunk at a time.

The rule is `calibration.static_detection`'s, built from its pieces (its window, spread,
threshold and run trimming; only the streaming is here): a sample is still when the spread of
the accelerometer (and gyroscope) over a window around it is below a few times the capture's
5th-percentile spread; runs are trimmed by half a window at each end and kept from a minimum
length. Here the windowed spreads are computed per chunk (with a window's overlap on each
side, so the poses are bit for bit those of `label_poses`), the percentile is found exactly
by narrowing histograms over the spreads, and the runs are followed across chunks: memory
stays flat.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator

import numpy as np
from numpy.typing import NDArray

from imulab.calibration.static_detection import kept_run, spread

Arr = NDArray[np.float64]
Chunks = Callable[[], Iterator[Arr]]  # a fresh pass over some values, a chunk at a time
BINS = 4096
COLLECT = 1 << 16  # a histogram bin this small is sorted in memory


def order_statistic(chunks: Chunks, k: int) -> float:
    """The k-th smallest (from 0) of the values the passes give, in bounded memory: each
    pass histograms the values in the range still holding it and narrows to its bin."""
    n, lo, hi = 0, math.inf, -math.inf
    for c in chunks():
        if len(c):
            n, lo, hi = n + len(c), min(lo, float(c.min())), max(hi, float(c.max()))
    if not 0 <= k < n:
        raise IndexError(f"order statistic {k} of {n} values")
    hi, below = float(np.nextafter(hi, math.inf)), 0
    while True:  # each pass narrows [lo, hi) by BINS (at most ~90 passes in float64)
        edges = np.linspace(lo, hi, BINS + 1)
        counts = np.zeros(BINS, dtype=np.int64)
        for c in chunks():
            c = c[(c >= lo) & (c < hi)]
            idx = np.clip(np.searchsorted(edges, c, side="right") - 1, 0, BINS - 1)
            counts += np.bincount(idx, minlength=BINS)
        b = int(np.searchsorted(np.cumsum(counts), k - below, side="right"))
        below += int(counts[:b].sum())
        lo, hi = float(edges[b]), float(edges[b + 1]) if b + 1 < BINS else hi
        if counts[b] <= COLLECT or not np.nextafter(lo, math.inf) < hi:
            picked = [c[(c >= lo) & (c < hi)] for c in chunks()]
            return float(np.sort(np.concatenate(picked))[k - below])


def percentile(chunks: Chunks, n: int, q: float) -> float:
    """numpy's default (linear) percentile of n values, from two order statistics."""
    pos = q / 100 * (n - 1)
    k = math.floor(pos)
    a = order_statistic(chunks, k)
    if k + 1 >= n or pos == k:
        return a
    b = order_statistic(chunks, k + 1)
    return a + (b - a) * (pos - k)


def spreads(blocks: Iterator[tuple[Arr, int, int]], w: int) -> Iterator[Arr]:
    """Each sample's windowed spread (√Σ variance over the axes), from blocks of samples
    (values, samples of overlap before, after) whose overlap is ≥ a window where the capture
    goes on."""
    for values, before, after in blocks:
        s = spread(values, w)
        yield s[before : len(s) - after]


def still_runs(
    quiet: Iterator[NDArray[np.bool_]], w: int, t_at: Callable[[int], float]
) -> list[tuple[int, int]]:
    """(start, stop) of the kept still runs, from the still flags a chunk at a time:
    trimmed and kept as `static_detection.kept_run` says."""
    runs: list[tuple[int, int]] = []
    start, offset, previous = 0, 0, False

    def close(begin: int, end: int) -> None:
        kept = kept_run(begin, end, w, t_at)
        if kept is not None:
            runs.append(kept)

    for flags in quiet:
        if not len(flags):
            continue
        steps = np.diff(flags.astype(np.int8), prepend=np.int8(previous))
        for edge in np.flatnonzero(steps).tolist():
            if flags[edge]:
                start = offset + edge
            else:
                close(start, offset + edge)
        offset += len(flags)
        previous = bool(flags[-1])
    if previous:
        close(start, offset)
    return runs


def labels(runs: list[tuple[int, int]], first: int, n: int) -> NDArray[np.int64]:
    """Pose index (−1: not still) of samples first … first + n − 1."""
    pose = np.full(n, -1, dtype=np.int64)
    for i, (start, stop) in enumerate(runs):
        a, b = max(start, first), min(stop, first + n)
        if a < b:
            pose[a - first : b - first] = i
    return pose
