"""The sweep engine: documents, pausing, aborting, remounting, and storage as it goes."""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from imulab.acquisition.executor import SweepControl, SweepExecutor
from imulab.data.documents import Document, PoseDone
from imulab.data.plans import PRESETS, GridAxis, SweepPlan, resolve_plan
from imulab.data.states import JobStatus, SweepState
from imulab.devices.sim.rig import SimRig
from imulab.jobs import BusyError, JobRegistry
from imulab.rig.config import RigConfig
from imulab.service.session import RigSession, SweepJob
from imulab.storage import Storage
from tests.conftest import HUNG_S

TINY = SweepPlan(
    name="tiny",
    q1=GridAxis(start_deg=0, stop_deg=90, step_deg=90),
    q2=GridAxis(start_deg=0, stop_deg=120, step_deg=60),
    samples_per_pose=4,
    settle_s=0.2,
)


def test_document_stream_of_a_quick_sweep(rig_config: RigConfig) -> None:
    rig = SimRig(rig_config, seed=1)
    docs: list[Document] = []
    stop = SweepExecutor(rig, rig_config, PRESETS["quick"], "r", docs.append).run()
    kinds = [d.kind for d in docs]
    assert kinds[0] == "start" and kinds[-1] == "stop" and kinds.count("pose") == 24
    assert stop.exit_status == "success" and stop.poses_done == 24
    poses = [d for d in docs if isinstance(d, PoseDone)]
    for doc in poses:
        static = [r for r in doc.rows if r.pose == doc.pose]
        assert len(static) == 10
        # measured angles sit within the compliance margin of the command
        assert abs(doc.q_deg[0] - doc.q_cmd_deg[0]) < 0.7
        assert abs(doc.q_deg[1] - doc.q_cmd_deg[1]) < 0.7


def test_static_samples_start_a_settle_time_after_the_servos_stop(rig_config: RigConfig) -> None:
    rig = SimRig(rig_config, seed=1)
    moving_seen: list[float] = []
    is_moving = rig.servos.is_moving

    def spy(servo_id: int) -> bool:
        moving = is_moving(servo_id)
        if moving:
            moving_seen.append(rig.clock.now())
        return moving

    rig.servos.is_moving = spy  # type: ignore[method-assign]
    docs: list[Document] = []
    SweepExecutor(rig, rig_config, TINY, "r", docs.append).run()
    period = 1 / rig.imu.sample_rate_hz
    for doc in (d for d in docs if isinstance(d, PoseDone)):
        t_static = min(r.t for r in doc.rows if r.pose == doc.pose)
        last_moving = max(t for t in moving_seen if t < t_static)
        # sensor time starts at the simulator's zero, so row times compare with the clock
        assert t_static - last_moving >= TINY.settle_s - period


def _run_in_thread(executor: SweepExecutor) -> threading.Thread:
    thread = threading.Thread(target=executor.run, name="test-sweep")
    thread.start()
    return thread


def _wait_for(predicate, timeout: float = HUNG_S) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.01)


def _wait_for_rig_time(rig: SimRig, seconds: float) -> None:
    """Until the rig's simulated clock has run `seconds` on: the executor's own thread has
    read that much of the IMU stream (a wait measured in its work, not in ours)."""
    start = rig.clock.now()
    _wait_for(lambda: rig.clock.now() - start >= seconds)


def test_pause_resume_and_abort_keep_completed_poses(rig_config: RigConfig, tmp_path: Path) -> None:
    rig = SimRig(rig_config, seed=1, speed=50.0)
    storage = Storage(tmp_path / "db.sqlite")
    control = SweepControl()
    executor = SweepExecutor(rig, rig_config, PRESETS["quick"], "run-1", storage, control)
    thread = _run_in_thread(executor)
    _wait_for(lambda: any(r.id == "run-1" for r in storage.runs()))  # the start is stored
    _wait_for(lambda: storage.run("run-1").poses_done >= 2)
    control.pause()
    _wait_for(lambda: control.state == "paused")
    done_at_pause = storage.run("run-1").poses_done
    _wait_for_rig_time(rig, 5.0)  # the paused executor keeps reading the IMU meanwhile
    assert storage.run("run-1").poses_done == done_at_pause  # nothing moves while paused
    control.resume()
    _wait_for(lambda: storage.run("run-1").poses_done > done_at_pause)
    control.abort()
    thread.join(HUNG_S)
    assert not thread.is_alive()
    record = storage.run("run-1")
    assert record.status == "aborted" and 0 < record.poses_done < 24
    stored_poses = {r.pose for r in storage.rows("run-1") if r.pose >= 0}
    assert stored_poses == set(range(record.poses_done))
    storage.close()


