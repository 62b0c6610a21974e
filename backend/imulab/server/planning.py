"""Plan optimization as a job, off the request thread: the optimizer searches for seconds to
a minute (more on a loaded machine), so a request only queues it; the job's progress and
result are read like a fit's (GET /api/jobs/{id}), and DELETE cancels it.

One worker: a second optimization waits for the first. At most `MAX_PENDING` wait or run at
once; one more is refused (409), so no client can fill the server with searches.
"""

from __future__ import annotations

import functools
import threading
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

from pydantic import BaseModel, ConfigDict

from imulab.calibration.plan_check import assess_plan
from imulab.calibration.plan_optimizer import optimize
from imulab.data.plans import expand, resolve_plan
from imulab.jobs import Job, JobRegistry, JobStatus, Progress
from imulab.rig.config import RigConfig
from imulab.server.responses import OptimizedPlan, PlanCheck
from imulab.service.session import BusyError
from imulab.storage import new_id

MAX_PENDING = 2  # optimizations queued or running at once
PROGRESS_STEPS = 100  # the job's progress counts hundredths of the search


class OptimizeCancelled(RuntimeError):
    """The optimization was cancelled while it searched."""


class OptimizeDetail(BaseModel):
    """An optimization job's own fields: its request, then its result or its error."""

    model_config = ConfigDict(json_schema_serialization_defaults_required=True)

    id: str
    kind: str = "optimize"
    status: JobStatus
    progress: Progress
    budget_s: float | None = None
    target_deg: float | None = None
    mounts: int
    phase: str = ""
    error: str | None = None
    result: OptimizedPlan | None = None


class OptimizeJob(Job):
    kind = "optimize"

    def __init__(self, budget_s: float | None, target_deg: float | None, mounts: int) -> None:
        super().__init__(new_id("opt"), None)
        self.budget_s, self.target_deg, self.mounts = budget_s, target_deg, mounts
        self.state = JobStatus.QUEUED
        self.done = 0
        self.phase = ""
        self.error: str | None = None
        self.result: OptimizedPlan | None = None
        self._cancelled = threading.Event()

    @property
    def status(self) -> JobStatus:
        return self.state

    @property
    def progress(self) -> Progress:
        return Progress(done=self.done, total=PROGRESS_STEPS)

    def detail(self) -> dict[str, Any]:
        return OptimizeDetail(
            id=self.id,
            status=self.state,
            progress=self.progress,
            budget_s=self.budget_s,
            target_deg=self.target_deg,
            mounts=self.mounts,
            phase=self.phase,
            error=self.error,
            result=self.result,
        ).model_dump(mode="json", exclude_none=True)

    def cancel(self) -> None:
        """A queued optimization does not start; a running one stops at its next step."""
        self._cancelled.set()

    def report(self, fraction: float, phase: str) -> None:
        """The optimizer's progress callback: also where a cancel takes effect."""
        if self._cancelled.is_set():
            raise OptimizeCancelled(f"optimization {self.id} was cancelled")
        self.done = max(self.done, min(PROGRESS_STEPS - 1, round(fraction * PROGRESS_STEPS)))
        self.phase = phase


@functools.lru_cache(maxsize=8)
def _seed_grid_check(rig_json: str, mounts: int) -> PlanCheck:
    """The seed grid's check on `mounts` mounts (the figures an optimized plan is shown
    beside): the same for every optimization on this rig, so computed once."""
    rig = RigConfig.model_validate_json(rig_json)
    return PlanCheck.of(assess_plan(resolve_plan("seed", mounts), rig))


def seed_grid_check(rig: RigConfig, mounts: int) -> PlanCheck:
    return _seed_grid_check(rig.model_dump_json(), mounts)


class Planner:
    """Runs optimization jobs on one worker thread."""

    def __init__(self, jobs: JobRegistry) -> None:
        self.jobs = jobs
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="optimize")
        self._lock = threading.Lock()

    def submit(
        self,
        rig: RigConfig,
        budget_s: float | None,
        target_deg: float | None,
        mounts: int,
        found: Callable[[OptimizedPlan], None] | None = None,
    ) -> tuple[OptimizeJob, Future[OptimizedPlan]]:
        """Queue an optimization; `found` hears of its plan (the 3D preview shows it).
        BusyError (409) when MAX_PENDING are already under way."""
        with self._lock:
            pending = [j for j in self.jobs.running("optimize") if j.status.active]
            if len(pending) >= MAX_PENDING:
                raise BusyError(
                    f"{len(pending)} plan optimizations are already queued or running; "
                    "wait for one to end or cancel it (DELETE /api/jobs/{id})"
                )
            job = OptimizeJob(budget_s, target_deg, mounts)
            self.jobs.add(job)
        return job, self._pool.submit(self._run, job, rig, found)

    def _run(
        self, job: OptimizeJob, rig: RigConfig, found: Callable[[OptimizedPlan], None] | None
    ) -> OptimizedPlan:
        if job._cancelled.is_set():
            job.state = JobStatus.CANCELLED
            self._end(job)
            raise OptimizeCancelled(f"optimization {job.id} was cancelled before it started")
        job.state = JobStatus.RUNNING
        self.jobs.save(job)
        try:
            best = optimize(
                rig,
                budget_s=job.budget_s,
                target_deg=job.target_deg,
                mounts=job.mounts,
                progress=job.report,
            )
            job.report(0.95, "checking the plan")
            job.result = OptimizedPlan(
                plan=best.plan,
                poses=[(p.mount, p.q1_deg, p.q2_deg) for p in expand(best.plan)],
                check=PlanCheck.of(assess_plan(best.plan, rig)),
                seed_grid=seed_grid_check(rig, job.mounts),
            )
            if found is not None:
                found(job.result)
            job.done, job.phase, job.state = PROGRESS_STEPS, "done", JobStatus.COMPLETED
        except OptimizeCancelled:
            job.state = JobStatus.CANCELLED
            raise
        except Exception as exc:
            job.state, job.error = JobStatus.FAILED, str(exc.args[0] if exc.args else exc)
            raise
        finally:
            self._end(job)
        return job.result

    def _end(self, job: OptimizeJob) -> None:
        self.jobs.finish(job)
        self.jobs.emit(job, {**job.detail(), "kind": "optimize_stop"})

    def close(self) -> None:
        """Cancel what waits and what runs, and wait for the worker to stop."""
        waiting = []
        for job in self.jobs.running("optimize"):
            job.cancel()
            if job.status == JobStatus.QUEUED:
                waiting.append(job)
        self._pool.shutdown(wait=True, cancel_futures=True)
        for job in waiting:  # their futures were cancelled: they never started
            if isinstance(job, OptimizeJob) and job.status == JobStatus.QUEUED:
                job.state = JobStatus.CANCELLED
                self._end(job)
