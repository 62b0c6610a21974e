"""A stored run's noise analysis as a job (issue 25.2): loading an hours-long hold from the
database and fitting its Allan deviations takes seconds to a minute, so POST
/api/runs/{id}/noise only queues it; GET /api/noise/{job_id} gives its phase and, once
completed, the report; DELETE /api/jobs/{id} cancels it between its steps.

One worker; at most MAX_PENDING wait or run at once (409 beyond). The reports of the last
few finished runs are kept, so the report and its imu.yaml are answered at once afterwards;
the GET routes otherwise start a job and wait for it on no thread of the server's.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

from pydantic import BaseModel, ConfigDict

from imulab.data.states import RunStatus
from imulab.interop.kalibr import report_json
from imulab.jobs import Job, JobRegistry, JobStatus, Progress
from imulab.noise.capture import DATASHEET_DENSITY, NoiseReport, analyse_capture
from imulab.server.responses import NoiseReportView
from imulab.service.session import BusyError
from imulab.storage import Storage, new_id

MAX_PENDING = 2
KEPT_REPORTS = 8  # finished runs whose report is kept in memory
STEPS = ("queued", "loading the samples", "analysing", "done")


class NoiseCancelled(RuntimeError):
    """The analysis was cancelled."""


class NoiseDetail(BaseModel):
    """A noise job's own fields: its run, its phase, then its report (as GET
    /api/runs/{id}/noise gives it) or its error."""

    model_config = ConfigDict(json_schema_serialization_defaults_required=True)

    id: str
    kind: str = "noise"
    run_id: str
    status: JobStatus
    progress: Progress
    phase: str = "queued"
    error: str | None = None
    report: NoiseReportView | None = None


def report_view(report: NoiseReport) -> dict[str, Any]:
    """The report as the API shows it (NoiseReportView's fields)."""
    return {**report_json(report), "datasheet": DATASHEET_DENSITY}


class NoiseJob(Job):
    kind = "noise"

    def __init__(self, run_id: str) -> None:
        super().__init__(new_id("noise"), run_id)
        self.state = JobStatus.QUEUED
        self.step = 0
        self.error: str | None = None
        self.report: NoiseReportView | None = None
        self._cancelled = threading.Event()

    @property
    def status(self) -> JobStatus:
        return self.state

    @property
    def progress(self) -> Progress:
        return Progress(done=self.step, total=len(STEPS) - 1)

    def detail(self) -> dict[str, Any]:
        return NoiseDetail(
            id=self.id,
            run_id=self.run_id or "",
            status=self.state,
            progress=self.progress,
            phase=STEPS[self.step],
            error=self.error,
            report=self.report,
        ).model_dump(mode="json", exclude_none=True)

    def cancel(self) -> None:
        """A queued analysis does not start; a running one stops before its next step."""
        self._cancelled.set()

    def advance(self, step: int) -> None:
        if self._cancelled.is_set():
            raise NoiseCancelled(f"the noise analysis of run {self.run_id} was cancelled")
        self.step = step


class NoiseAnalyst:
    """Runs noise jobs on one worker thread and keeps the last finished runs' reports."""

    def __init__(self, storage: Storage, jobs: JobRegistry) -> None:
        self.storage, self.jobs = storage, jobs
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="noise")
        self._lock = threading.Lock()
        self._reports: OrderedDict[str, NoiseReport] = OrderedDict()

    def submit(self, run_id: str) -> tuple[NoiseJob, Future[NoiseReport]]:
        """Queue the analysis of a stored run (NotFound now for an unknown run)."""
        self.storage.run(run_id)
        with self._lock:
            pending = [j for j in self.jobs.running("noise") if j.status.active]
            if len(pending) >= MAX_PENDING:
                raise BusyError(
                    f"{len(pending)} noise analyses are already queued or running; wait for "
                    "one to end or cancel it (DELETE /api/jobs/{id})"
                )
            job = NoiseJob(run_id)
            self.jobs.add(job)
        return job, self._pool.submit(self._run, job)

    def kept(self, run_id: str) -> NoiseReport | None:
        """The finished run's report, if one of the last analyses was of it."""
        with self._lock:
            return self._reports.get(run_id)

    def _analyse(self, run_id: str, job: NoiseJob) -> NoiseReport:
        finished = self.storage.run(run_id).status not in (RunStatus.RUNNING, RunStatus.PAUSED)
        data = self.storage.sweep_data(run_id)
        job.advance(2)
        report = analyse_capture(data)
        if finished:  # a hold still recording grows: its report is not kept
            with self._lock:
                self._reports[run_id] = report
                self._reports.move_to_end(run_id)
                while len(self._reports) > KEPT_REPORTS:
                    self._reports.popitem(last=False)
        return report

    def _run(self, job: NoiseJob) -> NoiseReport:
        try:
            job.advance(0)
            job.state = JobStatus.RUNNING
            job.advance(1)
            self.jobs.save(job)
            report = self._analyse(job.run_id or "", job)
            job.report, job.step = NoiseReportView.model_validate(report_view(report)), 3
            job.state = JobStatus.COMPLETED
            return report
        except NoiseCancelled:
            job.state = JobStatus.CANCELLED
            raise
        except Exception as exc:
            job.state, job.error = JobStatus.FAILED, str(exc.args[0] if exc.args else exc)
            raise
        finally:
            self.jobs.finish(job)
            self.jobs.emit(job, {"kind": "noise_stop", "status": job.state.value})

    def close(self) -> None:
        """Cancel what waits and what runs, and wait for the worker to stop."""
        waiting = []
        for job in self.jobs.running("noise"):
            job.cancel()
            if job.status == JobStatus.QUEUED:
                waiting.append(job)
        self._pool.shutdown(wait=True, cancel_futures=True)
        for job in waiting:
            if isinstance(job, NoiseJob) and job.status == JobStatus.QUEUED:
                job.state = JobStatus.CANCELLED
                self.jobs.finish(job)
