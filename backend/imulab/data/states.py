"""The state machines' vocabularies, one enum each, and the only translations between them.

- `SweepState`: the executor's own state while a sweep runs (finer than a job's status).
- `JobStatus`: any job's status (sweeps, fits, trainings, plan optimizations).
- `ExitStatus`: how a run ended, as its stop document says.
- `RunStatus`: a stored run's status in the runs table.

They are `StrEnum`s: stored, sent and compared as their plain values, so the database, the
JSON and the generated TypeScript (string unions) keep the words they always had.
"""

from __future__ import annotations

from enum import StrEnum


class JobStatus(StrEnum):
    QUEUED = "queued"
    RUNNING = "running"
    PAUSED = "paused"
    COMPLETED = "completed"
    FAILED = "failed"
    CANCELLED = "cancelled"

    @property
    def active(self) -> bool:
        """Queued, running or paused: the job may still change."""
        return self in (JobStatus.QUEUED, JobStatus.RUNNING, JobStatus.PAUSED)


class ExitStatus(StrEnum):
    SUCCESS = "success"
    ABORTED = "aborted"
    FAILED = "failed"

    @property
    def sweep_state(self) -> SweepState:
        return {
            ExitStatus.SUCCESS: SweepState.COMPLETED,
            ExitStatus.ABORTED: SweepState.CANCELLED,
            ExitStatus.FAILED: SweepState.FAILED,
        }[self]

    @property
    def run_status(self) -> RunStatus:
        return {
            ExitStatus.SUCCESS: RunStatus.COMPLETED,
            ExitStatus.ABORTED: RunStatus.ABORTED,
            ExitStatus.FAILED: RunStatus.FAILED,
        }[self]


class SweepState(StrEnum):
    QUEUED = "queued"
    RUNNING = "running"
    PAUSED = "paused"  # by the operator
    FAULT = "fault"  # paused by a device fault, waiting for the operator
    WAITING_REMOUNT = "waiting_remount"  # paused until the operator has remounted the IMU
    COMPLETED = "completed"
    CANCELLED = "cancelled"
    FAILED = "failed"

    @property
    def job_status(self) -> JobStatus:
        """The sweep's state as a job's status (the finer state stays in the job's `state`)."""
        if self in (SweepState.FAULT, SweepState.WAITING_REMOUNT):
            return JobStatus.PAUSED
        return JobStatus(self.value)


class RunStatus(StrEnum):
    RUNNING = "running"
    PAUSED = "paused"
    COMPLETED = "completed"
    ABORTED = "aborted"
    FAILED = "failed"
    INTERRUPTED = "interrupted"  # the server stopped during the run

    @property
    def active(self) -> bool:
        return self in (RunStatus.RUNNING, RunStatus.PAUSED)
