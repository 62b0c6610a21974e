"""Fits of stored runs as jobs, off the request thread: a worker pool loads the run's samples
from storage (as a sweep, no CSV in between), fits it with the rig config the run was
recorded with, and stores the calibration.

A full fit calibrates the rig too: its prior is the rig's last calibration, the new one is
stored with the rig (its history), and what moved since the last is flagged in both."""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from concurrent.futures import Future

from pydantic import Field

from imulab.calibration.fit import fit
from imulab.calibration.poses import FitError
from imulab.data.mountings import MountPolicy
from imulab.jobs import JobDetail, JobRegistry, JobStatus, JobWorker, WorkerJob
from imulab.rig.calibration import RigCalibration
from imulab.rig.config import RigConfig
from imulab.storage import Storage, new_id, samples_digest

FIT_WORKERS = 2  # a fit takes one core: two let a second wait less, more would queue anyway


class FitDetail(JobDetail):
    """A fit job's own fields."""

    id: str
    kind: str = "fit"
    run_id: str
    with_runs: list[str] = Field(default_factory=list)
    method: str
    status: JobStatus
    calibration_id: str | None = None
    error: str | None = None


class FitJob(WorkerJob):
    kind = "fit"
    steps = 1

    def __init__(
        self,
        run_id: str,
        method: str,
        with_runs: Sequence[str] = (),
        mounts: MountPolicy = "auto",
    ) -> None:
        super().__init__(new_id("fit"), run_id)
        self.method = method
        self.with_runs, self.mounts = list(with_runs), mounts
        self.calibration_id: str | None = None

    def description(self) -> str:
        return f"fit {self.id}"

    def detail(self) -> FitDetail:
        return FitDetail(
            id=self.id,
            run_id=self.run_id or "",
            with_runs=self.with_runs,
            method=self.method,
            status=self.state,
            calibration_id=self.calibration_id,
            error=self.error,
        )

    # A cancel stops a queued fit; one under way runs to its end (it has no checkpoint:
    # a fit takes seconds).


class Fitter:
    """Runs fit jobs in a small pool of worker threads."""

    def __init__(
        self,
        storage: Storage,
        jobs: JobRegistry,
        rig: RigConfig,
        rig_calibrated: Callable[[str, RigCalibration], None] | None = None,
    ) -> None:
        """`rig_calibrated(rig_key, calibration)` hears of every new rig calibration."""
        self.storage, self.rig = storage, rig
        self.rig_calibrated = rig_calibrated
        self.worker: JobWorker[FitJob] = JobWorker(jobs, "fit", "fits", FIT_WORKERS)

    def submit(
        self,
        run_id: str,
        method: str,
        with_runs: Sequence[str] = (),
        mounts: MountPolicy = "auto",
    ) -> tuple[FitJob, Future[str]]:
        """Queue a fit of a stored run (and `with_runs`, fitted jointly, their mounts
        joined by `mounts`); the future gives the stored calibration's id (kept with
        `run_id`)."""
        record = self.storage.run(run_id)  # an unknown run is a 404 now, not in the job
        for other in with_runs:
            if self.storage.run(other).device_id != record.device_id:
                raise FitError(
                    f"run {other} recorded another IMU than run {run_id}: fit them apart"
                )
        device = record.rig.get("device_id")
        return self.worker.submit(
            lambda: FitJob(run_id, method, [r for r in with_runs if r != run_id], mounts),
            functools.partial(
                self._run, device=None if device is None else str(device), rig_key=record.rig_key
            ),
        )

    def _run(self, job: FitJob, device: str | None, rig_key: str | None) -> str:
        run_id = job.run_id or ""
        runs = [run_id, *job.with_runs]
        sweeps = [self.storage.sweep_data(r) for r in runs]
        rig = self.storage.run_config(run_id) or self.rig  # the run's own rig, if known
        sources = [
            {"name": f"run {r}", "sha256": samples_digest(d)}
            for r, d in zip(runs, sweeps, strict=True)
        ]
        previous = self.last_rig_calibration(rig_key, before_run=run_id)
        cal = fit(
            sweeps,
            job.method,
            sources,
            rig=rig,
            device=device,
            rig_prior=previous,
            mounts=job.mounts,
        )
        rig_cal = cal.report.rig if cal.report is not None else None
        job.calibration_id = self.storage.add_calibration(run_id, job.method, cal.to_json())
        if rig_cal is not None and rig_key is not None:
            self.storage.add_rig_calibration(
                rig_key, run_id, job.calibration_id, rig_cal.model_dump_json()
            )
            if self.rig_calibrated is not None:
                self.rig_calibrated(rig_key, rig_cal)
        return job.calibration_id

    def last_rig_calibration(
        self, rig_key: str | None, before_run: str | None = None
    ) -> RigCalibration | None:
        """The rig's latest calibration (from a sweep before `before_run`): the prior of a
        fit, the live view's kinematics. None: not calibrated yet."""
        if rig_key is None:
            return None
        row = self.storage.latest_rig_calibration(rig_key, before_run)
        return None if row is None else row.calibration

    def close(self) -> None:
        """End what waits as cancelled; a fit under way runs to its end."""
        self.worker.close()
