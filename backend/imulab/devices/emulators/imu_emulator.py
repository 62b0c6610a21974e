"""The Teensy's IMU stream behind a pseudo-terminal: the simulated MPU-9250's counts as
protocol lines, paced by the simulator's clock. Faults: garbage bytes between lines, a
stalled stream, an unplugged device (the port goes quiet for good)."""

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
        self._rng = random.Random(seed)
        self.start()

    def _serve_once(self) -> None:
        if self.faults.unplugged or self.faults.stalled:
            time.sleep(self.POLL_S)
            return
        line = self.imu.read_counts()
        data = encode(replace(line, t_us=line.t_us % WRAP_US))
        if self._rng.random() < self.faults.truncate_probability:
            data = data[: self._rng.randrange(5, len(data) - 3)]
        if self._rng.random() < self.faults.garbage_probability:
            data = bytes(self._rng.randrange(256) for _ in range(self._rng.randrange(1, 20))) + data
        if not self._write(data):
            self.overruns += 1
