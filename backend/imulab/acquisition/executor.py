"""Runs a sweep plan on a rig back-end and emits the run's documents.

One thread owns the devices for the whole run. Other threads steer it through a
SweepControl (pause, resume, abort, confirm a remount); the executor honours those requests
at checkpoints between poses, and keeps reading the IMU while it waits so live views go on.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from imulab.acquisition.joint_timing import ClockMap, interpolate_joints
from imulab.calibration.adaptive import AdaptivePlanner
from imulab.calibration.contract import NoiseModel
from imulab.calibration.ground_truth import GroundTruth
from imulab.data.documents import (
    Document,
    Fault,
    PoseDone,
    Remounted,
    RemountNeeded,
    RunStart,
    RunStop,
)
from imulab.data.plans import PlannedPose, SweepPlan, expand
from imulab.data.states import ExitStatus, SweepState
from imulab.data.sweep_csv import Row
from imulab.devices.ax12 import speed_unit_from_rpm
from imulab.devices.interfaces import DeviceError, ImuSample, RigBackend, watching
from imulab.rig.config import RigConfig

log = logging.getLogger(__name__)

# Called for every sample read, with the latest measured joint angles (deg) if known.
SampleHook = Callable[[ImuSample, tuple[float, float] | None], None]
MOVE_TIMEOUT_S = 30.0
FAULT_POLL_S = 0.05
ARRIVAL_UNITS = 2  # compliance margin (1) plus one unit of rounding


class SweepAborted(Exception):
    """Raised inside the executor when the operator aborts."""


class SweepControl:
    """Thread-safe requests from the operator to a running sweep."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._paused = False
        self._aborted = False
        self._remount_confirmed = -1
        self.state = SweepState.QUEUED
        # Where the sweep is, for the pose grid: the pose in hand and what it is doing
        # ("moving", "settling", "measuring"), and poses a fault interrupted (until redone).
        self.pose: int | None = None
        self.phase = ""
        self.failed_poses: set[int] = set()
        self.commanded_deg: tuple[float, float] | None = None  # the goal sent to the joints

    def pause(self) -> None:
        with self._lock:
            self._paused = True

    def resume(self) -> None:
        with self._lock:
            self._paused = False

    def abort(self) -> None:
        with self._lock:
            self._aborted = True

    def confirm_remount(self, mount: int) -> None:
        """The operator has put the IMU on `mount`."""
        with self._lock:
            self._remount_confirmed = mount

    @property
    def paused(self) -> bool:
        with self._lock:
            return self._paused

    @property
    def aborted(self) -> bool:
        with self._lock:
            return self._aborted

    def remount_confirmed(self, mount: int) -> bool:
        with self._lock:
            return self._remount_confirmed == mount


@dataclass
class _Progress:
    done: int = 0
    t0: float | None = None


