"""Finding the still intervals of a capture without a rig (imu_tk's approach).

A sample is still when the spread of the accelerometer (and gyroscope) over a window
around it is small compared with the quietest stretch of the capture; still
runs shorter than a minimum duration are dropped. Each kept run becomes a pose.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import uniform_filter1d

Arr = NDArray[np.float64]
WINDOW_S = 1.0
MIN_STILL_S = 1.0
THRESHOLD_FACTOR = 3.0


def window_samples(n: int, t_first: float, t_last: float, window_s: float = WINDOW_S) -> int:
    """The spread's window in samples for n samples from t_first to t_last (s)."""
    dt = (t_last - t_first) / (n - 1)  # not the median step: stamps may repeat
    return max(3, round(window_s / dt))


def spread(values: Arr, w: int) -> Arr:
    """Each sample's spread over a w-sample window around it: √Σ over the axes of the
    windowed variance (values (n, axes), in their unit)."""
    mean = uniform_filter1d(values, w, axis=0, mode="nearest")
    mean_sq = uniform_filter1d(values**2, w, axis=0, mode="nearest")
    return np.asarray(np.sqrt(np.clip(mean_sq - mean**2, 0.0, None).sum(axis=1)))


def threshold(fifth_percentile: float) -> float:
    """The spread below which a sample is still: a few times the capture's quietest
    (its 5th-percentile spread)."""
    return THRESHOLD_FACTOR * max(fifth_percentile, 1e-12)


def kept_run(
    start: int, stop: int, w: int, t_at: Callable[[int], float], min_still_s: float = MIN_STILL_S
) -> tuple[int, int] | None:
    """A still run [start, stop) trimmed by half a window at each end (the spread there
    still sees the motion), or None when what is left is shorter than min_still_s."""
    start, stop = start + w // 2, stop - w // 2
    if stop - start >= 2 and t_at(stop - 1) - t_at(start) >= min_still_s:
        return start, stop
    return None


def _quiet(values: Arr, w: int) -> NDArray[np.bool_]:
    """Samples whose windowed spread is within a few times the capture's quietest."""
    s = spread(values, w)
    return np.asarray(s < threshold(float(np.percentile(s, 5))))


def still_intervals(
    t: Arr,
    acc: Arr,
    gyro: Arr | None = None,
    window_s: float = WINDOW_S,
    min_still_s: float = MIN_STILL_S,
) -> list[slice]:
    """Slices of samples that are still (accelerometer, and gyroscope if given), in order.

    The gyroscope matters where a turn leaves gravity alone (about the vertical). The
    streaming variant for captures that do not fit in memory (`interop.rosbag_still`) is
    built from the same pieces: window_samples, spread, threshold, kept_run.
    """
    if len(t) < 3 or not t[-1] > t[0]:
        return []
    w = window_samples(len(t), float(t[0]), float(t[-1]), window_s)
    still = _quiet(acc, w)
    if gyro is not None:
        still &= _quiet(gyro, w)
    edges = np.flatnonzero(np.diff(still.astype(np.int8))) + 1
    bounds = np.concatenate([[0], edges, [len(still)]])
    runs = []
    for start, stop in itertools.pairwise(bounds):
        if not still[start]:
            continue
        kept = kept_run(int(start), int(stop), w, lambda i: float(t[i]), min_still_s)
        if kept is not None:
            runs.append(slice(*kept))
    return runs


def label_poses(t: Arr, acc: Arr, gyro: Arr | None = None) -> NDArray[np.int64]:
    """Pose index per sample: 0, 1, … for the still intervals, −1 elsewhere."""
    pose = np.full(len(t), -1, dtype=np.int64)
    for i, run in enumerate(still_intervals(t, acc, gyro)):
        pose[run] = i
    return pose
