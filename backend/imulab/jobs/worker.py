"""Jobs that a worker pool runs from start to end: fits, plan optimizations, bag imports and
noise analyses share one life, written here once.

`WorkerJob` holds what every such job has (its state, progress as `done` of `steps`, its
phase, its error, a cancel flag) and `checkpoint`, where a cancel takes effect.
`JobWorker` runs one kind of them on a small thread pool: at most `max_pending` queued or
running (BusyError, a 409, beyond), each stored as it starts and ends and announced by a
`<kind>_stop` document, and `close` ends what waits as cancelled.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any, ClassVar, Generic, TypeVar

from imulab.data.states import JobStatus
from imulab.jobs.registry import BusyError, Job, JobKind, JobRegistry
from imulab.storage import Progress

J = TypeVar("J", bound="WorkerJob")
T = TypeVar("T")


class JobCancelled(RuntimeError):
    """The job stopped at a checkpoint (or before it started) because it was cancelled."""


class WorkerJob(Job):
    """One job of a `JobWorker`. Subclasses add their request and result fields and say
    what their detail is; the worker moves the state."""

    steps: ClassVar[int] = 100  # progress counts `done` of this many steps

    def __init__(self, job_id: str, run_id: str | None) -> None:
        super().__init__(job_id, run_id)
        self.state = JobStatus.QUEUED
        self.done = 0
        self.phase = "queued"
        self.error: str | None = None
        self._cancelled = threading.Event()

    @property
    def status(self) -> JobStatus:
        return self.state

    @property
    def progress(self) -> Progress:
        return Progress(done=self.done, total=self.steps)

    def cancel(self) -> None:
        """A queued job does not start; a running one stops at its next checkpoint."""
        self._cancelled.set()

    @property
    def cancel_requested(self) -> bool:
        return self._cancelled.is_set()

    def description(self) -> str:
        """The job in words, for its messages ("the import of x.bag")."""
        return f"{self.kind} job {self.id}"

    def checkpoint(self, done: int | None = None, phase: str | None = None) -> None:
        """Where a cancel takes effect (JobCancelled); otherwise the progress so far. It
        never goes back, and reaches `steps` only when the job completes."""
        if self._cancelled.is_set():
            raise JobCancelled(f"{self.description()} was cancelled")
        if done is not None:
            self.done = max(self.done, min(done, self.steps - 1))
        if phase is not None:
            self.phase = phase

    def released(self) -> None:
        """Let go of what the job holds (files, say) once it has ended, however it ended."""

    def stop_document(self) -> dict[str, Any]:
        """The document that announces the job's end."""
        return {**self.detail().as_json(), "kind": f"{self.kind}_stop"}


class JobWorker(Generic[J]):
    """Runs the jobs of one kind on `workers` threads."""

    def __init__(
        self,
        jobs: JobRegistry,
        kind: JobKind,
        noun: str,
        workers: int = 1,
        max_pending: int | None = None,
    ) -> None:
        """`noun` names the jobs in the 409's words ("bag imports")."""
        self.jobs, self.kind, self.noun = jobs, kind, noun
        self.max_pending = max_pending
        self._pool = ThreadPoolExecutor(workers, thread_name_prefix=kind)
        self._lock = threading.Lock()

    def pending(self) -> list[Job]:
        return [j for j in self.jobs.running(self.kind) if j.status.active]

    def room(self) -> None:
        """BusyError (409) while `max_pending` jobs are queued or running."""
        pending = self.pending()
        if self.max_pending is not None and len(pending) >= self.max_pending:
            raise BusyError(
                f"{len(pending)} {self.noun} are already queued or running; wait for one to "
                "end or cancel it (DELETE /api/jobs/{id})"
            )

    def submit(self, make: Callable[[], J], work: Callable[[J], T]) -> tuple[J, Future[T]]:
        """Make a job (if there is room) and queue `work(job)`; the future gives its
        result, or raises JobCancelled or the work's error."""
        with self._lock:
            self.room()
            job = make()
            self.jobs.add(job)
        return job, self._pool.submit(self._run, job, work)

    def _run(self, job: J, work: Callable[[J], T]) -> T:
        try:
            job.checkpoint()  # cancelled while it waited
            job.state = JobStatus.RUNNING
            self.jobs.save(job)
            result = work(job)
            job.done, job.phase, job.state = job.steps, "done", JobStatus.COMPLETED
            return result
        except JobCancelled:
            job.state, job.phase = JobStatus.CANCELLED, "cancelled"
            raise
        except Exception as exc:
            job.state, job.phase = JobStatus.FAILED, "failed"
            job.error = str(exc.args[0] if exc.args else exc)
            raise
        finally:
            self._end(job)

    def _end(self, job: WorkerJob) -> None:
        job.released()
        self.jobs.finish(job)
        self.jobs.emit(job, job.stop_document())

    def close(self) -> None:
        """Cancel what waits and what runs, wait for the workers to stop, and end what
        never started as cancelled."""
        waiting = []
        for job in self.jobs.running(self.kind):
            job.cancel()
            if job.status == JobStatus.QUEUED:
                waiting.append(job)
        self._pool.shutdown(wait=True, cancel_futures=True)
        for job in waiting:  # their futures were cancelled: they never started
            if isinstance(job, WorkerJob) and job.status == JobStatus.QUEUED:
                job.state, job.phase = JobStatus.CANCELLED, "cancelled"
                self._end(job)
