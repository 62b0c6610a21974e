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
from concurrent.futures import Future
from typing import Any

from imulab.data.states import RunStatus
from imulab.interop.kalibr import noise_report_file
from imulab.jobs import JobDetail, JobRegistry, JobStatus, JobWorker, Progress, WorkerJob
from imulab.noise.capture import DATASHEET_DENSITY, NoiseReport, analyse_capture
from imulab.server.responses import NoiseReportView
from imulab.storage import Storage, new_id

MAX_PENDING = 2
KEPT_REPORTS = 8  # finished runs whose report is kept in memory
STEPS = ("queued", "loading the samples", "analysing", "done")


class NoiseDetail(JobDetail):
    """A noise job's own fields: its run, its phase, then its report (as GET
    /api/runs/{id}/noise gives it) or its error."""

    id: str
    kind: str = "noise"
    run_id: str
    status: JobStatus
    progress: Progress
    phase: str = "queued"
    error: str | None = None
    report: NoiseReportView | None = None


def report_view(report: NoiseReport) -> NoiseReportView:
    """The report as the API shows it: its file's fields and the datasheet's densities."""
    return NoiseReportView(**dict(noise_report_file(report)), datasheet=DATASHEET_DENSITY)


class NoiseJob(WorkerJob):
    kind = "noise"
    steps = len(STEPS) - 1

    def __init__(self, run_id: str) -> None:
        super().__init__(new_id("noise"), run_id)
        self.report: NoiseReportView | None = None

    def description(self) -> str:
        return f"the noise analysis of run {self.run_id}"

    def detail(self) -> NoiseDetail:
        return NoiseDetail(
            id=self.id,
            run_id=self.run_id or "",
            status=self.state,
            progress=self.progress,
            phase=STEPS[self.done],
            error=self.error,
            report=self.report,
        )

    def advance(self, step: int) -> None:
        """On to STEPS[step] (where a cancel takes effect)."""
        self.checkpoint(step)

    def stop_document(self) -> dict[str, Any]:
        return {"kind": "noise_stop", "status": self.state.value}  # the report stays stored


class NoiseAnalyst:
    """Runs noise jobs on one worker thread and keeps the last finished runs' reports."""

    def __init__(self, storage: Storage, jobs: JobRegistry) -> None:
        self.storage = storage
        self.worker: JobWorker[NoiseJob] = JobWorker(
            jobs, "noise", "noise analyses", 1, MAX_PENDING
        )
        self._lock = threading.Lock()
        self._reports: OrderedDict[str, NoiseReport] = OrderedDict()

    def submit(self, run_id: str) -> tuple[NoiseJob, Future[NoiseReport]]:
        """Queue the analysis of a stored run (NotFound now for an unknown run)."""
        self.storage.run(run_id)
        return self.worker.submit(lambda: NoiseJob(run_id), self._run)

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
        job.advance(1)
        self.worker.jobs.save(job)
        report = self._analyse(job.run_id or "", job)
        job.report = report_view(report)
        return report

    def close(self) -> None:
        """Cancel what waits and what runs, and wait for the worker to stop."""
        self.worker.close()
