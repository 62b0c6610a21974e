"""The emulated rig: the simulator's physics behind pseudo-terminals, driven by the real
drivers (dynamixel-sdk for the servos, pyserial for the IMU), exactly as hardware would be."""

from __future__ import annotations

import math
import time

from imulab.calibration.ground_truth import GroundTruth
from imulab.devices import faults
from imulab.devices.description import BackendDescription, BackendPorts
from imulab.devices.dynamixel import DynamixelBus
from imulab.devices.emulators.ax12_emulator import Ax12Emulator
from imulab.devices.emulators.imu_emulator import ImuEmulator
from imulab.devices.imu_serial import SerialImu
from imulab.devices.sim.rig import SimRig
from imulab.rig.config import RigConfig


class WallClock:
    """Real time: what a rig with real devices lives in."""

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds)


EMULATOR_LATENCY_MS = 100.0
# The IMU emulator is a thread of this process too: on a loaded machine it can be starved
# for a second, which a Teensy's own processor never is.
EMULATOR_STALL_S = 5.0


class EmulatedRig:
    """A RigBackend whose devices are emulated on ptys; `speed` runs their physics faster."""

    name = "emulated"

    def __init__(
        self, config: RigConfig, seed: int = 0, speed: float = 1.0, run_seed: int | None = None
    ) -> None:
        if not math.isfinite(speed):
            speed = 1.0  # serial devices live in real time (a faster clock is allowed)
        self.physics = SimRig(config, seed=seed, speed=speed, run_seed=run_seed)
        # A serial link paces its lines one transfer time each, however late the reader is.
        self.physics.clock.deadline_paced = False
        ids = [j.servo_id for j in config.joints]
        self.servo_emulator = Ax12Emulator(self.physics.servos, ids, seed)
        self.imu_emulator = ImuEmulator(self.physics.imu, seed)
        self.clock = WallClock()
        # The emulator is a thread of this process: it answers once it gets the GIL, which
        # a busy server can hold for tens of ms; a servo answers within 0.5 ms.
        self.servos = DynamixelBus(self.servo_emulator.path, latency_ms=EMULATOR_LATENCY_MS)
        # the lines' timestamps are the physics' time: their rate there is the link's
        self.imu = SerialImu(
            self.imu_emulator.path,
            config.imu.baud,
            config.imu.sample_rate_hz,
            stall_s=EMULATOR_STALL_S,
            line_delay_s=0.0,
        )
        self.speed = speed

    def remounted(self, mount: int) -> None:
        self.physics.remounted(mount)

    def truth(self) -> GroundTruth:
        return self.physics.truth()

    def describe(self) -> BackendDescription:
        return BackendDescription(
            kind="emulated",
            rig=self.physics.config.name,
            seed=self.physics.seed,
            device_id=f"sim-imu-{self.physics.seed}",  # the same simulated part
            clock_speed=self.speed,
            sample_rate_hz=self.physics.imu.sample_rate_hz,
            ports=BackendPorts(servos=self.servo_emulator.path, imu=self.imu_emulator.path),
        )

    # --- faults an operator can rehearse (FaultInjector): the emulators misbehave, so the
    # real drivers see them as they would on hardware
    def inject_fault(self, name: str) -> None:
        faults.inject(name, self.servo_emulator.faults, self.imu_emulator.faults)

    def clear_faults(self) -> None:
        self.servo_emulator.faults.clear()
        self.imu_emulator.faults.clear()

    def active_faults(self) -> list[str]:
        return faults.active(self.servo_emulator.faults, self.imu_emulator.faults)

    def close(self) -> None:
        self.imu_emulator.close()
        self.servo_emulator.close()
        self.imu.close()
        self.servos.close()