class SweepExecutor:
    """Drives one run: servos to each pose, settle, record, emit documents."""

    def __init__(
        self,
        rig: RigBackend,
        config: RigConfig,
        plan: SweepPlan,
        run_id: str,
        emit: Callable[[Document], None],
        control: SweepControl | None = None,
        on_sample: SampleHook | None = None,
        auto_remount: bool = False,
        truth: GroundTruth | None = None,
        pause_on_fault: bool = False,
        installed_mount: int = 0,
        noise_model: NoiseModel | None = None,
    ) -> None:
        """`installed_mount`: where the IMU sits now; a plan that starts on another mount
        asks for the remount before its first pose. `noise_model`: an adaptive plan's
        planner weighs its candidates by it (else the datasheet's)."""
        plan.check_against(config)
        self.rig, self.config, self.plan, self.run_id = rig, config, plan, run_id
        self.emit = emit
        self.control = control or SweepControl()
        self.on_sample = on_sample
        self.auto_remount = auto_remount
        self.truth = truth
        self.pause_on_fault = pause_on_fault
        self.installed_mount = installed_mount
        self.poses = expand(plan, config.imu.sample_rate_hz)
        self.planner = None
        if plan.adaptive is not None:  # it refits between its rounds
            self.planner = AdaptivePlanner(config, plan, noise_model)
        self._progress = _Progress()
        self._clock = ClockMap()  # the servos' reads (host clock) onto the IMU's clock
        self._torque = 1.0  # servo 2 holds (0 while the torque check releases it)
        self._ids = [j.servo_id for j in config.joints]

    # --- the run -------------------------------------------------------------------------
    def _link_counts(self) -> tuple[int, int, int]:
        """(servo retries, corrupt IMU lines, dropped IMU lines) since the rig opened."""
        imu = self.rig.imu
        retries = sum(self.rig.servos.retries(i) for i in self._ids)
        return retries, imu.corrupt_lines, imu.dropped_lines

    def run(self) -> RunStop:
        """Execute the whole plan; always ends with a stop document, which it returns."""
        link_at_start = self._link_counts()
        self.emit(
            RunStart(
                self.run_id,
                self.plan.model_dump(),
                self.rig.describe().as_json(),
                len(self.poses),
                self.truth.as_json() if self.truth is not None else None,
                rig_config=self.config.model_dump(),
            )
        )
        self.control.state = SweepState.RUNNING
        status = ExitStatus.SUCCESS
        reason = "all poses done"
        try:
            self._prepare_servos()
            queue = list(self.poses)
            while queue:
                pose = queue.pop(0)
                if pose.mount != self.installed_mount:
                    self._wait_for_remount(pose.mount)
                self._checkpoint()
                done = self._measure_pose_or_pause(pose)
                self.emit(done)
                if self.planner is not None:
                    replan = self.planner.after(done, queue, self._progress.done)
                    if replan is not None:
                        queue = [PlannedPose(i, m, q1, q2, samples=n)
                                 for i, m, q1, q2, n in replan.poses]  # fmt: skip
                        self.poses = self.poses[: self._progress.done] + queue
                        self.emit(replan)
                        if replan.stop:
                            reason = replan.reason
                            break
        except SweepAborted:
            status, reason = ExitStatus.ABORTED, "aborted by the operator"
        except DeviceError as exc:
            status, reason = ExitStatus.FAILED, str(exc)
            self.emit(Fault(self.run_id, str(exc)))
        except Exception as exc:
            log.exception("sweep %s failed", self.run_id)
            status, reason = ExitStatus.FAILED, f"internal error: {exc}"
            self.emit(Fault(self.run_id, reason))
        self.control.state = status.sweep_state
        retries, corrupt, dropped = (
            now - then for now, then in zip(self._link_counts(), link_at_start, strict=True)
        )
        stop = RunStop(
            self.run_id,
            status,
            reason,
            self._progress.done,
            servo_retries=retries,
            imu_corrupt_lines=corrupt,
            imu_dropped_lines=dropped,
        )
        self.emit(stop)
        return stop

    def _measure_pose_or_pause(self, pose: PlannedPose) -> PoseDone:
        """Measure a pose; on a device fault, pause with the reason and retry it on resume
        (its partial samples are dropped; every completed pose is already stored)."""
        while True:
            try:
                return self._measure_pose(pose)
            except DeviceError as exc:
                self.control.failed_poses.add(pose.index)
                self.control.phase = ""
                if not self.pause_on_fault:
                    raise
                self.emit(Fault(self.run_id, f"paused at pose {pose.index}: {exc}"))
                self.control.pause()
                self.control.state = SweepState.FAULT
                while self.control.paused:
                    if self.control.aborted:
                        raise SweepAborted from exc
                    time.sleep(FAULT_POLL_S)  # the devices may be what failed: wait, read nothing
                self.control.state = SweepState.RUNNING
                self._prepare_servos()

    def _prepare_servos(self) -> None:
        speed_unit = speed_unit_from_rpm(self.plan.speed_rpm)
        for servo_id in self._ids:
            self.rig.servos.ping(servo_id)
            self.rig.servos.set_moving_speed(servo_id, speed_unit)
            self.rig.servos.set_torque(servo_id, True)

    # --- steering ------------------------------------------------------------------------
    def _checkpoint(self) -> None:
        """Honour abort and pause between poses (reading the IMU while paused)."""
        if self.control.aborted:
            raise SweepAborted
        if self.control.paused:
            self.control.state = SweepState.PAUSED
            with watching(self.rig.clock):
                while self.control.paused:
                    self._read()
                    if self.control.aborted:
                        raise SweepAborted
            self.control.state = SweepState.RUNNING

    def _wait_for_remount(self, mount: int) -> None:
        now, then = self.config.mounts[self.installed_mount], self.config.mounts[mount]
        # waiting before the prompt is out: whoever sees the prompt sees the sweep waiting
        if self.auto_remount:
            self.control.confirm_remount(mount)
        self.control.state = SweepState.WAITING_REMOUNT
        self.emit(
            RemountNeeded(
                self.run_id,
                mount,
                f"The IMU is on mount {self.installed_mount} ({now.name}): remount it as mount "
                f"{mount} ({then.name}), then continue the sweep.",
            )
        )
        with watching(self.rig.clock):
            while not self.control.remount_confirmed(mount):
                self._read()
                if self.control.aborted:
                    raise SweepAborted
        self.rig.remounted(mount)
        self.installed_mount = mount
        self.emit(Remounted(self.run_id, mount))
        self.control.state = SweepState.RUNNING

    # --- one pose ------------------------------------------------------------------------
    def _read(self, q: tuple[float, float] | None = None) -> ImuSample:
        return self._seen(self.rig.imu.read(), q)

    def _read_burst(self, q: tuple[float, float]) -> list[ImuSample]:
        """Every line waiting, each at the joint angles `q` just polled."""
        return [self._seen(sample, q) for sample in self.rig.imu.read_burst()]

    def _seen(self, sample: ImuSample, q: tuple[float, float] | None) -> ImuSample:
        if self._progress.t0 is None:
            self._progress.t0 = sample.t_s
        if self.on_sample is not None:
            self.on_sample(sample, q)
        return sample

    def _measured_q(self) -> tuple[float, float]:
        j1, j2 = self.config.joints
        return (
            j1.deg_from_unit(self.rig.servos.present_position(j1.servo_id)),
            j2.deg_from_unit(self.rig.servos.present_position(j2.servo_id)),
        )

    def _row(self, s: ImuSample, pose: PlannedPose, index: int, q: tuple[float, float]) -> Row:
        assert self._progress.t0 is not None
        return Row(
            s.t_s - self._progress.t0,
            pose.mount,
            index,
            pose.q1_deg,
            pose.q2_deg,
            q[0],
            q[1],
            *s.acc_g,
            *s.gyro_dps,
            *s.mag_uT,
            s.temp_c if math.isfinite(s.temp_c) else None,  # old firmware: no temperature
            self._torque,
        )

    def _at_sample_times(
        self, rows: list[Row], reads: list[tuple[float, tuple[float, float]]]
    ) -> list[Row]:
        """The moving rows with the joint angles interpolated to each sample's time from the
        polls on both sides (they carry the poll before them until here)."""
        if not rows or self._progress.t0 is None:
            return rows
        host = np.array([h for h, _ in reads])
        read_at = self._clock.sensor_time(host) + self.rig.imu.line_delay_s - self._progress.t0
        sample_at = np.array([r.t for r in rows])
        q = interpolate_joints(read_at, np.array([q for _, q in reads]), sample_at)
        # the fields in order: _replace's keyword machinery cost ~9 µs a row
        assert Row._fields[5:7] == ("q1", "q2")
        return [
            Row._make((*r[:5], float(a), float(b), *r[7:]))
            for r, (a, b) in zip(rows, q.tolist(), strict=True)
        ]

    def _measure_pose(self, pose: PlannedPose) -> PoseDone:
        """Move to the pose, settle, record; a torque-check pose is recorded with servo 2's
        torque released (its holding current's field is then absent)."""
        servo2 = self.config.joints[1].servo_id
        if not pose.torque:
            self.rig.servos.set_torque(servo2, False)
            self._torque = 0.0
        try:
            return self._measure(pose)
        finally:
            if not pose.torque:
                self._torque = 1.0
                self.rig.servos.set_torque(servo2, True)

    def _measure(self, pose: PlannedPose) -> PoseDone:
        j1, j2 = self.config.joints
        goals = {
            j1.servo_id: round(j1.unit_from_deg(pose.q1_deg)),
            j2.servo_id: round(j2.unit_from_deg(pose.q2_deg)),
        }
        self.control.pose, self.control.phase = pose.index, "moving"
        self.rig.servos.set_goals(goals)
        self.control.commanded_deg = (pose.q1_deg, pose.q2_deg)
        # a hold's later chunks are the same pose, still: no settling between them
        held = self.plan.hold_s is not None and pose.index > 0
        settle_s = 0.0 if held else self.plan.settle_s
        rows: list[Row] = []
        reads: list[tuple[float, tuple[float, float]]] = []  # (host time, q) of every poll
        t_command: float | None = None
        stopped_at: float | None = None
        backlog: int | None = None  # where the IMU lines buffered at arrival end
        while True:  # move, then settle: recorded as pose −1
            if self.control.aborted:  # a long pose must not hold an abort up
                raise SweepAborted
            units = {i: self.rig.servos.present_position(i) for i in self._ids}
            q = (j1.deg_from_unit(units[j1.servo_id]), j2.deg_from_unit(units[j2.servo_id]))
            reads.append((self.rig.clock.now(), q))
            # Four servo transactions per poll: reading one line per poll would fall behind
            # the stream on a slow adapter (an FTDI's 16 ms latency timer), so read them all.
            burst = self._read_burst(q)
            self._clock.add(self.rig.clock.now(), burst[-1].t_s)
            rows.extend(self._row(b, pose, -1, q) for b in burst)
            s = burst[-1]
            t_command = s.t_s if t_command is None else t_command
            # A servo may raise its moving flag a little after the command: arrival is
            # "not moving" and within the compliance margin of the goal.
            arrived = all(
                not self.rig.servos.is_moving(i) and abs(units[i] - goals[i]) <= ARRIVAL_UNITS
                for i in self._ids
            )
            if not arrived:
                stopped_at = backlog = None
                if s.t_s - t_command > MOVE_TIMEOUT_S:
                    raise DeviceError(
                        f"servos did not reach pose {pose.index} "
                        f"(q1={pose.q1_deg:g}°, q2={pose.q2_deg:g}°) within {MOVE_TIMEOUT_S:g} s:"
                        " a servo stalled or blocked?"
                    )
                continue
            if stopped_at is None:
                # Lines still buffered when the servos report arrival were sent before it
                # (a reader that fell behind): the settle starts after them.
                if backlog is None:
                    backlog = self.rig.imu.backlog_mark()
                if self.rig.imu.bytes_read < backlog:
                    continue
                stopped_at = s.t_s
                self.control.phase = "settling"
            if s.t_s - stopped_at >= settle_s:
                break
        rows = self._at_sample_times(rows, reads)
        self.control.phase = "measuring"
        q = self._measured_q()
        for k in range(pose.samples):
            if k % 20 == 0 and self.control.aborted:
                raise SweepAborted
            rows.append(self._row(self._read(q), pose, pose.index, q))
        self._progress.done += 1
        self.control.failed_poses.discard(pose.index)
        self.control.phase = ""
        return PoseDone(
            self.run_id,
            pose.index,
            pose.mount,
            (pose.q1_deg, pose.q2_deg),
            q,
            self._progress.done,
            len(self.poses),
            rows,
        )
