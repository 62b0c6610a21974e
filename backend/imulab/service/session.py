"""A connected rig: one thread owns its devices and runs sweeps, one at a time, as jobs.

When no sweep runs, the thread keeps reading the IMU so live views go on. Data flows one
way, to a `SessionListener` (the server's live stream and 3D view): every sample with the
joint angles read beside it, every document after storage has it, every change of the
installed mount. The session knows nothing of the web.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any, Protocol, TypeVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from imulab.acquisition.executor import SweepControl, SweepExecutor
from imulab.data.documents import Document, Remounted
from imulab.data.plans import PlanError, SweepPlan, expand
from imulab.data.states import ExitStatus, SweepState
from imulab.data.sweep_csv import Row
from imulab.devices.ax12 import speed_unit_from_rpm
from imulab.devices.interfaces import (
    DeviceError,
    ImuSample,
    RigBackend,
    Simulated,
    pace_for_watching,
)
from imulab.jobs import BusyError, Job, JobDetail, JobRegistry, JobStatus, Progress
from imulab.rig.config import RigConfig
from imulab.service.rig_answers import (
    InstalledMount,
    JogGoal,
    JointHealth,
    RigDescription,
    ServoHealth,
    Torque,
)
from imulab.storage import Storage, new_id

log = logging.getLogger(__name__)
DEVICE_RETRY_S = 1.0
COMMAND_TIMEOUT_S = 5.0
JOG_SPEED_RPM = 10.0
SAVE_EVERY_POSES = 10
T = TypeVar("T")


class SessionListener(Protocol):
    """Who follows the rig: called on the device thread, so each must be quick."""

    def sample(self, sample: ImuSample, q_deg: tuple[float, float] | None) -> None: ...

    def document(self, doc: Document) -> None: ...

    def mount_changed(self, mount: int) -> None: ...


class RemountPrompt(BaseModel):
    mount: int
    instruction: str


class AdaptiveStep(BaseModel):
    """One refit of an adaptive sweep: when, what it predicted, why it went on or stopped."""

    model_config = ConfigDict(json_schema_serialization_defaults_required=True)

    poses_done: int
    spent_s: float
    predicted_deg: float
    std: dict[str, float]
    reason: str
    refit_s: float = 0.0


class AdaptiveProgress(BaseModel):
    model_config = ConfigDict(json_schema_serialization_defaults_required=True)

    budget_s: float
    target_deg: float | None = None
    steps: list[AdaptiveStep] = Field(default_factory=list)
    stopped: str | None = None  # why it stopped, once it has
    planned: list[tuple[int, int, float, float]] = Field(
        default_factory=list, description="[index, mount, q1, q2] visited and queued"
    )


class SweepDetail(JobDetail):
    """A sweep job's own fields (the /api/sweeps shape); a record stored by an older server
    may lack the later ones."""

    omit_none = False

    id: str
    kind: str = "sweep"
    run_id: str
    plan: dict[str, Any] = Field(default_factory=dict)
    status: JobStatus
    state: SweepState  # the finer state; a record from before it existed: its status
    poses_done: int = 0
    poses_total: int = 0
    remount: RemountPrompt | None = None
    fault: str | None = None
    exit_status: ExitStatus | None = None
    reason: str = ""
    pose: int | None = None
    phase: str = ""
    failed_poses: list[int] = Field(default_factory=list)
    # the IMU die's temperature: the last pose's, and the span the sweep has seen (°C)
    temp_c: float | None = None
    temp_span_c: list[float] | None = None
    adaptive: AdaptiveProgress | None = None  # an adaptive sweep's refits

    @model_validator(mode="before")
    @classmethod
    def _state_from_status(cls, data: Any) -> Any:
        if isinstance(data, dict) and not data.get("state") and "status" in data:
            return {**data, "state": data["status"]}
        return data


class SweepJob(Job):
    """A sweep as a job: its plan, the operator's control, and what its documents said."""

    kind = "sweep"

    def __init__(self, plan: SweepPlan) -> None:
        run_id = new_id("run")
        super().__init__(run_id, run_id)
        self.plan = plan
        self.control = SweepControl()
        self.poses_done = 0
        self.poses_total = plan.total_poses()
        self.remount: RemountPrompt | None = None
        self.fault: str | None = None
        self.exit_status: ExitStatus | None = None
        self.reason = ""
        self.temp_c: float | None = None
        self.temp_span_c: list[float] | None = None
        self.adaptive: AdaptiveProgress | None = None
        if plan.adaptive is not None:
            self.adaptive = AdaptiveProgress(
                budget_s=plan.adaptive.budget_s,
                target_deg=plan.adaptive.target_deg,
                planned=[(p.index, p.mount, p.q1_deg, p.q2_deg) for p in expand(plan)],
            )

    def _saw_temperature(self, rows: list[Row]) -> None:
        temps = [r.temp for r in rows if r.temp is not None]
        if not temps:
            return
        self.temp_c = float(np.mean(temps))
        lo, hi = self.temp_span_c or [self.temp_c, self.temp_c]
        self.temp_span_c = [min(lo, self.temp_c), max(hi, self.temp_c)]

    def observe(self, doc: Document) -> None:
        if doc.kind == "start":
            self.poses_total = doc.poses_total
        elif doc.kind == "pose":
            self.poses_done = doc.poses_done
            self._saw_temperature(doc.rows)
            self.remount = None
            self.fault = None
        elif doc.kind == "remount":
            self.remount = RemountPrompt(mount=doc.mount, instruction=doc.instruction)
        elif doc.kind == "remounted":
            self.remount = None
        elif doc.kind == "fault":
            self.fault = doc.message
        elif doc.kind == "replan" and self.adaptive is not None:
            a = self.adaptive
            a.steps.append(
                AdaptiveStep(
                    poses_done=doc.poses_done,
                    spent_s=doc.spent_s,
                    predicted_deg=doc.predicted_deg,
                    std=doc.std,
                    reason=doc.reason,
                    refit_s=doc.refit_s,
                )
            )
            visited = a.planned[: doc.poses_done]
            a.planned = visited + [(i, m, q1, q2) for i, m, q1, q2, _ in doc.poses]
            self.poses_total = len(a.planned)
            if doc.stop:
                a.stopped = doc.reason
        elif doc.kind == "stop":
            self.exit_status, self.reason = doc.exit_status, doc.reason

    @property
    def state(self) -> SweepState:
        """The executor's state, except that a sweep it has ended is still running until
        its stop document (the exit status) has been recorded: an abort is asked for a
        moment before the executor stops, and a client follows the sweep until its end is
        known."""
        state = self.control.state
        if self.exit_status is None and not state.job_status.active:
            return SweepState.RUNNING
        return state

    @property
    def status(self) -> JobStatus:
        return self.state.job_status

    @property
    def progress(self) -> Progress:
        return Progress(done=self.poses_done, total=self.poses_total)

    def detail(self) -> SweepDetail:
        return SweepDetail(
            id=self.id,
            run_id=self.id,
            plan=self.plan.model_dump(),
            status=self.status,
            state=self.state,
            poses_done=self.poses_done,
            poses_total=self.poses_total,
            remount=self.remount,
            fault=self.fault,
            exit_status=self.exit_status,
            reason=self.reason,
            pose=self.control.pose,
            phase=self.control.phase,
            failed_poses=sorted(self.control.failed_poses),
            temp_c=self.temp_c,
            temp_span_c=self.temp_span_c,
            adaptive=self.adaptive,
        )

    def cancel(self) -> None:
        self.control.abort()


