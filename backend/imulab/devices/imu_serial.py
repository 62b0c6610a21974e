"""The IMU reader on pyserial: lines of the imulab protocol in, ImuSamples out.

Resynchronises after garbage or partial lines, counts dropped (sequence gaps in the
sensor time) and corrupt lines, unwraps the Teensy's 32-bit microsecond clock, and reports
a stalled stream as a DeviceError.
"""

from __future__ import annotations

import time

import serial

from imulab.devices.imu_format import sample_from_counts
from imulab.devices.imu_protocol import STALL_S, WRAP_US, LineError, decode, stall_message
from imulab.devices.interfaces import DeviceError, ImuSample


class SerialImu:
    """ImuStream over a serial port (the Teensy's USB or Bluetooth serial, or an emulator)."""

    def __init__(
        self,
        port: str,
        baud: int = 57600,
        sample_rate_hz: float = 57600 / 850,
        stall_s: float = STALL_S,
        line_delay_s: float | None = None,
    ) -> None:
        """`line_delay_s`: a line's transfer time; None: one line's worth at `baud` (a
        pseudo-terminal carries it at once, so an emulator passes 0)."""
        try:
            self._serial = serial.Serial(port, baud, timeout=stall_s)
        except serial.SerialException as exc:
            raise DeviceError(f"cannot open the IMU port {port}: {exc}") from exc
        self.port_name = port
        self._rate = sample_rate_hz
        # the link is full at the sample rate: a line takes one sample period to send
        self._line_delay_s = 1.0 / sample_rate_hz if line_delay_s is None else line_delay_s
        self._stall_s = stall_s
        self.corrupt_lines = 0
        self.dropped_lines = 0
        self._bytes_read = 0  # bytes of the lines handed out or skipped
        self._buffer = bytearray()  # read from the port, not yet split into lines
        self._last_us: int | None = None
        self._wraps = 0
        self._skipped_since_good = 0  # corrupt lines since the last good one (not lost)

    @property
    def sample_rate_hz(self) -> float:
        return self._rate

    @property
    def stall_s(self) -> float:
        return self._stall_s

    @property
    def line_delay_s(self) -> float:
        return self._line_delay_s

    def read(self) -> ImuSample:
        """The next valid line as a sample; DeviceError when nothing arrives for stall_s."""
        while True:
            raw = self._next_line()
            start = raw.rfind(b"$")  # skip garbage before the last start of line
            try:
                line = decode(raw[start:] if start >= 0 else raw)
            except LineError:
                self.corrupt_lines += 1
                self._skipped_since_good += 1
                continue
            return sample_from_counts(
                self._seconds(line.t_us), line.acc, line.gyro, line.mag_ak8963, line.temp
            )

    def _next_line(self) -> bytes:
        """One line with its b"\\n". The port is read in chunks of whatever is waiting:
        pyserial's read_until makes a system call per byte, and each one queues for the GIL
        behind the server's other threads."""
        deadline = time.monotonic() + self._stall_s
        while (end := self._buffer.find(b"\n")) < 0:
            if time.monotonic() > deadline:
                raise DeviceError(stall_message(self._stall_s))
            try:
                self._buffer += self._serial.read(max(1, self._serial.in_waiting))
            except (serial.SerialException, OSError) as exc:
                raise DeviceError(f"the IMU port {self.port_name} failed: {exc}") from exc
        line = bytes(self._buffer[: end + 1])
        del self._buffer[: end + 1]
        self._bytes_read += len(line)
        return line

    def read_burst(self) -> list[ImuSample]:
        """The next sample, then the lines that were already waiting in the port after it."""
        samples = [self.read()]
        mark = self.backlog_mark()
        while self.bytes_read < mark:
            samples.append(self.read())
        return samples

    @property
    def bytes_read(self) -> int:
        return self._bytes_read

    def backlog_mark(self) -> int:
        """`bytes_read` once every line already waiting in the port's buffer is read: a
        reader that fell behind can tell the lines sent before a moment from those after."""
        try:
            return self._bytes_read + len(self._buffer) + self._serial.in_waiting
        except (serial.SerialException, OSError) as exc:
            raise DeviceError(f"the IMU port {self.port_name} failed: {exc}") from exc

    def _seconds(self, t_us: int) -> float:
        if self._last_us is not None:
            if t_us < self._last_us - WRAP_US // 2:
                self._wraps += 1
            gap = (t_us - self._last_us) % WRAP_US
            expected = 1e6 / self._rate
            if gap > 1.5 * expected:
                missing = round(gap / expected) - 1
                self.dropped_lines += max(0, missing - self._skipped_since_good)
        self._skipped_since_good = 0
        self._last_us = t_us
        return (self._wraps * WRAP_US + t_us) / 1e6

    def close(self) -> None:
        self._serial.close()
