"""Device faults a simulated or emulated rig can show on request, so an operator can rehearse
a paused sweep (a silent servo, an overload, a stalled IMU) before the real rig does it, or
watch a sweep ride out the transient ones (a late status packet, a garbled line).

`ServoFaults` and `StreamFaults` are what the devices read; `FAULTS` names the faults an
operator can inject (the CLI's `--fault`, the Rig page, `POST /api/rig/faults`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

from imulab.devices.ax12 import describe_error

OVERLOAD = 0x20


@dataclass
class ServoFaults:
    """What the servo bus does wrong, set while it runs."""

    silent: set[int] = field(default_factory=set)  # ids that never answer
    corrupt_probability: float = 0.0  # chance a status packet's checksum is wrong
    error_bits: dict[int, int] = field(default_factory=dict)  # id → error byte in every status
    stalled: set[int] = field(default_factory=set)  # ids whose goals are ignored
    # Seconds before each status packet: a USB adapter's latency timer (an FTDI's default is
    # 16 ms; ROBOTIS advise 1 ms).
    response_delay_s: float = 0.0
    late_every: int = 0  # every Nth status packet arrives after the driver stopped waiting
    # How late: past the timeout of a driver that allows the emulated rig's latency (~0.2 s),
    # within its first backoff (so the late packet is flushed, not taken for the next answer).
    late_by_s: float = 0.3

    def clear(self) -> None:
        self.silent.clear()
        self.error_bits.clear()
        self.stalled.clear()
        self.corrupt_probability = 0.0
        self.late_every = 0


@dataclass
class StreamFaults:
    """What the IMU stream does wrong, set while it runs."""

    garbage_probability: float = 0.0  # chance of junk bytes before a line
    truncate_probability: float = 0.0  # chance a line is cut short (a lost byte)
    stalled: bool = False  # lines stop until cleared
    unplugged: bool = False  # lines stop for good
    corrupt_every: int = 0  # every Nth line garbled inside (its checksum no longer matches)

    def clear(self) -> None:
        self.stalled = False
        self.garbage_probability = self.truncate_probability = 0.0
        self.corrupt_every = 0


# name → (what the operator sees, how it is set)
FAULTS: dict[str, str] = {
    "servo-silent": "servo 2 stops answering, as with a loose cable or a wrong ID",
    "servo-overload": f"servo 1 reports {describe_error(OVERLOAD)}, as when the arm is blocked",
    "servo-stalled": "servo 2 ignores its goals, as with a stripped gear (the move times out)",
    "imu-stalled": "the IMU stream stops, as when the Teensy hangs or Bluetooth drops",
    "imu-garbage": "one IMU line in five arrives corrupted (the reader skips them)",
    "servo-late": "one servo status packet in 20 arrives late, as with a USB adapter's latency "
    "spikes (the driver asks again)",
    "imu-corrupt-line": "one IMU line in 50 is garbled on the way (the reader skips and counts it)",
}
SERVO_LATE_EVERY = 20
IMU_CORRUPT_EVERY = 50


class UnknownFault(ValueError):
    """A fault name that is not one of FAULTS."""


class NotInjectable(RuntimeError):
    """A back-end whose faults cannot be injected (a real rig's are real)."""


def inject(name: str, servos: ServoFaults, stream: StreamFaults) -> None:
    """Set the named fault on a rig's fault records."""
    if name == "servo-silent":
        servos.silent.add(2)
    elif name == "servo-overload":
        servos.error_bits[1] = OVERLOAD
    elif name == "servo-stalled":
        servos.stalled.add(2)
    elif name == "imu-stalled":
        stream.stalled = True
    elif name == "imu-garbage":
        stream.garbage_probability = 0.2
    elif name == "servo-late":
        servos.late_every = SERVO_LATE_EVERY
    elif name == "imu-corrupt-line":
        stream.corrupt_every = IMU_CORRUPT_EVERY
    else:
        raise UnknownFault(f"no fault {name!r}; faults: {', '.join(FAULTS)}")


def active(servos: ServoFaults, stream: StreamFaults) -> list[str]:
    """The named faults set now."""
    on = {
        "servo-silent": 2 in servos.silent,
        "servo-overload": servos.error_bits.get(1, 0) & OVERLOAD != 0,
        "servo-stalled": 2 in servos.stalled,
        "imu-stalled": stream.stalled,
        "imu-garbage": stream.garbage_probability > 0,
        "servo-late": servos.late_every > 0,
        "imu-corrupt-line": stream.corrupt_every > 0,
    }
    return [name for name, set_ in on.items() if set_]


@runtime_checkable
class FaultInjector(Protocol):
    """A rig back-end whose faults can be rehearsed (simulated and emulated ones)."""

    def inject_fault(self, name: str) -> None: ...

    def clear_faults(self) -> None: ...

    def active_faults(self) -> list[str]: ...
