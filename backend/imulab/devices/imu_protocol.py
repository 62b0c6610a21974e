"""The IMU line protocol between the Teensy and imulab (57600 baud, 8N1).

One ASCII line per sample, counts as the MPU-9250 and AK8963 registers give them:

    $IMU,<t_us>,<ax>,<ay>,<az>,<gx>,<gy>,<gz>,<mx>,<my>,<mz>,<temp>*<CS>\\r\\n

t_us is the Teensy's micros() (wraps after 2³² µs); the magnetometer is in the AK8963's own
axes; temp is the MPU-9250's TEMP_OUT (°C = temp / 333.87 + 21); CS is two hex digits, the
XOR of every byte between '$' and '*' (as NMEA). Garbage and partial lines are skipped up to
the next '$'.

Versions: 1 (this) carries temp; 0, the first firmware, ended at mz. A version-0 line is
still read, its temperature unknown (the sweep CSV's `temp` cell left empty).
"""

from __future__ import annotations

from dataclasses import dataclass

from imulab.devices.imu_format import Counts3

PREFIX = b"$IMU,"
WRAP_US = 1 << 32  # the Teensy's micros() counter
PROTOCOL_VERSION = 1
FIELDS = 11  # version 1's; version 0's lack the last (temp)


@dataclass(frozen=True, slots=True)
class CountsLine:
    t_us: int
    acc: Counts3
    gyro: Counts3
    mag_ak8963: Counts3
    temp: int | None  # None: version-0 firmware, which did not send TEMP_OUT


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
    values = [line.t_us, *line.acc, *line.gyro, *line.mag_ak8963]
    if line.temp is not None:
        values.append(line.temp)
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
    if len(parts) not in (FIELDS, FIELDS - 1):
        raise LineError(f"{len(parts)} fields, expected {FIELDS} ({FIELDS - 1} from version 0)")
    try:
        v = [int(p) for p in parts]
    except ValueError:
        raise LineError("non-integer field") from None
    temp = v[10] if len(v) == FIELDS else None
    return CountsLine(v[0], (v[1], v[2], v[3]), (v[4], v[5], v[6]), (v[7], v[8], v[9]), temp)
