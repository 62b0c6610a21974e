"""A device clock that can run faster than real time."""

from __future__ import annotations

import math
import threading
import time

MIN_SPEED = 0.01  # slower than this, a simulated rig is just stuck
MIN_WAIT_S = 0.002  # real seconds: shorter waits are left to add up (a 20× line is 0.7 ms)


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
        self._limit = math.inf  # at most this fast until lifted (see `limit`)
        self._t = 0.0
        self._wall_start = time.monotonic()
        self._lock = threading.Lock()

    @property
    def pace(self) -> float:
        """How many simulated seconds pass in a real one now: `speed`, or less if limited."""
        return min(self.speed, self._limit)

    def limit(self, speed: float | None) -> None:
        """Run at most `speed`× real time from now on (None: at the clock's own speed again).

        The schedule starts afresh from now, so no time is owed or lent across the change."""
        with self._lock:
            self._limit = math.inf if speed is None else max(speed, MIN_SPEED)
            if math.isfinite(self.pace):
                self._wall_start = time.monotonic() - self._t / self.pace

    def now(self) -> float:
        """Simulated seconds since the rig was connected."""
        return self._t  # one attribute read is atomic: no lock (it is read ~5x a line)

    def sleep(self, seconds: float) -> None:
        """Let `seconds` of simulated time pass."""
        if seconds <= 0:
            return
        with self._lock:
            self._t += seconds
            target = self._t
            pace = self.pace
        if math.isfinite(pace) and not self.deadline_paced:
            time.sleep(seconds / pace)
        elif math.isfinite(pace):
            wait = self._wall_start + target / pace - time.monotonic()
            if wait <= 0:
                # Behind (the reader computes more than a line's budget): no debt to catch
                # up later, the schedule starts afresh from now. No sleep(0) either: the
                # interpreter's switch interval shares it with other threads already, and a
                # reader that gave it up on every line would get it back only after the other
                # thread's slice (a fit beside a sweep stalled the sweep).
                with self._lock:
                    self._wall_start -= wait
            elif wait >= MIN_WAIT_S:
                time.sleep(wait)
            # a shorter wait is added to the next one: waking a thread costs more than a line
