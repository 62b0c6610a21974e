"""Simulated MPU-9250 on the rig's tool, streamed as the Teensy would at the link's line rate."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from imulab.devices.faults import StreamFaults
from imulab.devices.imu_format import (
    ACC_LSB_PER_G,
    GYRO_LSB_PER_DPS,
    INT16_MAX,
    INT16_MIN,
    MAG_UT_PER_LSB,
    TEMP_LSB_PER_C,
    TEMP_OFFSET_C,
    samples_from_counts,
)
from imulab.devices.imu_protocol import STALL_S, CountsLine, stall_message
from imulab.devices.interfaces import Clock, DeviceError, ImuSample
from imulab.devices.sim.bias_drift import BiasDrift
from imulab.devices.sim.error_model import ImuErrorModel
from imulab.devices.sim.thermal import TEMP_READ_NOISE_C, DieTemperature
from imulab.so3 import rotvecs_from_matrices

Arr = NDArray[np.float64]
G_MPS2 = 9.80665
DIFF_STEP_S = 1e-3
MAX_BACKLOG_S = 1.0  # the serial buffer holds about this much before lines are lost
CHUNK_LINES = 64  # lines made ahead at once (redone if a command changes the motion first)
# While the motion stays as it is (a hold, an idle rig), each batch doubles, to this many: a
# batch's fixed cost (the chain's frames, the draws) spread over more lines
MAX_CHUNK_LINES = 2048
DRAW_BLOCK = 256  # lines of random draws made at once
UP_LEVEL = np.array([0.0, 0.0, 1.0])


class Motion(Protocol):
    """Where the IMU box is, as a function of simulated time, many instants at once."""

    @property
    def revision(self) -> int:
        """Changes whenever a command (a move, torque, a remount) changes the motion ahead."""
        ...

    def frames(self, t: Arr) -> tuple[Arr, Arr, Arr]:
        """(R_level_imu (n, 3, 3), p_level_imu m (n, 3), the field at the IMU in the level
        frame µT (n, 3)) at times t (n,); `level` has gravity along +z."""
        ...

    def quiet(self, t: Arr) -> NDArray[np.bool_]:
        """Whether nothing moves or rings at times t (n,): no need to differentiate."""
        ...


class _Draws:
    """Random draws in line order, one row per line index: what a line gets depends on its
    index only, not on how many lines were made ahead at once."""

    def __init__(self, first: int, draw: Callable[[int], Arr]) -> None:
        self._draw = draw
        self._base = first
        self._rows: Arr | None = None

    def rows(self, start: int, n: int) -> Arr:
        """The rows of lines start … start + n − 1 (start never goes back). Blocks nobody
        reads (lines lost while no one read) are still drawn, in order, but not kept."""
        assert start >= self._base
        if self._rows is not None and start >= self._base + len(self._rows):
            self._base, self._rows = self._base + len(self._rows), None
        while self._rows is None and start >= self._base + DRAW_BLOCK:
            self._draw(DRAW_BLOCK)
            self._base += DRAW_BLOCK
        have = 0 if self._rows is None else len(self._rows)
        while self._base + have < start + n:
            block = self._draw(DRAW_BLOCK)
            self._rows = block if self._rows is None else np.concatenate([self._rows, block])
            have = len(self._rows)
        assert self._rows is not None
        self._rows = self._rows[start - self._base :]
        self._base = start
        return self._rows[:n]


@dataclass(frozen=True)
class _Lines:
    """Lines first … first + len − 1, made from the motion as it was at `revision`, as the
    chip's counts (n,) and (n, 3); each reader's form is made when first asked for (the
    simulated rig reads samples, the emulated one counts)."""

    first: int
    revision: int
    t_us: NDArray[np.int64]
    acc: NDArray[np.int64]
    gyro: NDArray[np.int64]
    mag_ak8963: NDArray[np.int64]
    temp: NDArray[np.int64]

    def __len__(self) -> int:
        return len(self.t_us)

    @cached_property
    def samples(self) -> list[ImuSample]:
        return samples_from_counts(self.t_us, self.acc, self.gyro, self.mag_ak8963, self.temp)

    @cached_property
    def counts(self) -> list[CountsLine]:
        return [
            CountsLine(us, (a[0], a[1], a[2]), (g[0], g[1], g[2]), (m[0], m[1], m[2]), c)
            for us, a, g, m, c in zip(
                self.t_us.tolist(), self.acc.tolist(), self.gyro.tolist(),
                self.mag_ak8963.tolist(), self.temp.tolist(), strict=True,
            )
        ]  # fmt: skip


def _counts(v: Arr) -> NDArray[np.int64]:
    """Round to the nearest count and saturate as the 16-bit registers do."""
    return np.clip(np.rint(v), INT16_MIN, INT16_MAX).astype(np.int64)


class SimImu:
    """An IMU stream whose every sample follows the true pose of the box on the rig.

    The gyroscope reports the mean rate over each line's interval (the firmware averages
    the chip's 1 kHz samples between lines), so the samples' rates times their intervals
    add up to the rotation exactly, as on the real stream.

    Lines are made `CHUNK_LINES` at a time (twice as many each batch while the motion stays
    unchanged), in one numpy batch, from the motion as the servos' last command left it; a
    command (a new `Motion.revision`) before they are read has them made again. Each line's
    random draws belong to its index, so the stream does not depend on how far ahead it was
    made.
    """

    def __init__(
        self,
        clock: Clock,
        motion: Motion,
        error_model: ImuErrorModel,
        sample_rate_hz: float,
        rng: np.random.Generator,
        die: DieTemperature | None = None,
        acc_step_g: float = 0.0,
        drift: BiasDrift | None = None,
    ) -> None:
        """`die`: the die's temperature over time (None: 30 °C, biases at their reference)."""
        self.clock = clock
        self._motion = motion
        self.error_model = error_model
        self._rate = sample_rate_hz
        self._die = die
        self._acc_step_g = acc_step_g  # a coarser range's step (0: the ±2 g range's)
        self._drift = drift if drift is not None and drift.active else None
        self._next_index = int(np.ceil(clock.now() * sample_rate_hz))
        # per line: acc, gyro, mag noise and the temperature reading's, standard normal
        self._noise = _Draws(self._next_index, lambda n: rng.normal(size=(n, 10)))
        self._fault_rng = rng.spawn(1)[0]  # the garbled lines an operator rehearses
        self._drifts: _Draws | None = None
        if self._drift is not None:
            steps = self._drift.steps
            self._drifts = _Draws(self._next_index, lambda n: np.hstack(steps(n)))
        self._lines: _Lines | None = None
        self._chunk_lines = CHUNK_LINES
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
        lines, at = self._next_line()
        return lines.samples[at]

    def read_burst(self) -> list[ImuSample]:
        """One sample: the simulator makes each line when it is asked for, so none wait."""
        return [self.read()]

    def read_counts(self) -> CountsLine:
        """The next sample as the chip's counts (what the firmware puts on the line)."""
        lines, at = self._next_line()
        return lines.counts[at]

    def _next_line(self) -> tuple[_Lines, int]:
        """Wait for the next line (in simulated time): the batch that holds it, and where."""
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
        index = self._next_index
        lines, revision = self._lines, self._motion.revision
        if (
            lines is None
            or lines.revision != revision
            or not lines.first <= index < lines.first + len(lines)
        ):
            if lines is not None and lines.revision == revision:
                self._chunk_lines = min(2 * self._chunk_lines, MAX_CHUNK_LINES)
            else:
                self._chunk_lines = CHUNK_LINES
            lines = self._lines = self._make_lines(index, self._chunk_lines, revision)
        self._next_index += 1
        return lines, index - lines.first

    def _arrives_corrupt(self) -> bool:
        """Whether the next line arrives garbled (the faults an operator rehearses)."""
        faults = self.faults
        every = faults.corrupt_every
        if every and (self._next_index + 1) % every == 0:
            return True
        chance = faults.garbage_probability
        return bool(chance) and self._fault_rng.random() < chance

    def truth_at(self, t: float) -> tuple[Arr, Arr, Arr]:
        """(specific force in g, angular rate in deg/s, field in µT), all in the box frame."""
        acc, omega, field, _ = self._truth(np.array([float(t)]))
        return acc[0], omega[0], field[0]

    def mean_rate(self, t: float) -> Arr:
        """Mean angular rate (deg/s, box frame) over the line interval ending at t."""
        return self._truth(np.array([float(t)]))[3][0]

    def _truth(self, t: Arr) -> tuple[Arr, Arr, Arr, Arr]:
        """(specific force g, angular rate deg/s, field µT, mean rate deg/s), each (n, 3) in
        the box frame, at times t (n,), from one evaluation of the motion. Where it moves,
        the acceleration and rate are central differences; the mean rate is the rotation
        from the line before to this one over the interval (the firmware averages the
        chip's 1 kHz samples between lines)."""
        n, h, dt = len(t), DIFF_STEP_S, 1.0 / self._rate
        still = self._motion.quiet(t)
        moving = ~still
        turning = ~(still & self._motion.quiet(t - dt))
        t_m, t_r = t[moving], t[turning]
        m = len(t_m)
        R, p, field = self._motion.frames(np.concatenate([t, t_m - h, t_m + h, t_r - dt]))
        R_now, p_now = R[:n], p[:n]
        R_minus, R_plus, R_then = R[n : n + m], R[n + m : n + 2 * m], R[n + 2 * m :]
        accel = np.zeros((n, 3))  # the box's acceleration in the level frame, g
        accel[moving] = (p[n + m : n + 2 * m] - 2 * p_now[moving] + p[n : n + m]) / h**2 / G_MPS2
        omega = np.zeros((n, 3))
        # R_now^T dR/dt is ω's skew matrix in the box frame
        dR = np.einsum("kji,kjl->kil", R_now[moving], R_plus - R_minus) / (2 * h)
        omega[moving] = np.degrees(np.stack([dR[:, 2, 1], dR[:, 0, 2], dR[:, 1, 0]], axis=1))
        mean_rate = np.zeros((n, 3))
        if len(t_r):
            relative = np.einsum("kji,kjl->kil", R_then, R_now[turning])  # R_then^T R_now
            mean_rate[turning] = np.degrees(rotvecs_from_matrices(relative)) / dt
        return (
            np.einsum("kji,kj->ki", R_now, accel + UP_LEVEL),
            omega,
            np.einsum("kji,kj->ki", R_now, field[:n]),
            mean_rate,
        )

    def _make_lines(self, first: int, n: int, revision: int) -> _Lines:
        """Lines first … first + n − 1 from the motion as it is now, in one batch."""
        t = np.arange(first, first + n) / self._rate
        acc_true, _, field_true, omega_true = self._truth(t)
        model = self.error_model
        die_c = self._die.at_times(t) if self._die is not None else None
        noise = self._noise.rows(first, n)
        acc_g = model.clean_acc(acc_true, die_c) + noise[:, 0:3] * model.acc_noise_g
        gyro_dps = (
            model.clean_gyro(omega_true, acc_true, die_c) + noise[:, 3:6] * model.gyro_noise_dps
        )
        if self._drifts is not None:
            offsets = self._drifts.rows(first, n)
            acc_g, gyro_dps = acc_g + offsets[:, 0:3], gyro_dps + offsets[:, 3:6]
        if self._acc_step_g > 0:
            acc_g = np.round(acc_g / self._acc_step_g) * self._acc_step_g
        mag_uT = model.clean_mag(field_true) + noise[:, 6:9] * model.mag_noise_uT
        reading_c = (30.0 if die_c is None else die_c) + noise[:, 9] * TEMP_READ_NOISE_C
        acc = _counts(acc_g * ACC_LSB_PER_G)
        gyro = _counts(gyro_dps * GYRO_LSB_PER_DPS)
        mag_chip = _counts(mag_uT[:, [1, 0, 2]] * [1.0, 1.0, -1.0] / MAG_UT_PER_LSB)  # AK8963 axes
        temp = _counts((reading_c - TEMP_OFFSET_C) * TEMP_LSB_PER_C)
        t_us = np.rint(t * 1e6).astype(np.int64)
        return _Lines(first, revision, t_us, acc, gyro, mag_chip, temp)
