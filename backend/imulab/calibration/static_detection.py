"""Finding the still intervals of a capture without a rig (imu_tk's approach).

A sample is still when the spread of the accelerometer (and gyroscope) over a window
around it is small compared with the quietest stretch of the capture; still
runs shorter than a minimum duration are dropped. Each kept run becomes a pose.
"""

from __future__ import annotations

import itertools

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import uniform_filter1d

Arr = NDArray[np.float64]
WINDOW_S = 1.0
MIN_STILL_S = 1.0
THRESHOLD_FACTOR = 3.0


def _quiet(values: Arr, w: int) -> NDArray[np.bool_]:
    """Samples whose windowed spread is within a few times the capture's quietest."""
    mean = uniform_filter1d(values, w, axis=0, mode="nearest")
    mean_sq = uniform_filter1d(values**2, w, axis=0, mode="nearest")
    spread = np.sqrt(np.clip(mean_sq - mean**2, 0.0, None).sum(axis=1))
    return np.asarray(spread < THRESHOLD_FACTOR * max(float(np.percentile(spread, 5)), 1e-12))


def still_intervals(
    t: Arr,
    acc: Arr,
    gyro: Arr | None = None,
    window_s: float = WINDOW_S,
    min_still_s: float = MIN_STILL_S,
) -> list[slice]:
    """Slices of samples that are still (accelerometer, and gyroscope if given), in order.

    The gyroscope matters where a turn leaves gravity alone (about the vertical).
    """
    if len(t) < 3 or not t[-1] > t[0]:
        return []
    dt = float(t[-1] - t[0]) / (len(t) - 1)  # not the median step: stamps may repeat
    w = max(3, round(window_s / dt))
    still = _quiet(acc, w)
    if gyro is not None:
        still &= _quiet(gyro, w)
    edges = np.flatnonzero(np.diff(still.astype(np.int8))) + 1
    bounds = np.concatenate([[0], edges, [len(still)]])
    runs = []
    for start, stop in itertools.pairwise(bounds):
        if not still[start]:
            continue
        # trim half a window at each end: the spread there still sees the motion
        start, stop = int(start) + w // 2, int(stop) - w // 2
        if stop - start >= 2 and t[stop - 1] - t[start] >= min_still_s:
            runs.append(slice(start, stop))
    return runs


def label_poses(t: Arr, acc: Arr, gyro: Arr | None = None) -> NDArray[np.int64]:
    """Pose index per sample: 0, 1, … for the still intervals, −1 elsewhere."""
    pose = np.full(len(t), -1, dtype=np.int64)
    for i, run in enumerate(still_intervals(t, acc, gyro)):
        pose[run] = i
    return pose
