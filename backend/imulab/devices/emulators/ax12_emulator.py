"""AX-12A servos behind a pseudo-terminal, speaking Dynamixel Protocol 1.0.

The control table is backed by the simulator's servo physics; PING, READ, WRITE and
SYNC WRITE are answered as the e-manual describes, with the status error bits. Faults can
be injected while it runs (no reply, corrupted checksums, late replies, error bits, a
stalled servo).
"""

from __future__ import annotations

import random
import time

from imulab.devices import ax12
from imulab.devices.emulators.pty_device import PtyDevice
from imulab.devices.faults import ServoFaults
from imulab.devices.interfaces import DeviceError
from imulab.devices.sim.servo import SimServoBus

INST_PING, INST_READ, INST_WRITE, INST_SYNC_WRITE = 0x01, 0x02, 0x03, 0x83
BROADCAST = 0xFE


def checksum(body: bytes) -> int:
    return ~sum(body) & 0xFF


class Ax12Emulator(PtyDevice):
    def __init__(self, bus: SimServoBus, ids: list[int], seed: int = 0) -> None:
        super().__init__("ax12")
        self.bus, self.ids = bus, set(ids)
        self.faults = ServoFaults()
        self._buffer = bytearray()
        self._rng = random.Random(seed)
        self.status_packets = 0
        self.start()

    # --- the control table -----------------------------------------------------------------
    def _table_read(self, servo_id: int, address: int, length: int) -> bytes:
        values = {
            ax12.ADDR_MODEL_NUMBER: ax12.AX12_MODEL_NUMBER & 0xFF,
            ax12.ADDR_MODEL_NUMBER + 1: ax12.AX12_MODEL_NUMBER >> 8,
            2: 24,  # firmware version
            ax12.ADDR_ID: servo_id,
            ax12.ADDR_BAUD_RATE: 1,  # 1 Mbps
        }
        health = self.bus.health(servo_id)
        values[ax12.ADDR_PRESENT_VOLTAGE] = round(health["voltage_v"] * 10)
        values[ax12.ADDR_PRESENT_TEMPERATURE] = round(health["temperature_c"])
        position = self.bus.present_position(servo_id)
        values[ax12.ADDR_PRESENT_POSITION] = position & 0xFF
        values[ax12.ADDR_PRESENT_POSITION + 1] = position >> 8
        values[ax12.ADDR_MOVING] = int(self.bus.is_moving(servo_id))
        # Present load: bits 0-9 the magnitude (of 1023), bit 10 the direction (set: negative).
        load = round(abs(health["load"]) * 1023) | (0x400 if health["load"] < 0 else 0)
        values[ax12.ADDR_PRESENT_LOAD] = load & 0xFF
        values[ax12.ADDR_PRESENT_LOAD + 1] = load >> 8
        return bytes(values.get(address + i, 0) for i in range(length))

    def _table_write(self, servo_id: int, address: int, data: bytes) -> int:
        """Apply a write; the status error byte it earns."""
        try:
            if address == ax12.ADDR_TORQUE_ENABLE:
                self.bus.set_torque(servo_id, bool(data[0]))
            elif address == ax12.ADDR_GOAL_POSITION and len(data) >= 2:
                if servo_id not in self.faults.stalled:
                    self.bus.set_goals({servo_id: data[0] | data[1] << 8})
            elif address == ax12.ADDR_MOVING_SPEED and len(data) >= 2:
                self.bus.set_moving_speed(servo_id, data[0] | data[1] << 8)
        except DeviceError:
            return 0x08  # range error
        return 0

    # --- packets --------------------------------------------------------------------------
    def _status(self, servo_id: int, error: int, params: bytes = b"") -> None:
        if servo_id in self.faults.silent:
            return
        error |= self.faults.error_bits.get(servo_id, 0)
        body = bytes([servo_id, len(params) + 2, error]) + params
        chk = checksum(body)
        if self._rng.random() < self.faults.corrupt_probability:
            chk ^= 0x5A
        self.status_packets += 1
        if self.faults.response_delay_s > 0:
            time.sleep(self.faults.response_delay_s)
        if self.faults.late_every and self.status_packets % self.faults.late_every == 0:
            time.sleep(self.faults.late_by_s)
        self._write(b"\xff\xff" + body + bytes([chk]))

    def _handle(self, servo_id: int, instruction: int, params: bytes) -> None:
        if instruction == INST_SYNC_WRITE and servo_id == BROADCAST:
            address, size = params[0], params[1]
            for k in range(2, len(params), size + 1):
                target = params[k]
                if target in self.ids:
                    self._table_write(target, address, params[k + 1 : k + 1 + size])
            return
        if servo_id not in self.ids:
            return  # nobody on the bus with that id: silence, as on a real bus
        if instruction == INST_PING:
            self._status(servo_id, 0)
        elif instruction == INST_READ:
            self._status(servo_id, 0, self._table_read(servo_id, params[0], params[1]))
        elif instruction == INST_WRITE:
            self._status(servo_id, self._table_write(servo_id, params[0], params[1:]))
        else:
            self._status(servo_id, 0x40)

    def _serve_once(self) -> None:
        self._buffer += self._read_available(self.POLL_S)
        while True:
            start = self._buffer.find(b"\xff\xff")
            if start < 0:
                self._buffer.clear()
                return
            del self._buffer[:start]
            if len(self._buffer) < 4:
                return
            servo_id, length = self._buffer[2], self._buffer[3]
            if len(self._buffer) < 4 + length:
                return
            packet = bytes(self._buffer[: 4 + length])
            del self._buffer[: 4 + length]
            instruction, params, chk = packet[4], packet[5:-1], packet[-1]
            if checksum(packet[2:-1]) != chk:
                if servo_id in self.ids:
                    self._status(servo_id, 0x10)
                continue
            self._handle(servo_id, instruction, params)
