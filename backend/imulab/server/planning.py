"""Plan optimization as a job, off the request thread: the optimizer searches for seconds to
a minute (more on a loaded machine), so a request only queues it; the job's progress and
result are read like a fit's (GET /api/jobs/{id}), and DELETE cancels it.

One worker: a second optimization waits for the first. At most `MAX_PENDING` wait or run at
once; one more is refused (409), so no client can fill the server with searches.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from concurrent.futures import Future

from imulab.calibration.plan_check import assess_plan
from imulab.calibration.plan_optimizer import optimize
from imulab.data.plans import expand, resolve_plan
from imulab.jobs import JobDetail, JobRegistry, JobStatus, JobWorker, Progress, WorkerJob
from imulab.rig.config import RigConfig
from imulab.server.responses import OptimizedPlan, PlanCheck
from imulab.storage import new_id

MAX_PENDING = 2  # optimizations queued or running at once
PROGRESS_STEPS = 100  # the job's progress counts hundredths of the search


class OptimizeDetail(JobDetail):
    """An optimization job's own fields: its request, then its result or its error."""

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


class OptimizeJob(WorkerJob):
    kind = "optimize"
    steps = PROGRESS_STEPS

    def __init__(self, budget_s: float | None, target_deg: float | None, mounts: int) -> None:
        super().__init__(new_id("opt"), None)
        self.budget_s, self.target_deg, self.mounts = budget_s, target_deg, mounts
        self.result: OptimizedPlan | None = None

    def description(self) -> str:
        return f"optimization {self.id}"

    def detail(self) -> OptimizeDetail:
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
        )

    def report(self, fraction: float, phase: str) -> None:
        """The optimizer's progress callback: also where a cancel takes effect."""
        self.checkpoint(round(fraction * PROGRESS_STEPS), phase)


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
        self.worker: JobWorker[OptimizeJob] = JobWorker(
            jobs, "optimize", "plan optimizations", 1, MAX_PENDING
        )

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
        return self.worker.submit(
            lambda: OptimizeJob(budget_s, target_deg, mounts),
            functools.partial(self._run, rig=rig, found=found),
        )

    @staticmethod
    def _run(
        job: OptimizeJob, rig: RigConfig, found: Callable[[OptimizedPlan], None] | None
    ) -> OptimizedPlan:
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
        return job.result

    def close(self) -> None:
        """Cancel what waits and what runs, and wait for the worker to stop."""
        self.worker.close()
