"""The Job model and this server's registry of jobs (see the package's docstring)."""

from __future__ import annotations

import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any, ClassVar, Literal

from pydantic import BaseModel, ConfigDict

from imulab.data.states import JobStatus
from imulab.storage import JobRecord, Progress, Storage

JobKind = Literal["sweep", "fit", "train", "optimize", "import", "noise"]


class BusyError(RuntimeError):
    """The rig already runs a sweep, or another job holds what was asked for (409)."""


class JobEnded(RuntimeError):
    """A request to steer or cancel a job that has already ended (409)."""


class JobNotHere(RuntimeError):
    """A job that is not running in this server (another's, or one a restart ended)."""


class JobDetail(BaseModel):
    """A kind's own fields of a job: its typed detail (each kind's route answers it), shown
    in the job's `detail` and stored there as JSON. Every field is in the answer, which the
    schema says, so the generated TypeScript types need no `?` where there is none."""

    model_config = ConfigDict(json_schema_serialization_defaults_required=True)

    # Its JSON leaves out the fields that are None (False: written as null, as the sweep's
    # and the training's always were).
    omit_none: ClassVar[bool] = True

    def as_json(self) -> dict[str, Any]:
        """JSON-ready, as the job's `detail` and storage hold it."""
        return self.model_dump(mode="json", exclude_none=self.omit_none)


class JobView(JobRecord):
    """A job as the API shows it, live or stored (its kind one of this server's)."""

    kind: JobKind


class Job(ABC):
    """One long action. Subclasses say what their status, progress and detail are, and how
    they are cancelled; the registry stores and publishes them."""

    kind: ClassVar[JobKind]

    def __init__(self, job_id: str, run_id: str | None) -> None:
        self.id, self.run_id = job_id, run_id
        self.created = time.time()

    @property
    @abstractmethod
    def status(self) -> JobStatus: ...

    @property
    @abstractmethod
    def progress(self) -> Progress: ...

    @abstractmethod
    def detail(self) -> JobDetail:
        """The kind's own fields, as they are now."""

    @abstractmethod
    def cancel(self) -> None:
        """Ask the job to stop (it ends as cancelled at its next checkpoint)."""

    def record(self) -> JobDetail:
        """What storage keeps of it: the detail, and any result too big to show in lists (a
        kind's record model, its detail's with that result added)."""
        return self.detail()


class JobRegistry:
    """This server's jobs: the live ones in memory, every one in storage."""

    def __init__(self, storage: Storage, publish: Callable[[dict[str, Any]], None]) -> None:
        self.storage, self.publish = storage, publish
        self._live: dict[str, Job] = {}
        self._lock = threading.Lock()

    # --- a job's life ------------------------------------------------------------------
    def add(self, job: Job) -> Job:
        with self._lock:
            self._live[job.id] = job
        self.save(job)
        return job

    def save(self, job: Job) -> None:
        """Store the job's status, progress and detail as they are now."""
        p = job.progress
        self.storage.save_job(
            job.id,
            job.kind,
            job.run_id,
            job.status.value,
            job.record().as_json(),
            (p.done, p.total),
        )

    def emit(self, job: Job, document: dict[str, Any]) -> None:
        """A document of a job that is not a sweep: stored with the job, and published."""
        body = {"job_id": job.id, "run_id": job.run_id, "time": time.time(), **document}
        self.storage.add_job_documents(job.id, [body])
        self.publish(body)

    def finish(self, job: Job) -> None:
        """The job has ended: store it for good and let go of it (its results are stored)."""
        self.save(job)
        with self._lock:
            self._live.pop(job.id, None)

    # --- looking jobs up -----------------------------------------------------------------
    def live(self, job_id: str) -> Job | None:
        with self._lock:
            return self._live.get(job_id)

    def running(self, kind: JobKind) -> list[Job]:
        with self._lock:
            return [j for j in self._live.values() if j.kind == kind]

    def view(self, job_id: str) -> JobView:
        """The job, live if this server runs it, else as stored (NotFound if unknown)."""
        return self._view(self.storage.job(job_id))

    def views(
        self, kind: str | None = None, run_id: str | None = None, rig: str | None = None
    ) -> list[JobView]:
        return [self._view(j) for j in self.storage.jobs(kind, run_id, rig)]

    def _view(self, stored: JobRecord) -> JobView:
        job = self.live(stored.id)
        if job is None:
            return JobView.model_validate(stored, from_attributes=True)
        return JobView(
            id=job.id,
            kind=job.kind,
            run_id=job.run_id,
            status=job.status,
            created=stored.created,
            updated=stored.updated,
            progress=job.progress,
            detail=job.detail().as_json(),
            rig=stored.rig,
            owner=stored.owner,
        )

    def cancel(self, job_id: str) -> JobView:
        """Cancel a queued, running or paused job of this server."""
        view = self.view(job_id)
        if not view.status.active:
            raise JobEnded(f"job {job_id} has already ended ({view.status}); nothing to cancel")
        job = self.live(job_id)
        if job is None:
            raise JobNotHere(
                f"job {job_id} is not running in this server"
                + (" (its server has gone)" if view.stale else f" (rig {view.rig})")
            )
        job.cancel()
        return self.view(job_id)

    def documents(self, job_id: str) -> list[dict[str, Any]]:
        return self.storage.job_documents(job_id)
