"""A device clock that can run faster than real time."""

from __future__ import annotations

import math
import threading
import time


class SimClock:
    """Simulated time: sleep() advances it, taking `1/speed` of the time in real seconds.

    speed=math.inf never waits (CLI sweeps and tests); speed=1 is real time (a demo).
    """

    def __init__(self, speed: float = 1.0) -> None:
        if not speed > 0:
            raise ValueError(f"clock speed must be positive, got {speed}")
        self.speed = speed
        self._t = 0.0
        self._lock = threading.Lock()

    def now(self) -> float:
        """Simulated seconds since the rig was connected."""
        with self._lock:
            return self._t

    def sleep(self, seconds: float) -> None:
        """Let `seconds` of simulated time pass."""
        if seconds <= 0:
            return
        if math.isfinite(self.speed):
            time.sleep(seconds / self.speed)
        with self._lock:
            self._t += seconds