def test_remount_waits_for_the_operator(rig_config: RigConfig) -> None:
    rig = SimRig(rig_config, seed=4, speed=200.0)
    docs: list[Document] = []
    control = SweepControl()
    executor = SweepExecutor(
        rig, rig_config, resolve_plan("quick", mounts=2), "r", docs.append, control
    )
    thread = _run_in_thread(executor)
    _wait_for(lambda: control.state == "waiting_remount")
    _wait_for(lambda: bool(docs) and docs[-1].kind == "remount")
    assert rig.mount == 0
    waited = len(docs)
    _wait_for_rig_time(rig, 5.0)  # 5 s of the rig's time pass while the prompt is out
    assert control.state == "waiting_remount" and len(docs) == waited
    control.confirm_remount(1)
    thread.join(HUNG_S)
    assert not thread.is_alive()
    assert docs[-1].kind == "stop" and docs[-1].exit_status == "success"  # type: ignore[union-attr]
    assert rig.mount == 1
    second = [d for d in docs if isinstance(d, PoseDone) and d.mount == 1]
    assert len(second) == 24 and second[0].pose == 24


def test_two_mounts_put_gravity_on_every_axis(rig_config: RigConfig) -> None:
    rig = SimRig(rig_config, seed=4)
    docs: list[Document] = []
    SweepExecutor(
        rig, rig_config, resolve_plan("quick", mounts=2), "r", docs.append, auto_remount=True
    ).run()
    acc = np.array(
        [(r.ax, r.ay, r.az) for d in docs if isinstance(d, PoseDone) for r in d.rows if r.pose >= 0]
    )
    assert np.all(acc.max(axis=0) - acc.min(axis=0) > 1.5)


def test_a_plan_the_rig_cannot_run_is_refused_before_anything_moves(rig_config: RigConfig) -> None:
    from imulab.data.plans import PlanError

    rig = SimRig(rig_config, seed=0)
    plan = TINY.model_copy(update={"q2": GridAxis(start_deg=0, stop_deg=310, step_deg=155)})
    with pytest.raises(PlanError, match="q2 stop 310° is outside the joint's limits"):
        SweepExecutor(rig, rig_config, plan, "r", lambda d: None)
    assert rig.clock.now() == 0.0


def test_abort_is_honoured_within_a_long_pose(rig_config: RigConfig) -> None:
    plan = PRESETS["quick"].model_copy(update={"samples_per_pose": 10000})  # ~150 s a pose
    rig = SimRig(rig_config, seed=1, speed=1.0)
    docs: list[Document] = []
    control = SweepControl()
    executor = SweepExecutor(rig, rig_config, plan, "r", docs.append, control)
    thread = _run_in_thread(executor)
    _wait_for(lambda: control.phase == "measuring")
    control.abort()
    thread.join(HUNG_S)
    assert not thread.is_alive()
    assert not thread.is_alive(), "the abort waited for the pose to finish"
    assert docs[-1].kind == "stop" and docs[-1].exit_status == "aborted"  # type: ignore[union-attr]
    assert not any(isinstance(d, PoseDone) for d in docs)  # the cut pose is not stored


class BehindReader:
    """A serial-like IMU whose port holds `backlog` lines whenever the executor asks: as if the
    host had fallen that far behind the stream."""

    LINE_BYTES = 85

    def __init__(self, imu: object, backlog: int) -> None:
        self._imu, self._backlog = imu, backlog
        self.bytes_read = 0

    def __getattr__(self, name: str) -> object:
        return getattr(self._imu, name)

    def read(self):  # type: ignore[no-untyped-def]
        self.bytes_read += self.LINE_BYTES
        return self._imu.read()  # type: ignore[attr-defined]

    def read_burst(self):  # type: ignore[no-untyped-def]
        return [self.read()]

    def backlog_mark(self) -> int:
        return self.bytes_read + self._backlog * self.LINE_BYTES


