"""The real rig: AX-12A servos over dynamixel-sdk and the Teensy's IMU stream over pyserial,
on the ports the rig config names."""

from __future__ import annotations

from imulab.devices.description import BackendDescription, BackendPorts
from imulab.devices.dynamixel import DynamixelBus
from imulab.devices.emulated import WallClock
from imulab.devices.imu_serial import SerialImu
from imulab.devices.interfaces import DeviceError
from imulab.devices.ports import resolve_port
from imulab.rig.config import RigConfig


class RealRig:
    name = "real"

    def __init__(self, config: RigConfig) -> None:
        ports = config.ports
        if ports.servos is None or ports.imu is None:
            raise DeviceError("the rig config names no [ports] servos / imu: see `imulab ports`")
        self.config = config
        self.clock = WallClock()
        self.servos = DynamixelBus(
            resolve_port(ports.servos), ports.servo_baud, latency_ms=ports.servo_latency_ms
        )
        try:
            self.imu = SerialImu(
                resolve_port(ports.imu),
                config.imu.baud,
                config.imu.sample_rate_hz,
                stall_s=ports.imu_stall_s,
            )
        except DeviceError:
            self.servos.close()
            raise

    def remounted(self, mount: int) -> None:
        """The operator did it; nothing to tell the devices."""

    def describe(self) -> BackendDescription:
        return BackendDescription(
            kind="real",
            rig=self.config.name,
            seed=None,
            device_id=self.imu.port_name,  # a /dev/serial/by-id name carries the serial
            clock_speed=1.0,
            sample_rate_hz=self.imu.sample_rate_hz,
            ports=BackendPorts(servos=self.servos.port_name, imu=self.imu.port_name),
        )

    def close(self) -> None:
        self.imu.close()
        self.servos.close()
