"""Simulated MPU-9250 on the rig's tool, streamed as the Teensy would at the link's line rate."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from imulab.devices.faults import StreamFaults
from imulab.devices.imu_format import (
    ACC_LSB_PER_G,
    GYRO_LSB_PER_DPS,
    MAG_UT_PER_LSB,
    TEMP_LSB_PER_C,
    TEMP_OFFSET_C,
    ak8963_from_accel_axes,
    clip_int16,
    sample_from_counts,
)
from imulab.devices.imu_protocol import STALL_S, CountsLine, stall_message
from imulab.devices.interfaces import Clock, DeviceError, ImuSample
from imulab.devices.sim.bias_drift import BiasDrift
from imulab.devices.sim.error_model import ImuErrorModel
from imulab.devices.sim.thermal import TEMP_READ_NOISE_C, DieTemperature

Arr = NDArray[np.float64]
G_MPS2 = 9.80665
DIFF_STEP_S = 1e-3
MAX_BACKLOG_S = 1.0  # the serial buffer holds about this much before lines are lost

# (t) -> T_level_imu, 4×4: where the IMU box is at simulated time t (gravity along +z).
PoseAt = Callable[[float], Arr]
# (t) -> the magnetic field at the IMU in the level frame, µT (the Earth's and the rig's).
FieldAt = Callable[[float], Arr]


def rotvec_from_matrix(R: Arr) -> Arr:
    """Rotation vector (rad) of a rotation by less than π: the log map, closed form.

    (scipy's Rotation does this too, at ~30× the cost per call, which the simulated stream
    pays once per line.)"""
    vee = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    angle = float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))
    if angle < 1e-9:
        return vee / 2.0
    return vee * (angle / (2.0 * np.sin(angle)))


class SimImu:
    """An IMU stream whose every sample follows the true pose of the box on the rig.

    The gyroscope reports the mean rate over each line's interval (the firmware averages
    the chip's 1 kHz samples between lines), so the samples' rates times their intervals
    add up to the rotation exactly, as on the real stream.
    """

    def __init__(
        self,
        clock: Clock,
        pose_at: PoseAt,
        is_still_at: Callable[[float], bool],
        error_model: ImuErrorModel,
        field_at: FieldAt,
        sample_rate_hz: float,
        rng: np.random.Generator,
        die: DieTemperature | None = None,
        acc_step_g: float = 0.0,
        drift: BiasDrift | None = None,
    ) -> None:
        """`die`: the die's temperature over time (None: 30 °C, biases at their reference)."""
        self.clock = clock
        self._pose_at = pose_at
        self._is_still_at = is_still_at
        self.error_model = error_model
        self._field_at = field_at
        self._rate = sample_rate_hz
        self._rng = rng
        self._die = die
        self._acc_step_g = acc_step_g  # a coarser range's step (0: the ±2 g range's)
        self._drift = drift if drift is not None and drift.active else None
        self._next_index = int(np.ceil(clock.now() * sample_rate_hz))
        self.dropped_lines = 0
        self.corrupt_lines = 0
        self.faults = StreamFaults()  # what an operator rehearses (the Rig page's faults)

    @property
    def sample_rate_hz(self) -> float:
        return self._rate

    @property
    def line_delay_s(self) -> float:
        return 0.0  # each line is made when it is read

    @property
    def bytes_read(self) -> int:
        return 0  # no bytes: lines are made on demand, so none ever wait

    def backlog_mark(self) -> int:
        return 0

    def read(self) -> ImuSample:
        """The next sample in time order, waiting (in simulated time) until it exists."""
        line = self.read_counts()
        return sample_from_counts(line.t_us / 1e6, line.acc, line.gyro, line.mag_ak8963, line.temp)

    def read_burst(self) -> list[ImuSample]:
        """One sample: the simulator makes each line when it is asked for, so none wait."""
        return [self.read()]

    def read_counts(self) -> CountsLine:
        """The next sample as the chip's counts (what the firmware puts on the line)."""
        if self.faults.stalled or self.faults.unplugged:
            self.clock.sleep(STALL_S)  # a reader waits this long before it gives up
            raise DeviceError(stall_message())
        if self._arrives_corrupt():
            self._next_index += 1  # the reader skips it
            self.corrupt_lines += 1
        now = self.clock.now()
        t = self._next_index / self._rate
        if now - t > MAX_BACKLOG_S:  # nobody read for a while: the oldest lines were lost
            skip = int((now - t - MAX_BACKLOG_S) * self._rate) + 1
            self._next_index += skip
            self.dropped_lines += skip
            t = self._next_index / self._rate
        if t > now:
            self.clock.sleep(t - now)
        self._next_index += 1
        return self._counts_at(t)

    def _arrives_corrupt(self) -> bool:
        """Whether the next line arrives garbled (the faults an operator rehearses)."""
        faults = self.faults
        every = faults.corrupt_every
        if every and (self._next_index + 1) % every == 0:
            return True
        return bool(faults.garbage_probability) and self._rng.random() < faults.garbage_probability

    def truth_at(self, t: float) -> tuple[Arr, Arr, Arr]:
        """(specific force in g, angular rate in deg/s, field in µT), all in the box frame."""
        T = self._pose_at(t)
        R_world_imu = T[:3, :3]
        accel_world = np.zeros(3)
        omega_imu = np.zeros(3)
        if not self._is_still_at(t):
            h = DIFF_STEP_S
            T_minus, T_plus = self._pose_at(t - h), self._pose_at(t + h)
            accel_world = (T_plus[:3, 3] - 2 * T[:3, 3] + T_minus[:3, 3]) / h**2 / G_MPS2
            dR = R_world_imu.T @ (T_plus[:3, :3] - T_minus[:3, :3]) / (2 * h)
            omega_imu = np.degrees(np.array([dR[2, 1], dR[0, 2], dR[1, 0]]))
        specific_force_world = accel_world + np.array([0.0, 0.0, 1.0])
        return (
            R_world_imu.T @ specific_force_world,
            omega_imu,
            R_world_imu.T @ self._field_at(t),
        )

    def mean_rate(self, t: float) -> Arr:
        """Mean angular rate (deg/s, box frame) over the line interval ending at t."""
        dt = 1.0 / self._rate
        if self._is_still_at(t) and self._is_still_at(t - dt):
            return np.zeros(3)
        R_then, R_now = self._pose_at(t - dt)[:3, :3], self._pose_at(t)[:3, :3]
        return np.degrees(rotvec_from_matrix(R_then.T @ R_now)) / dt

    def _counts_at(self, t: float) -> CountsLine:
        acc_true, _, field_true = self.truth_at(t)
        omega_true = self.mean_rate(t)
        model, rng = self.error_model, self._rng
        die_c = self._die.at(t) if self._die is not None else None
        acc_g = model.raw_acc(acc_true, rng, die_c)
        gyro_dps = model.raw_gyro(omega_true, acc_true, rng, die_c)
        if self._drift is not None:
            acc_offset, gyro_offset = self._drift.step()
            acc_g, gyro_dps = acc_g + acc_offset, gyro_dps + gyro_offset
        if self._acc_step_g > 0:
            acc_g = np.round(acc_g / self._acc_step_g) * self._acc_step_g
        acc = acc_g * ACC_LSB_PER_G
        gyro = gyro_dps * GYRO_LSB_PER_DPS
        mag = np.array(ak8963_from_accel_axes(tuple(model.raw_mag(field_true, rng)))) / (
            MAG_UT_PER_LSB
        )
        reading_c = (30.0 if die_c is None else die_c) + rng.normal(0, TEMP_READ_NOISE_C)
        temp = (reading_c - TEMP_OFFSET_C) * TEMP_LSB_PER_C

        def counts(v: Arr) -> tuple[int, int, int]:
            return (clip_int16(v[0]), clip_int16(v[1]), clip_int16(v[2]))

        return CountsLine(round(t * 1e6), counts(acc), counts(gyro), counts(mag), clip_int16(temp))
