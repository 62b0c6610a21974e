"""The Teensy's IMU stream behind a pseudo-terminal: the simulated MPU-9250's counts as
protocol lines, paced by the simulator's clock. Faults: garbage bytes between lines, lines
cut short or garbled inside, a stalled stream, an unplugged device (the port goes quiet for
good)."""

from __future__ import annotations

import random
import time
from dataclasses import replace

from imulab.devices.emulators.pty_device import PtyDevice
from imulab.devices.faults import StreamFaults
from imulab.devices.imu_protocol import WRAP_US, encode
from imulab.devices.sim.imu import SimImu


class ImuEmulator(PtyDevice):
    def __init__(self, imu: SimImu, seed: int = 0) -> None:
        super().__init__("imu")
        self.imu = imu
        self.faults = StreamFaults()
        self.overruns = 0
        self.lines_sent = 0
        self._rng = random.Random(seed)
        self.start()

    def _serve_once(self) -> None:
        if self.faults.unplugged or self.faults.stalled:
            time.sleep(self.POLL_S)
            return
        line = self.imu.read_counts()
        data = encode(replace(line, t_us=line.t_us % WRAP_US))
        self.lines_sent += 1
        every = self.faults.corrupt_every
        if every and self.lines_sent % every == 0:
            data = garbled(data)
        if self._rng.random() < self.faults.truncate_probability:
            data = data[: self._rng.randrange(5, len(data) - 3)]
        if self._rng.random() < self.faults.garbage_probability:
            data = bytes(self._rng.randrange(256) for _ in range(self._rng.randrange(1, 20))) + data
        if not self._write(data):
            self.overruns += 1


def garbled(line: bytes) -> bytes:
    """The line with one digit of its payload changed: still a line, its checksum wrong
    (noise on the link flips a bit, the frame survives)."""
    at = next(i for i, b in enumerate(line) if i > 1 and chr(b).isdigit())
    digit = line[at] - ord("0")
    return line[:at] + bytes([ord("0") + (digit + 1) % 10]) + line[at + 1 :]
