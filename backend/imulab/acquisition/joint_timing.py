"""Joint angles at each moving sample's own time.

The executor polls the servos, then reads the IMU lines that arrived. A sample recorded while
the arm moves lies between two polls, so the angle read just before it is up to a poll (and
a line's transfer) old: at 180°/s, 15 ms is 2.7°. Here each poll's angles are placed on the
IMU's clock and interpolated to every moving sample's time.

The servos are read on the host's clock, the samples carry the IMU's: `ClockMap` fits
sensor time ≈ offset + rate · host time from the pairs (host time after a burst, the newest
sample's stamp), which covers a simulated clock (rate 1, no offset), an emulated one that
runs faster than real time and a Teensy's micros() (any offset, its crystal's drift). The
newest line of a burst was stamped one transfer time before it arrived: that delay is the
IMU link's, added back.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from numpy.typing import NDArray

Arr = NDArray[np.float64]
WINDOW = 400  # pairs kept (a few seconds of the stream): the map follows drift


class ClockMap:
    """Host seconds → IMU seconds, least squares over the latest pairs."""

    def __init__(self, window: int = WINDOW) -> None:
        # the pairs' two halves apart: an array of floats is made from each at C speed, where
        # one of (host, sensor) tuples took ~0.7 ms, once a pose
        self._host: deque[float] = deque(maxlen=window)
        self._sensor: deque[float] = deque(maxlen=window)

    def add(self, host_s: float, sensor_s: float) -> None:
        self._host.append(float(host_s))
        self._sensor.append(float(sensor_s))

    def sensor_time(self, host_s: Arr) -> Arr:
        """The IMU's clock at these host times."""
        if not self._host:
            raise ValueError("no (host, sensor) time pairs yet")
        n = len(self._host)
        h = np.fromiter(self._host, dtype=float, count=n)
        s = np.fromiter(self._sensor, dtype=float, count=n)
        if len(h) < 3 or np.ptp(h) <= 0:
            return np.asarray(host_s) + float(np.mean(s - h))
        h0, s0 = float(h.mean()), float(s.mean())
        rate = float(np.sum((h - h0) * (s - s0)) / np.sum((h - h0) ** 2))
        return s0 + rate * (np.asarray(host_s) - h0)


def interpolate_joints(read_times: Arr, q_read: Arr, sample_times: Arr) -> Arr:
    """(n, 2) joint angles at `sample_times` from reads (times (k,), angles (k, 2)); held
    at the first and last read beyond them."""
    order = np.argsort(read_times, kind="stable")
    t, q = read_times[order], q_read[order]
    return np.column_stack([np.interp(sample_times, t, q[:, j]) for j in range(q.shape[1])])
