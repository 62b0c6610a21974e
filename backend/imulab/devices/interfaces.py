"""What the acquisition code needs from a rig, whatever drives it (sim, emulator, hardware)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

if TYPE_CHECKING:  # the command line imports this module at start: no pydantic then
    from imulab.calibration.ground_truth import GroundTruth
    from imulab.devices.description import BackendDescription


class DeviceError(RuntimeError):
    """A device that does not answer or reports a fault; the message is for the operator."""


@dataclass(frozen=True, slots=True)
class ImuSample:
    """One IMU line, converted with the datasheet's nominal sensitivities only.

    t_s is sensor time in seconds; acc_g, gyro_dps, mag_uT are in the accelerometer's axes
    (the magnetometer already remapped from the AK8963's axes), uncalibrated.
    """

    t_s: float
    acc_g: tuple[float, float, float]
    gyro_dps: tuple[float, float, float]
    mag_uT: tuple[float, float, float]
    temp_c: float


class Clock(Protocol):
    """Time as the devices see it; a simulator's clock may run faster than real time."""

    def now(self) -> float:
        """Seconds since an arbitrary origin."""
        ...

    def sleep(self, seconds: float) -> None:
        """Let `seconds` of device time pass."""
        ...


@runtime_checkable
class LimitableClock(Protocol):
    """A simulated clock whose pace can be held below its speed for a while."""

    def limit(self, speed: float | None) -> None:
        """Run at most `speed`× real time from now on (None: at the clock's own speed)."""
        ...


WATCHING_SPEED = 20.0  # the most a simulated clock runs while the rig waits for someone


def pace_for_watching(clock: Clock, watching: bool) -> None:
    """Hold a simulated clock to at most `WATCHING_SPEED`× real time while the rig waits for
    someone (idle, a paused sweep, a remount), at its own speed otherwise: the live view is
    for watching, and a faster stream while waiting (68,000 lines a second at 1000×) only
    takes a core from the rest. Call it when the state changes, not on every line: each
    call starts the clock's schedule afresh."""
    if isinstance(clock, LimitableClock):
        clock.limit(WATCHING_SPEED if watching else None)


@contextmanager
def watching(clock: Clock) -> Iterator[None]:
    """A wait for someone (a paused sweep, a remount): the clock at watching pace inside,
    at its own speed again after, however the wait ends."""
    pace_for_watching(clock, True)
    try:
        yield
    finally:
        pace_for_watching(clock, False)


class ServoBus(Protocol):
    """The servo bus, owned by one thread at a time (dynamixel-sdk is not thread-safe)."""

    def ping(self, servo_id: int) -> int:
        """Model number of the servo, or DeviceError if it does not answer."""
        ...

    def set_torque(self, servo_id: int, enabled: bool) -> None: ...

    def set_moving_speed(self, servo_id: int, speed_unit: int) -> None:
        """AX-12A moving speed, 1–1023 (≈0.111 rpm each); 0 means the maximum."""
        ...

    def set_goals(self, goals: dict[int, int]) -> None:
        """Goal positions in units (0–1023) for several servos at once."""
        ...

    def present_position(self, servo_id: int) -> int:
        """Present position in units."""
        ...

    def is_moving(self, servo_id: int) -> bool: ...

    def health(self, servo_id: int) -> dict[str, float]:
        """temperature_c (°C), voltage_v (V) and load (signed share of the torque limit)."""
        ...

    def retries(self, servo_id: int) -> int:
        """Transactions with this servo asked again (a status packet missed or corrupt)
        since the bus was opened."""
        ...


class ImuStream(Protocol):
    """The IMU's sample stream, in order; read() blocks until the next line arrives."""

    @property
    def sample_rate_hz(self) -> float: ...

    @property
    def line_delay_s(self) -> float:
        """How long before its last byte arrives a line was stamped (its transfer time over
        the serial link; 0 for a stream made in-process), in the stream's seconds."""
        ...

    def read(self) -> ImuSample:
        """The next sample; DeviceError when the stream stalls or the device is gone."""
        ...

    def read_burst(self) -> list[ImuSample]:
        """The next sample and every line already waiting behind it: a reader that polls the
        servos between reads keeps up with the stream however slow the servo bus is."""
        ...

    @property
    def bytes_read(self) -> int:
        """Bytes of the lines handed out so far (0 for a stream made in-process)."""
        ...

    @property
    def corrupt_lines(self) -> int:
        """Lines skipped since the stream opened: garbled, cut short or failing their
        checksum."""
        ...

    @property
    def dropped_lines(self) -> int:
        """Lines that never arrived since the stream opened (gaps in the sensor time)."""
        ...

    def backlog_mark(self) -> int:
        """`bytes_read` once every line already waiting is read: a reader that fell behind
        can tell the lines sent before a moment from those after (== `bytes_read` when
        nothing waits, as in-process)."""
        ...


@runtime_checkable
class Simulated(Protocol):
    """A back-end whose truth is known (simulated and emulated rigs): the IMU's error model,
    the mounts and the Earth field, stored beside each of its runs."""

    def truth(self) -> GroundTruth: ...


class RigBackend(Protocol):
    """A connected rig: its servo bus, IMU stream and clock."""

    @property
    def name(self) -> str: ...

    @property
    def clock(self) -> Clock: ...

    @property
    def servos(self) -> ServoBus: ...

    @property
    def imu(self) -> ImuStream: ...

    def remounted(self, mount: int) -> None:
        """Told once the operator has remounted the IMU (the simulator moves its IMU)."""
        ...

    def describe(self) -> BackendDescription:
        """What the server shows about this rig (its truth, for a simulator: `Simulated`)."""
        ...

    def close(self) -> None: ...
