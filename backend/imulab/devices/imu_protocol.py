"""The IMU line protocol between the Teensy and imulab (57600 baud, 8N1).

One ASCII line per sample, counts as the MPU-9250 and AK8963 registers give them:

    $IMU,<t_us>,<ax>,<ay>,<az>,<gx>,<gy>,<gz>,<mx>,<my>,<mz>,<temp>*<CS>\\r\\n

t_us is the Teensy's micros() (wraps after 2³² µs); the magnetometer is in the AK8963's own
axes; CS is two hex digits, the XOR of every byte between '$' and '*' (as NMEA). Garbage and
partial lines are skipped up to the next '$'.
"""

from __future__ import annotations

from dataclasses import dataclass

from imulab.devices.imu_format import Counts3

PREFIX = b"$IMU,"
WRAP_US = 1 << 32  # the Teensy's micros() counter
FIELDS = 11


@dataclass(frozen=True, slots=True)
class CountsLine:
    t_us: int
    acc: Counts3
    gyro: Counts3
    mag_ak8963: Counts3
    temp: int


STALL_S = 1.0  # no complete line for this long: the stream has stalled


def stall_message(stall_s: float = STALL_S) -> str:
    """What a reader says when no line arrives (the same words for every IMU back-end)."""
    return (
        f"the IMU stream stalled: no complete line for {stall_s:g} s "
        "(unplugged, or the Teensy stopped?)"
    )


class LineError(ValueError):
    """A line that is not a valid IMU line (the reader counts and skips it)."""


def xor_checksum(payload: bytes) -> int:
    value = 0
    for byte in payload:
        value ^= byte
    return value


def encode(line: CountsLine) -> bytes:
    values = [line.t_us, *line.acc, *line.gyro, *line.mag_ak8963, line.temp]
    payload = b"IMU," + ",".join(str(v) for v in values).encode()
    return b"$" + payload + b"*%02X\r\n" % xor_checksum(payload)


def decode(raw: bytes) -> CountsLine:
    """Parse one line (with or without its line ending)."""
    raw = raw.strip()
    if not raw.startswith(PREFIX) or b"*" not in raw:
        raise LineError("not an IMU line")
    payload, _, cs = raw[1:].rpartition(b"*")
    try:
        expected = int(cs, 16)
    except ValueError:
        raise LineError("bad checksum field") from None
    if xor_checksum(payload) != expected:
        raise LineError("checksum mismatch")
    parts = payload.split(b",")[1:]
    if len(parts) != FIELDS:
        raise LineError(f"{len(parts)} fields, expected {FIELDS}")
    try:
        v = [int(p) for p in parts]
    except ValueError:
        raise LineError("non-integer field") from None
    return CountsLine(v[0], (v[1], v[2], v[3]), (v[4], v[5], v[6]), (v[7], v[8], v[9]), v[10])