class RigSession:
    """Owns one rig back-end and the thread that drives it."""

    def __init__(
        self,
        backend: RigBackend,
        config: RigConfig,
        storage: Storage,
        jobs: JobRegistry,
        listener: SessionListener,
        rig_name: str,
    ) -> None:
        self.backend, self.config, self.storage = backend, config, storage
        self.jobs, self.listener = jobs, listener
        self.error: str | None = None
        # Which mount the IMU sits on is a fact of the physical rig: it outlives a sweep, a
        # reconnect and a restart (stored per rig), and only the operator changes it.
        self.rig_key = f"{rig_name}/{backend.name}"
        self.mount = storage.installed_mount(self.rig_key)
        if not 0 <= self.mount < len(config.mounts):
            self.mount = 0
        backend.remounted(self.mount)  # a simulated rig puts its IMU there too
        self._commanded_deg: tuple[float, float] | None = None  # the last jog's goal
        self._pending: SweepJob | None = None
        self._current: SweepJob | None = None
        self._lock = threading.Lock()
        self._commands: queue.SimpleQueue[tuple[Callable[[RigBackend], Any], Future[Any]]] = (
            queue.SimpleQueue()
        )
        self._closing = threading.Event()
        self._thread = threading.Thread(target=self._loop, name=f"rig-{backend.name}", daemon=True)
        self._thread.start()

    # --- requests -----------------------------------------------------------------------
    def start_sweep(self, plan: SweepPlan) -> SweepJob:
        plan.check_against(self.config)
        with self._lock:
            if self._sweep_owns_rig():
                raise BusyError("a sweep is already running on this rig; abort it or wait")
            job = SweepJob(plan)
            self._pending = job
        self.jobs.add(job)
        return job

    @property
    def commanded_deg(self) -> tuple[float, float] | None:
        """Where the joints were last told to go: a running sweep's pose, or a jog's goal."""
        job = self._current
        if job is not None and job.control.commanded_deg is not None:
            return job.control.commanded_deg
        return self._commanded_deg

    def command(self, action: Callable[[RigBackend], T]) -> T:
        """Run `action` on the device thread between live samples and return its result.

        The device thread owns the ports; while a sweep owns them, commands are refused."""
        if self.busy:
            raise BusyError("a sweep owns the rig; pause or abort it before jogging or reading")
        future: Future[T] = Future()
        self._commands.put((action, future))
        try:
            return future.result(COMMAND_TIMEOUT_S)
        except TimeoutError:
            raise DeviceError(
                f"the rig did not answer within {COMMAND_TIMEOUT_S:.0f} s (is it still connected?)"
            ) from None

    def servo_health(self) -> ServoHealth:
        """Per joint: servo id, temperature, voltage, load, the present angle and the status
        packets asked for again; the IMU lines skipped and lost since connecting."""

        def read(backend: RigBackend) -> ServoHealth:
            return ServoHealth(
                joints=[
                    JointHealth(
                        joint=joint.name,
                        servo_id=joint.servo_id,
                        **backend.servos.health(joint.servo_id),
                        q_deg=joint.deg_from_unit(backend.servos.present_position(joint.servo_id)),
                        retries=backend.servos.retries(joint.servo_id),
                    )
                    for joint in self.config.joints
                ],
                imu_corrupt_lines=backend.imu.corrupt_lines,
                imu_dropped_lines=backend.imu.dropped_lines,
            )

        return self.command(read)

    def jog(self, q1_deg: float, q2_deg: float) -> JogGoal:
        """Move both joints to (q1, q2) at a gentle speed, torque on; checked against limits."""
        goals: dict[int, int] = {}
        for joint, q in zip(self.config.joints, (q1_deg, q2_deg), strict=True):
            if not joint.min_deg <= q <= joint.max_deg:
                raise PlanError(
                    f"{joint.name} = {q:g}° is outside its limits "
                    f"[{joint.min_deg:g}°, {joint.max_deg:g}°]"
                )
            goals[joint.servo_id] = round(joint.unit_from_deg(q))

        def move(backend: RigBackend) -> None:
            for servo_id in goals:
                backend.servos.set_moving_speed(servo_id, speed_unit_from_rpm(JOG_SPEED_RPM))
                backend.servos.set_torque(servo_id, True)
            backend.servos.set_goals(goals)

        self.command(move)
        self._commanded_deg = (q1_deg, q2_deg)
        return JogGoal(goal_deg=[q1_deg, q2_deg])

    def declare_mount(self, mount: int) -> InstalledMount:
        """The operator says the IMU is on `mount` now (remounted by hand, between sweeps)."""
        if not 0 <= mount < len(self.config.mounts):
            raise PlanError(
                f"mount {mount} is not one of rig {self.config.name!r}'s mounts "
                f"(0–{len(self.config.mounts) - 1})"
            )
        self.command(lambda backend: backend.remounted(mount))
        self._installed(mount)
        return self.installed()

    def installed(self) -> InstalledMount:
        """The installed mount: its number and name."""
        return InstalledMount(mount=self.mount, name=self.config.mounts[self.mount].name)

    def _installed(self, mount: int) -> None:
        self.mount = mount
        self.storage.set_installed_mount(self.rig_key, mount)
        self.listener.mount_changed(mount)

    def set_torque(self, enabled: bool) -> Torque:
        """Torque on or off on every joint (off: the arm can be moved by hand)."""

        def apply(backend: RigBackend) -> None:
            for joint in self.config.joints:
                backend.servos.set_torque(joint.servo_id, enabled)

        self.command(apply)
        return Torque(torque=enabled)

    @property
    def busy(self) -> bool:
        with self._lock:
            return self._sweep_owns_rig()

    def _sweep_owns_rig(self) -> bool:
        """A sweep waits or runs (the caller holds the lock). One whose stop document is
        recorded no longer does: a client that sees its exit status may start the next sweep or
        jog at once, though the device thread lets go of it a moment later (the next request
        waits on that thread's queue)."""
        current = self._current
        return self._pending is not None or (current is not None and current.exit_status is None)

    def describe(self) -> RigDescription:
        """The back-end's description, with the session's state of the rig."""
        return RigDescription(
            **dict(self.backend.describe()),
            error=self.error,
            busy=self.busy,
            mounts=[m.name for m in self.config.mounts],
            installed_mount=self.mount,
            rig_key=self.rig_key,
        )

    def close(self, timeout_s: float = 10.0) -> None:
        """Abort any sweep, stop the thread, release the devices."""
        with self._lock:
            for job in (self._pending, self._current):
                if job is not None:
                    job.control.abort()
        self._closing.set()
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            log.error(
                "rig %s: the device thread did not stop in %g s", self.backend.name, timeout_s
            )
        self.backend.close()

    # --- the device thread ----------------------------------------------------------------
    def _loop(self) -> None:
        idle = False
        while not self._closing.is_set():
            with self._lock:
                job, self._pending = self._pending, None
                self._current = job
            if idle != (job is None):
                idle = job is None
                pace_for_watching(self.backend.clock, idle)
            try:
                if job is not None:
                    self._run(job)
                else:
                    self._run_commands()
                    q = self._read_q()
                    for sample in self.backend.imu.read_burst():
                        self.listener.sample(sample, q)
                self.error = None
            except DeviceError as exc:
                self.error = str(exc)
                log.warning("rig %s: %s", self.backend.name, exc)
                self._closing.wait(DEVICE_RETRY_S)
            except Exception as exc:  # a bug must not silently end the live stream
                self.error = f"internal error: {exc}"
                log.exception("rig %s: the device thread caught an error", self.backend.name)
                self._closing.wait(DEVICE_RETRY_S)
            finally:
                with self._lock:
                    self._current = None

    def _run_commands(self) -> None:
        while True:
            try:
                action, future = self._commands.get_nowait()
            except queue.Empty:
                return
            if not future.set_running_or_notify_cancel():
                continue
            try:
                future.set_result(action(self.backend))
            except Exception as exc:  # handed to the caller, who answers the request
                future.set_exception(exc)

    def _read_q(self) -> tuple[float, float]:
        j1, j2 = self.config.joints
        servos = self.backend.servos
        return (
            j1.deg_from_unit(servos.present_position(j1.servo_id)),
            j2.deg_from_unit(servos.present_position(j2.servo_id)),
        )

    def _run(self, job: SweepJob) -> None:
        def emit(doc: Document) -> None:
            if isinstance(doc, Remounted):
                self._installed(doc.mount)
            self.storage(doc)
            job.observe(doc)
            if doc.kind != "pose" or doc.poses_done % SAVE_EVERY_POSES == 0 or job.fault:
                self.jobs.save(job)
            self.listener.document(doc)

        executor = SweepExecutor(
            self.backend,
            self.config,
            job.plan,
            job.id,
            emit,
            job.control,
            on_sample=self.listener.sample,
            pause_on_fault=True,
            truth=self.backend.truth() if isinstance(self.backend, Simulated) else None,
            installed_mount=self.mount,
        )
        executor.run()
        self.jobs.finish(job)
