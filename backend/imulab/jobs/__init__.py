"""Long actions as one kind of resource (labthings-fastapi's invocations): sweeps, fits,
trainings, plan optimizations, bag imports and noise analyses are Jobs with a status,
progress, a typed detail, documents and a cancel.

A job lives in memory while this server runs it (`JobRegistry`), where its state is
freshest, and is stored as it goes (status, progress, detail, documents), so it outlives
the server: once it ends it is answered from storage alone.

- `registry`: the Job model (`Job`, `JobView`; `Progress` is storage's) and `JobRegistry`;
- `worker`: `WorkerJob` and `JobWorker`, the life that fits, plan optimizations, bag imports
  and noise analyses share (queued on a pool, bounded, cancelled at checkpoints).
"""

from imulab.data.states import JobStatus
from imulab.jobs.registry import (
    BusyError,
    Job,
    JobDetail,
    JobEnded,
    JobKind,
    JobNotHere,
    JobRegistry,
    JobView,
)
from imulab.jobs.worker import JobCancelled, JobWorker, WorkerJob
from imulab.storage import NotFound, Progress

__all__ = [
    "BusyError",
    "Job",
    "JobCancelled",
    "JobDetail",
    "JobEnded",
    "JobKind",
    "JobNotHere",
    "JobRegistry",
    "JobStatus",
    "JobView",
    "JobWorker",
    "NotFound",
    "Progress",
    "WorkerJob",
]