def test_the_settle_starts_after_lines_buffered_before_the_servos_arrived(
    rig_config: RigConfig,
) -> None:
    def moving_rows(backlog: int | None) -> np.ndarray:
        rig = SimRig(rig_config, seed=2)
        if backlog is not None:
            rig.imu = BehindReader(rig.imu, backlog)  # type: ignore[assignment]
        docs: list[Document] = []
        SweepExecutor(rig, rig_config, PRESETS["quick"], "r", docs.append).run()
        poses = [d for d in docs if isinstance(d, PoseDone)]
        return np.array([sum(1 for r in d.rows if r.pose == -1) for d in poses])

    in_time, behind = moving_rows(None), moving_rows(40)
    # every pose waited for the 40 buffered lines before its settle time began
    assert np.all(behind - in_time >= 40)


def _moving_angle_errors(rig_config: RigConfig, interpolate: bool) -> tuple[np.ndarray, np.ndarray]:
    """|recorded − true potentiometer angle| (deg) of the moving samples of a sweep, where the
    arm moves and where it is still, with the joint angles interpolated to each sample's time
    or as polled before it (the old way)."""
    rig = SimRig(rig_config, seed=4)
    j1, j2 = rig_config.joints
    true: list[tuple[float, float, float]] = []  # (t, q1, q2) as each sample is made

    def truth(sample: Any, _: Any) -> None:
        t = sample.t_s
        pots = (rig.servos.pot_unit(j.servo_id, t) for j in (j1, j2))
        true.append((t, *(j.deg_from_unit(u) for j, u in zip((j1, j2), pots, strict=True))))

    docs: list[Document] = []
    executor = SweepExecutor(rig, rig_config, PRESETS["quick"], "r", docs.append, on_sample=truth)
    if not interpolate:
        executor._at_sample_times = lambda rows, reads: rows  # type: ignore[method-assign]
    executor.run()
    at = {round(t - true[0][0], 9): (q1, q2) for t, q1, q2 in true}
    rows = [r for d in docs if isinstance(d, PoseDone) for r in d.rows if r.pose == -1]
    recorded = np.array([r[5:7] for r in rows], dtype=float)
    real = np.array([at[round(r.t, 9)] for r in rows])
    t = np.array([r.t for r in rows])
    speed = np.hypot(*np.gradient(real, t, axis=0).T)
    error = np.abs(recorded - real)
    return error[speed > 30], error[speed < 1]  # deg/s: moving, and still (settling)


def test_moving_samples_carry_the_joint_angles_of_their_own_time(rig_config: RigConfig) -> None:
    interpolated, at_rest = _moving_angle_errors(rig_config, interpolate=True)
    polled, _ = _moving_angle_errors(rig_config, interpolate=False)
    rms = lambda e: float(np.sqrt(np.mean(e**2)))  # noqa: E731
    # the readback's own resolution (0.29°/unit) is what is left while moving
    assert rms(interpolated) < 0.3 and rms(at_rest) < 0.2
    assert rms(polled) > 3 * rms(interpolated)  # a poll before each sample lags the arm


def test_an_aborted_sweep_job_stays_running_until_its_stop_is_recorded(
    rig_config: RigConfig,
) -> None:
    """The executor marks the sweep cancelled a moment before its stop document arrives: in
    that moment the job still reads running, so a client polls on until the exit status."""
    job = SweepJob(TINY)
    seen: list[tuple[str, str]] = []

    def emit(doc: Document) -> None:
        if doc.kind == "pose":
            job.control.abort()
        if doc.kind == "stop":  # the executor has ended; the stop is not yet observed
            assert job.control.state == SweepState.CANCELLED
            seen.append((job.status, job.detail().state))
        job.observe(doc)

    SweepExecutor(SimRig(rig_config, seed=1), rig_config, TINY, job.id, emit, job.control).run()
    assert seen == [(JobStatus.RUNNING, "running")]
    assert job.status == JobStatus.CANCELLED and job.detail().state == "cancelled"
    assert job.detail().exit_status == "aborted"


class _StartsTheNextSweepAtTheStop:
    """A session listener that, when a sweep's stop document arrives (the moment a client can
    first see its exit status, before the device thread has let go of it), asks the session
    for the next sweep, as a client following the documents would."""

    def __init__(self) -> None:
        self.session: RigSession | None = None
        self.answers: list[object] = []
        self.stops = 0
        self.both_done = threading.Event()

    def sample(self, sample: object, q_deg: object) -> None:
        pass

    def mount_changed(self, mount: int) -> None:
        pass

    def document(self, doc: Document) -> None:
        if doc.kind != "stop":
            return
        self.stops += 1
        if self.stops == 1:
            assert self.session is not None
            try:
                self.answers.append(self.session.start_sweep(TINY))
            except BusyError as exc:
                self.answers.append(exc)
                self.both_done.set()  # there will be no second
        else:
            self.both_done.set()


