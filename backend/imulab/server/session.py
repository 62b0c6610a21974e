"""A connected rig in the server: one thread owns its devices and runs sweeps one at a time.

When no sweep runs, the thread keeps reading the IMU so the live plots and the 3D view go on.
Every document a sweep emits goes to storage first, then to the document hub.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from imulab.acquisition.documents import Document, summary
from imulab.acquisition.executor import SweepControl, SweepExecutor
from imulab.acquisition.plans import SweepPlan
from imulab.acquisition.storage import Storage, new_id
from imulab.devices.interfaces import DeviceError, ImuSample, RigBackend
from imulab.rig.config import RigConfig
from imulab.server.hubs import Hub
from imulab.server.live_fusion import LiveFusion
from imulab.server.scene import RigScene

log = logging.getLogger(__name__)
DEVICE_RETRY_S = 1.0


@dataclass(frozen=True)
class LiveSample:
    """What the live websocket sends: a raw sample, the measured joint angles and, while a
    calibration is active, the fused orientation."""

    sample: ImuSample
    q_deg: tuple[float, float] | None
    fused: dict[str, Any] | None = None


class BusyError(RuntimeError):
    """The rig already runs a sweep."""


@dataclass
class SweepJob:
    """A sweep as a resource: its plan, state, progress and control."""

    id: str
    plan: SweepPlan
    control: SweepControl = field(default_factory=SweepControl)
    poses_done: int = 0
    poses_total: int = 0
    remount: dict[str, Any] | None = None
    fault: str | None = None
    exit_status: str | None = None
    reason: str = ""
    started: float = field(default_factory=time.time)

    def observe(self, doc: Document) -> None:
        if doc.kind == "start":
            self.poses_total = doc.poses_total
        elif doc.kind == "pose":
            self.poses_done = doc.poses_done
            self.remount = None
            self.fault = None
        elif doc.kind == "remount":
            self.remount = {"mount": doc.mount, "instruction": doc.instruction}
        elif doc.kind == "fault":
            self.fault = doc.message
        elif doc.kind == "stop":
            self.exit_status, self.reason = doc.exit_status, doc.reason

    def as_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "run_id": self.id,
            "plan": self.plan.model_dump(),
            "state": self.control.state,
            "poses_done": self.poses_done,
            "poses_total": self.poses_total,
            "remount": self.remount,
            "fault": self.fault,
            "exit_status": self.exit_status,
            "reason": self.reason,
        }


class RigSession:
    """Owns one rig back-end and the thread that drives it."""

    def __init__(
        self,
        backend: RigBackend,
        config: RigConfig,
        storage: Storage,
        live: Hub[LiveSample],
        documents: Hub[dict[str, Any]],
        scene: RigScene | None,
    ) -> None:
        self.backend, self.config, self.storage = backend, config, storage
        self.live, self.documents, self.scene = live, documents, scene
        self.jobs: dict[str, SweepJob] = {}
        self.error: str | None = None
        self.fusion: LiveFusion | None = None  # set by the app when a calibration is active
        self.mount = 0
        self._pending: SweepJob | None = None
        self._current: SweepJob | None = None
        self._lock = threading.Lock()
        self._closing = threading.Event()
        if scene is not None:
            scene.show_rig(config)
        self._thread = threading.Thread(target=self._loop, name=f"rig-{backend.name}", daemon=True)
        self._thread.start()

    # --- requests from the API -------------------------------------------------------------
    def start_sweep(self, plan: SweepPlan) -> SweepJob:
        plan.check_against(self.config)
        with self._lock:
            if self._pending is not None or self._current is not None:
                raise BusyError("a sweep is already running on this rig; abort it or wait")
            job = SweepJob(new_id("run"), plan)
            job.poses_total = plan.poses_per_mount() * plan.mounts
            self.jobs[job.id] = job
            self._pending = job
        return job

    @property
    def busy(self) -> bool:
        with self._lock:
            return self._pending is not None or self._current is not None

    def describe(self) -> dict[str, Any]:
        return {
            **self.backend.describe(),
            "error": self.error,
            "busy": self.busy,
            "mounts": [m.name for m in self.config.mounts],
        }

    def close(self, timeout_s: float = 10.0) -> None:
        """Abort any sweep, stop the thread, release the devices."""
        with self._lock:
            for job in (self._pending, self._current):
                if job is not None:
                    job.control.abort()
        self._closing.set()
        self._thread.join(timeout_s)
        self.backend.close()

    # --- the device thread ----------------------------------------------------------------
    def _loop(self) -> None:
        while not self._closing.is_set():
            with self._lock:
                job, self._pending = self._pending, None
                self._current = job
            try:
                if job is not None:
                    self._run(job)
                else:
                    self._on_sample(self.backend.imu.read(), self._read_q())
                self.error = None
            except DeviceError as exc:
                self.error = str(exc)
                log.warning("rig %s: %s", self.backend.name, exc)
                self._closing.wait(DEVICE_RETRY_S)
            finally:
                with self._lock:
                    self._current = None

    def _read_q(self) -> tuple[float, float]:
        j1, j2 = self.config.joints
        servos = self.backend.servos
        return (
            j1.deg_from_unit(servos.present_position(j1.servo_id)),
            j2.deg_from_unit(servos.present_position(j2.servo_id)),
        )

    def _on_sample(self, sample: ImuSample, q: tuple[float, float] | None) -> None:
        fusion = self.fusion
        fused = fusion.update(sample, q, self.mount) if fusion is not None else None
        self.live.publish(LiveSample(sample, q, fused))
        if self.scene is not None:
            if q is not None:
                self.scene.update(*q)
            if fused is not None and "R_world_imu" in fused:
                self.scene.update_fused(fused["R_world_imu"], fused.get("error_deg"))

    def _run(self, job: SweepJob) -> None:
        truth = getattr(self.backend, "truth", None)

        def emit(doc: Document) -> None:
            if doc.kind in ("pose", "remount"):
                self.mount = doc.mount
            self.storage(doc)
            job.observe(doc)
            self.documents.publish(summary(doc))

        executor = SweepExecutor(
            self.backend,
            self.config,
            job.plan,
            job.id,
            emit,
            job.control,
            on_sample=self._on_sample,
            pause_on_fault=True,
            truth=truth() if callable(truth) else None,
        )
        executor.run()
