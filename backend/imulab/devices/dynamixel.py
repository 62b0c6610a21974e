"""The servo bus on dynamixel-sdk, Protocol 1.0 (AX-12A), implementing ServoBus.

One owner: every transaction goes through one lock (the SDK is not thread-safe). Goals go
out together with GroupSyncWrite; Protocol 1.0 has no sync read, so each servo is read on
its own. A missed or corrupt status packet is asked for again, up to RETRIES times with a
growing backoff (a USB adapter's latency spike, a late packet), and counted; only a servo
that stays silent is reported, in words.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import TypeVar

import dynamixel_sdk as dxl

from imulab.devices import ax12
from imulab.devices.interfaces import DeviceError

T = TypeVar("T")
RETRIES = 3
# Answers worth asking again for: the packet may come late or garbled, the servo is there.
TRANSIENT = {dxl.COMM_RX_TIMEOUT, dxl.COMM_RX_CORRUPT, dxl.COMM_RX_FAIL}
COMM_WORDS = {
    dxl.COMM_RX_TIMEOUT: ax12.NO_ANSWER,
    dxl.COMM_RX_CORRUPT: "answers with corrupted packets: check the cable and the baud rate",
    dxl.COMM_TX_FAIL: "cannot be written to: is the port still there?",
    dxl.COMM_PORT_BUSY: "port busy",
}


class _PortHandler(dxl.PortHandler):  # type: ignore[misc]
    """The SDK's port with its status-packet timeout built on `latency_ms` instead of the
    SDK's fixed 16 ms (an FTDI adapter's default latency timer)."""

    def __init__(self, port: str, latency_ms: float) -> None:
        super().__init__(port)
        self.latency_ms = latency_ms

    def setPacketTimeout(self, packet_length: int) -> None:  # the SDK calls it by this name
        self.packet_start_time = self.getCurrentTime()
        self.packet_timeout = self.tx_time_per_byte * packet_length + 2.0 * self.latency_ms + 2.0

    def backoff_s(self, attempt: int) -> float:
        """How long to wait before asking again: a late packet arrives, then is flushed
        (it would otherwise be read as the answer to the next question)."""
        return (2.0 * self.latency_ms + 2.0) / 1000.0 * (attempt + 1)


class DynamixelBus:
    """AX-12A servos on one serial port (a U2D2, a USB2AX, or an emulator's pseudo-terminal).

    `latency_ms` is how late a status packet may arrive beyond its transfer time, halved."""

    def __init__(
        self, port: str, baud: int = 1_000_000, latency_ms: float = dxl.port_handler.LATENCY_TIMER
    ) -> None:
        self.port_name = port
        self.latency_ms = latency_ms
        self._port = _PortHandler(port, latency_ms)
        self._packets = dxl.PacketHandler(1.0)
        self._lock = threading.Lock()
        self._retries: dict[int, int] = {}
        try:
            opened = self._port.openPort() and self._port.setBaudRate(baud)
        except OSError as exc:  # termios' errors carry no strerror: say what it means
            reason = exc.strerror or "it is not a serial port"
            raise DeviceError(f"cannot open the servo port {port}: {reason}") from exc
        if not opened:
            raise DeviceError(f"cannot open the servo port {port} at {baud} baud")

    def _transact(self, servo_id: int, what: str, call: Callable[[], tuple[T, int, int]]) -> T:
        with self._lock:
            for attempt in range(RETRIES + 1):
                value, result, error = call()
                if result == dxl.COMM_SUCCESS:
                    break
                if attempt == RETRIES or result not in TRANSIENT:
                    words = COMM_WORDS.get(result, self._packets.getTxRxResult(result))
                    tries = f"; asked {attempt + 1} times" if attempt else ""
                    raise DeviceError(
                        f"servo {servo_id} {words} (while reading/writing {what}{tries})"
                    )
                self._retries[servo_id] = self._retries.get(servo_id, 0) + 1
                time.sleep(self._port.backoff_s(attempt))
                self._port.clearPort()
        if error:
            raise DeviceError(f"servo {servo_id} reports: {ax12.describe_error(error)}")
        return value

    def _write1(self, servo_id: int, address: int, value: int, what: str) -> None:
        self._transact(
            servo_id,
            what,
            lambda: (None, *self._packets.write1ByteTxRx(self._port, servo_id, address, value)),
        )

    def _write2(self, servo_id: int, address: int, value: int, what: str) -> None:
        self._transact(
            servo_id,
            what,
            lambda: (None, *self._packets.write2ByteTxRx(self._port, servo_id, address, value)),
        )

    def _read1(self, servo_id: int, address: int, what: str) -> int:
        return self._transact(
            servo_id, what, lambda: self._packets.read1ByteTxRx(self._port, servo_id, address)
        )

    def _read2(self, servo_id: int, address: int, what: str) -> int:
        return self._transact(
            servo_id, what, lambda: self._packets.read2ByteTxRx(self._port, servo_id, address)
        )

    # --- ServoBus -----------------------------------------------------------------------------
    def ping(self, servo_id: int) -> int:
        model = self._transact(servo_id, "ping", lambda: self._packets.ping(self._port, servo_id))
        if model != ax12.AX12_MODEL_NUMBER:
            raise DeviceError(f"servo {servo_id} is model {model}, not an AX-12A (12)")
        return int(model)

    def set_torque(self, servo_id: int, enabled: bool) -> None:
        self._write1(servo_id, ax12.ADDR_TORQUE_ENABLE, int(enabled), "torque")

    def set_moving_speed(self, servo_id: int, speed_unit: int) -> None:
        self._write2(servo_id, ax12.ADDR_MOVING_SPEED, speed_unit, "moving speed")

    def set_goals(self, goals: dict[int, int]) -> None:
        group = dxl.GroupSyncWrite(self._port, self._packets, ax12.ADDR_GOAL_POSITION, 2)
        for servo_id, goal in goals.items():
            group.addParam(servo_id, [dxl.DXL_LOBYTE(goal), dxl.DXL_HIBYTE(goal)])
        with self._lock:
            result = group.txPacket()
        if result != dxl.COMM_SUCCESS:
            raise DeviceError(
                f"goal positions not sent: {self._packets.getTxRxResult(result).split('] ')[-1]}"
            )

    def present_position(self, servo_id: int) -> int:
        return self._read2(servo_id, ax12.ADDR_PRESENT_POSITION, "present position")

    def is_moving(self, servo_id: int) -> bool:
        return bool(self._read1(servo_id, ax12.ADDR_MOVING, "moving flag"))

    def retries(self, servo_id: int) -> int:
        with self._lock:
            return self._retries.get(servo_id, 0)

    # --- health, for the operator ------------------------------------------------------------
    def health(self, servo_id: int) -> dict[str, float]:
        """Temperature (°C), voltage (V) and load (share of the torque limit, signed)."""
        load = self._read2(servo_id, ax12.ADDR_PRESENT_LOAD, "load")
        return {
            "temperature_c": float(
                self._read1(servo_id, ax12.ADDR_PRESENT_TEMPERATURE, "temperature")
            ),
            "voltage_v": self._read1(servo_id, ax12.ADDR_PRESENT_VOLTAGE, "voltage") / 10.0,
            "load": (load & 0x3FF) / 1023.0 * (-1 if load & 0x400 else 1),
        }

    def close(self) -> None:
        with self._lock:
            self._port.closePort()