def test_the_next_sweep_may_start_once_the_last_ones_end_is_recorded(
    rig_config: RigConfig, tmp_path: Path
) -> None:
    storage = Storage(tmp_path / "db.sqlite")
    listener = _StartsTheNextSweepAtTheStop()
    session = RigSession(
        SimRig(rig_config, seed=1, speed=50.0),
        rig_config,
        storage,
        JobRegistry(storage, lambda _: None),
        listener,
        "test",
    )
    listener.session = session
    try:
        first = session.start_sweep(TINY)
        assert listener.both_done.wait(HUNG_S), "the second sweep did not end"
        (second,) = listener.answers
        assert isinstance(second, SweepJob), f"refused: {second}"
        assert first.exit_status == second.exit_status == "success"
        assert {r.id for r in storage.runs()} == {first.id, second.id}
    finally:
        session.close()
        storage.close()


class _RecordsThePace:
    """A session listener that notes the simulated clock's pace at every sample and each
    document's kind, in order; it confirms the remount itself once it has seen the rig wait
    through `WAIT_SAMPLES` lines."""

    WAIT_SAMPLES = 20

    def __init__(self, clock: Any) -> None:
        self.clock = clock
        self.session: RigSession | None = None
        self.job: SweepJob | None = None
        self.events: list[float | str] = []  # a pace (×) per sample, a kind per document
        self.idle_lines = threading.Event()
        self.stopped = threading.Event()
        self._waiting: int | None = None  # the mount the rig waits for

    def sample(self, sample: object, q_deg: object) -> None:
        self.events.append(self.clock.pace)
        if sum(isinstance(e, float) for e in self.events) >= 10:
            self.idle_lines.set()
        if self._waiting is not None and self.job is not None:
            after = self.events[self.events.index("remount") :]
            if len(after) > self.WAIT_SAMPLES:
                self.job.control.confirm_remount(self._waiting)
                self._waiting = None

    def mount_changed(self, mount: int) -> None:
        pass

    def document(self, doc: Document) -> None:
        self.events.append(doc.kind)
        if doc.kind == "remount":
            self._waiting = doc.mount  # type: ignore[attr-defined]
        if doc.kind == "stop":
            self.stopped.set()


def test_a_fast_clock_runs_at_watching_pace_while_the_rig_waits_for_someone(
    rig_config: RigConfig, tmp_path: Path
) -> None:
    """At 1000×, idle and waiting for a remount the simulated clock runs at 20× (the live view
    is all that reads it then), measuring poses at its own speed; told by the document
    history, with no race: the listener confirms the remount after 20 lines of waiting."""
    storage = Storage(tmp_path / "db.sqlite")
    rig = SimRig(rig_config, seed=2, speed=1000.0)
    listener = _RecordsThePace(rig.clock)
    session = RigSession(
        rig, rig_config, storage, JobRegistry(storage, lambda _: None), listener, "test"
    )
    listener.session = session
    try:
        assert listener.idle_lines.wait(HUNG_S), "no live lines from the idle rig"
        listener.events.append("start")
        listener.job = session.start_sweep(TINY.model_copy(update={"mounts": 2}))
        assert listener.stopped.wait(HUNG_S), "the sweep did not end"
        assert listener.job.exit_status == "success"
    finally:
        session.close()
        storage.close()
    events = listener.events
    start, first_pose = events.index("start"), events.index("pose")
    waiting, remounted = events.index("remount"), events.index("remounted")

    def paces(begin: int, end: int) -> set[float]:
        return {e for e in events[begin:end] if isinstance(e, float)}

    # (between the start and the first pose: the last idle lines, then the pose's own)
    assert paces(0, start) == {20.0}
    assert paces(first_pose, waiting) == {1000.0}
    assert paces(waiting, remounted) == {20.0}
    assert paces(remounted, events.index("stop")) == {1000.0}
    lines_waiting = sum(isinstance(e, float) for e in events[waiting:remounted])
    assert lines_waiting >= _RecordsThePace.WAIT_SAMPLES
