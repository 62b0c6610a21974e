"""Simulated AX-12A servos on one bus: slew at the moving speed, settle, quantised readback.

Physics per servo, as a function of simulated time:
- the potentiometer slews linearly from where it was to the goal at the moving speed, then
  stops within the compliance margin (±1 unit) of the goal;
- after stopping, the arm rings briefly (a damped oscillation scaled by the speed);
- the output link lags the potentiometer by half the gear play, against the last motion;
- present position is the potentiometer rounded to whole units.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from imulab.devices.ax12 import AX12_MODEL_NUMBER, NO_ANSWER, describe_error, rpm_from_speed_unit
from imulab.devices.faults import ServoFaults
from imulab.devices.interfaces import Clock, DeviceError
from imulab.rig.config import AX12_DEG_PER_UNIT, AX12_UNITS

GEAR_PLAY_DEG = 0.15
RING_TIME_CONSTANT_S = 0.06
RING_FREQUENCY_HZ = 6.0
RING_DEG_PER_DPS = 0.002
SIM_TEMPERATURE_C = 34.0
SIM_SUPPLY_V = 12.0
SERVO_TO_DIE_HEAT = 4.0  # a servo warms this many times more than the IMU it heats
# What a late status packet costs the bus: the driver's wait for it, its backoff, the retry.
LATE_RETRY_S = 0.05

Arr = NDArray[np.float64]
# (servo id, times (n,)) -> the side (+1/−1) a load pushes the gear play to, NaN: the motion's
BacklashSide = Callable[[int, Arr], Arr]


def speed_units_per_s(speed_unit: int) -> float:
    """Slew rate in position units per second for an AX-12A moving-speed value."""
    return rpm_from_speed_unit(speed_unit) * 6.0 / AX12_DEG_PER_UNIT


@dataclass(frozen=True)
class _Segment:
    """One move, never changed once made (a new command makes a new one): its derived figures
    are computed once, as the bus reads them several times a line."""

    start_unit: float
    goal_unit: float
    t_start: float
    rate_units_s: float
    rest_offset_unit: float
    play_side: float | None = (
        None  # where the gear play rests after this move (None: its motion's side)
    )

    @cached_property
    def end_unit(self) -> float:
        return self.goal_unit + self.rest_offset_unit

    @cached_property
    def t_stop(self) -> float:
        return self.t_start + abs(self.end_unit - self.start_unit) / self.rate_units_s

    @cached_property
    def direction(self) -> float:
        return math.copysign(1.0, self.end_unit - self.start_unit)


class _SimServo:
    def __init__(self, start_unit: float) -> None:
        self.speed_unit = 0
        self.torque = False
        self.direction = 1.0
        self.segment = _Segment(start_unit, start_unit, 0.0, speed_units_per_s(0), 0.0)

    def pot_unit(self, t: float) -> float:
        s = self.segment
        if t <= s.t_start:
            return s.start_unit
        if t >= s.t_stop:
            return s.end_unit
        return s.start_unit + s.direction * s.rate_units_s * (t - s.t_start)

    def pot_units(self, t: Arr) -> Arr:
        """pot_unit at many instants (n,)."""
        s = self.segment
        slewed = s.start_unit + s.direction * s.rate_units_s * (t - s.t_start)
        return np.where(t <= s.t_start, s.start_unit, np.where(t >= s.t_stop, s.end_unit, slewed))

    def link_units(self, t: Arr, side: Arr, play_deg: float = GEAR_PLAY_DEG) -> Arr:
        """Where the output link really is (what the IMU feels), in units, at instants t (n,):
        its gear play rests against the last motion, on `side` (+1/−1) where a load pushes
        it (NaN: none does), or where the move left it (a random stop)."""
        s = self.segment
        own = s.play_side if s.play_side is not None else s.direction
        rest = np.where(np.isnan(side), own, side)
        unit = self.pot_units(t) - rest * play_deg / 2 / AX12_DEG_PER_UNIT
        if s.end_unit == s.start_unit:
            return unit
        since_stop = np.maximum(t - s.t_stop, 0.0)
        ring_deg = RING_DEG_PER_DPS * s.rate_units_s * AX12_DEG_PER_UNIT
        ring = (
            s.direction
            * ring_deg
            / AX12_DEG_PER_UNIT
            * np.exp(-since_stop / RING_TIME_CONSTANT_S)
            * np.sin(2 * np.pi * RING_FREQUENCY_HZ * since_stop)
        )
        return np.asarray(unit + np.where(t > s.t_stop, ring, 0.0), dtype=np.float64)

    def is_quiet(self, t: float) -> bool:
        """True once motion and ringing have died out (no need to differentiate)."""
        return t >= self.segment.t_stop + 8 * RING_TIME_CONSTANT_S


class SimServoBus:
    """A bus of simulated AX-12As, implementing the ServoBus interface."""

    def __init__(self, clock: Clock, start_units: dict[int, int], rng: np.random.Generator) -> None:
        self.clock = clock
        self._rng = rng
        self._servos = {sid: _SimServo(float(u)) for sid, u in start_units.items()}
        self.faults = ServoFaults()  # what an operator rehearses (the Rig page's faults)
        # the side a load pushes the gear play to (NaN: the last motion's), per instant
        self.backlash_side: BacklashSide = lambda servo_id, t: np.full(np.shape(t), np.nan)
        self.gear_play_deg = GEAR_PLAY_DEG
        self.random_play = False  # each stop leaves the play anywhere (drawn per move)
        self.heat_at: Callable[[float], float] = lambda t: 0.0  # the IMU's rise from the servos, °C
        self._retries = {sid: 0 for sid in start_units}
        self._transactions = 0
        # Bumped by every command that changes the motion ahead: what the IMU computed of
        # the future from the servos' state is stale once it moves.
        self.revision = 0

    def _servo(self, servo_id: int) -> _SimServo:
        """The servo a bus transaction reaches, or the fault a real bus would report."""
        if servo_id in self.faults.silent:
            raise DeviceError(f"servo {servo_id} {NO_ANSWER}")
        self._transactions += 1
        if self.faults.late_every and self._transactions % self.faults.late_every == 0:
            # its status packet came after the driver stopped waiting: asked again, once
            self.clock.sleep(LATE_RETRY_S)
            self._retries[servo_id] = self._retries.get(servo_id, 0) + 1
        try:
            servo = self._servos[servo_id]
        except KeyError:
            raise DeviceError(f"servo {servo_id} does not answer (no such id on the bus)") from None
        if self.faults.error_bits.get(servo_id):
            raise DeviceError(
                f"servo {servo_id} reports: {describe_error(self.faults.error_bits[servo_id])}"
            )
        return servo

    def ping(self, servo_id: int) -> int:
        self._servo(servo_id)
        return AX12_MODEL_NUMBER

    def set_torque(self, servo_id: int, enabled: bool) -> None:
        self._servo(servo_id).torque = enabled
        self.revision += 1

    def set_moving_speed(self, servo_id: int, speed_unit: int) -> None:
        if not 0 <= speed_unit < AX12_UNITS:
            raise DeviceError(f"servo {servo_id}: moving speed {speed_unit} is outside 0–1023")
        self._servo(servo_id).speed_unit = speed_unit

    def set_goals(self, goals: dict[int, int]) -> None:
        t = self.clock.now()
        for servo_id, goal in goals.items():
            servo = self._servo(servo_id)
            if not 0 <= goal < AX12_UNITS:
                raise DeviceError(f"servo {servo_id}: goal {goal} is outside 0–1023 (range error)")
            if not servo.torque or servo_id in self.faults.stalled:
                continue
            start = servo.pot_unit(t)
            rest = float(self._rng.uniform(-1.0, 1.0)) if abs(goal - start) > 0.5 else 0.0
            side = float(self._rng.uniform(-1.0, 1.0)) if self.random_play else None
            servo.segment = _Segment(
                start, float(goal), t, speed_units_per_s(servo.speed_unit), rest, side
            )
            self.revision += 1

    def present_position(self, servo_id: int) -> int:
        unit = round(self._servo(servo_id).pot_unit(self.clock.now()))
        return max(0, min(AX12_UNITS - 1, unit))  # the potentiometer's range

    def is_moving(self, servo_id: int) -> bool:
        return self.clock.now() < self._servo(servo_id).segment.t_stop

    def retries(self, servo_id: int) -> int:
        return self._retries.get(servo_id, 0)

    def health(self, servo_id: int) -> dict[str, float]:
        """A 12 V bench supply; a holding servo runs warmer and more loaded than a free one."""
        servo = self._servo(servo_id)
        moving = self.is_moving(servo_id)
        load = (0.12 if moving else 0.03) * servo.direction if servo.torque else 0.0
        return {
            "temperature_c": SIM_TEMPERATURE_C
            + SERVO_TO_DIE_HEAT * self.heat_at(self.clock.now())
            + (2.0 if servo.torque else 0.0),
            "voltage_v": SIM_SUPPLY_V,
            "load": round(load, 3),
        }

    # Simulator-only views (the IMU model reads the truth from here).
    # (physics, not bus transactions: faults do not reach them)
    def link_unit(self, servo_id: int, t: float) -> float:
        """True output-link position in units at simulated time t."""
        return float(self.link_units(servo_id, np.array([t]))[0])

    def link_units(self, servo_id: int, t: Arr) -> Arr:
        """True output-link positions in units at simulated times t (n,)."""
        side = self.backlash_side(servo_id, t)
        return self._servos[servo_id].link_units(t, side, self.gear_play_deg)

    def torque_on(self, servo_id: int) -> bool:
        return self._servos[servo_id].torque

    def pot_unit(self, servo_id: int, t: float) -> float:
        """Unrounded potentiometer position in units at simulated time t."""
        return self._servos[servo_id].pot_unit(t)

    def pot_units(self, servo_id: int, t: Arr) -> Arr:
        """Unrounded potentiometer positions in units at simulated times t (n,)."""
        return self._servos[servo_id].pot_units(t)

    def all_quiet(self, t: float) -> bool:
        """True when no servo moves or rings at time t."""
        return all(s.is_quiet(t) for s in self._servos.values())

    def quiet(self, t: Arr) -> NDArray[np.bool_]:
        """all_quiet at many instants (n,)."""
        last_stop = max(s.segment.t_stop for s in self._servos.values())
        return np.asarray(t >= last_stop + 8 * RING_TIME_CONSTANT_S)
