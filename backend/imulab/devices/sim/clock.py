"""A device clock that can run faster than real time."""

from __future__ import annotations

import math
import threading
import time

MIN_SPEED = 0.01  # slower than this, a simulated rig is just stuck


class SimClock:
    """Simulated time: sleep() advances it, taking `1/speed` of the time in real seconds.

    speed=math.inf never waits (CLI sweeps and tests); speed=1 is real time (a demo).
    At a finite speed, sleeps aim at wall-clock deadlines, so the time spent computing
    between sleeps does not slow the simulated devices down (as a real IMU streams at its
    rate whatever its reader does), as long as the reader keeps up.
    """

    def __init__(self, speed: float = 1.0, deadline_paced: bool = True) -> None:
        if not speed >= MIN_SPEED:
            raise ValueError(f"clock speed must be at least {MIN_SPEED}, got {speed}")
        self.speed = speed
        # False: every sleep takes its own length / speed (compute time adds up), as a
        # serial link's lines each take their transfer time: the emulators pace this way.
        self.deadline_paced = deadline_paced
        self._t = 0.0
        self._wall_start = time.monotonic()
        self._lock = threading.Lock()

    def now(self) -> float:
        """Simulated seconds since the rig was connected."""
        with self._lock:
            return self._t

    def sleep(self, seconds: float) -> None:
        """Let `seconds` of simulated time pass."""
        if seconds <= 0:
            return
        with self._lock:
            self._t += seconds
            target = self._t
        if math.isfinite(self.speed) and not self.deadline_paced:
            time.sleep(seconds / self.speed)
        elif math.isfinite(self.speed):
            wait = self._wall_start + target / self.speed - time.monotonic()
            if wait <= 0:
                # Behind (the reader computes more than a line's budget): no debt to catch
                # up later, the schedule starts afresh from now; sleep(0) still lets other
                # threads (a fit, the web server) have the interpreter.
                with self._lock:
                    self._wall_start -= wait
                wait = 0.0
            time.sleep(wait)
