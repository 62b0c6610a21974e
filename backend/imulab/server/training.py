"""Training as a server job: a thread per job, its epochs as documents, cancel; the trained
model is stored with the job (and read from storage once the job has ended)."""

from __future__ import annotations

import threading
import time

import numpy as np
from pydantic import Field

from imulab.calibration.contract import Calibration
from imulab.data.sweep_csv import SweepData
from imulab.jobs import JobDetail, JobRegistry, JobStatus, Progress, WorkerJob
from imulab.learning.advice import needs_calibration
from imulab.learning.dataset import split_by_pose, static_rows
from imulab.learning.metrics import AngleMetrics
from imulab.learning.model_file import NetworkModel
from imulab.learning.train import (
    TrainingCancelled,
    TrainOptions,
    default_calibration,
    predict_angles,
    train,
)
from imulab.rig.config import RigConfig
from imulab.storage import new_id

PROGRESS_EVERY_S = 0.2


class TrainDetail(JobDetail):
    """A training job's own fields (the /api/trainings shape); a record stored by an older
    server may lack the later ones."""

    omit_none = False

    id: str
    kind: str = "train"
    status: JobStatus
    state: JobStatus
    run_id: str = ""
    arch: str = ""
    inputs: str = ""
    epoch: int = 0
    max_epochs: int = 0
    train_loss: float | None = None
    validation_loss: float | None = None
    history: list[tuple[int, float, float]] = Field(
        default_factory=list, description="[epoch, train, validation]"
    )
    error: str | None = None
    # per part (train, validation, test, …): {"samples": n, joint name: its figures}
    metrics: dict[str, AngleMetrics] | None = None
    # per held-out (test) pose: [q1 true, q2 true, q1 predicted, q2 predicted], degrees
    test_poses: list[list[float]] = Field(default_factory=list)
    notes: list[str] = Field(default_factory=list)
    calibration_id: str | None = None


class TrainRecord(TrainDetail):
    """What storage keeps of a training: its detail and, once trained, the model (the file
    GET /api/trainings/{id}/model downloads; null before)."""

    model: NetworkModel | None = None


class TrainingJob(WorkerJob):
    """A training: its own thread (`start_training`), not a worker pool's, since each
    runs for minutes and the route bounds how many run at once."""

    kind = "train"

    def __init__(self, run_id: str, options: TrainOptions) -> None:
        super().__init__(new_id("train"), run_id)
        self.options = options
        self.epoch = 0
        self.train_loss: float | None = None
        self.validation_loss: float | None = None
        self.history: list[tuple[int, float, float]] = []
        self.model: NetworkModel | None = None
        self.test_poses: list[list[float]] = []
        self.notes: list[str] = []  # warnings, and what was done for it
        self.calibration_id: str | None = None  # the calibration it trained with, if any
        self._stored_epochs = 0  # history[:n] is in storage as documents

    @property
    def progress(self) -> Progress:
        return Progress(done=self.epoch, total=self.options.max_epochs)

    def detail(self) -> TrainDetail:
        metrics = self.model.model_dump().get("metrics") if self.model is not None else None
        return TrainDetail(
            id=self.id,
            status=self.state,
            state=self.state,
            run_id=self.run_id or "",
            arch=self.options.arch,
            inputs=self.options.inputs,
            epoch=self.epoch,
            max_epochs=self.options.max_epochs,
            train_loss=self.train_loss,
            validation_loss=self.validation_loss,
            history=self.history,
            error=self.error,
            metrics=metrics,
            test_poses=self.test_poses,
            notes=self.notes,
            calibration_id=self.calibration_id,
        )

    def record(self) -> TrainRecord:
        """What storage keeps: the job and, once trained, the model itself."""
        return TrainRecord(**dict(self.detail()), model=self.model)


def test_pose_predictions(
    model: NetworkModel, data: SweepData, rig: RigConfig, seed: int
) -> list[list[float]]:
    """Mean true and predicted angles over each held-out test pose (the seed's Figure 11)."""
    static = static_rows(data)
    test = split_by_pose(static, seed).test
    q_pred = predict_angles(model, static.select(test), rig)
    q_true, poses = static.q_deg[test], static.pose[test]
    out: list[list[float]] = []
    for pose in np.unique(poses):
        here = poses == pose
        out.append([*np.median(q_true[here], axis=0), *np.median(q_pred[here], axis=0)])
    return out


def start_training(
    job: TrainingJob,
    data: SweepData,
    rig: RigConfig,
    cal: Calibration | None,
    jobs: JobRegistry,
    device: str | None = None,
) -> threading.Thread:
    """Run the job in its own thread: progress documents, stored as it goes."""
    last_sent = 0.0

    def save() -> None:
        new = job.history[job._stored_epochs :]  # every epoch is a document of the job
        jobs.storage.add_job_documents(
            job.id,
            [
                {"kind": "epoch", "epoch": e, "train_loss": t, "validation_loss": v}
                for e, t, v in new
            ],
        )
        job._stored_epochs += len(new)
        jobs.save(job)

    def progress(epoch: int, train_loss: float, val_loss: float) -> bool:
        nonlocal last_sent
        job.epoch, job.train_loss, job.validation_loss = epoch, train_loss, val_loss
        job.history.append((epoch, train_loss, val_loss))
        now = time.monotonic()
        if now - last_sent >= PROGRESS_EVERY_S:
            last_sent = now
            save()
            jobs.publish(
                {
                    "kind": "train",
                    "job_id": job.id,
                    "run_id": job.run_id,
                    "epoch": epoch,
                    "train_loss": train_loss,
                    "validation_loss": val_loss,
                }
            )
        return not job.cancel_requested

    def work() -> None:
        nonlocal cal
        job.state = JobStatus.RUNNING
        jobs.save(job)
        try:
            if cal is None and needs_calibration(job.options.arch, job.options.inputs):
                cal = default_calibration(data, rig, device)
                job.calibration_id = jobs.storage.add_calibration(
                    job.run_id or "", "full", cal.to_json()
                )
                job.notes.append(
                    f"no calibration chosen: fitted one with the full method from the run "
                    f"({job.calibration_id})"
                )
                jobs.save(job)
            job.model = train(data, rig, job.options, cal, progress)
            job.test_poses = test_pose_predictions(job.model, data, rig, job.options.seed)
            job.state = JobStatus.COMPLETED
        except TrainingCancelled:
            job.state = JobStatus.CANCELLED
        except Exception as exc:  # the job reports it; the server goes on
            job.state, job.error = JobStatus.FAILED, str(exc)
        save()
        jobs.finish(job)  # stored, its model too: the registry lets go of it
        jobs.publish(
            {
                "kind": "train_stop",
                "job_id": job.id,
                "run_id": job.run_id,
                "state": job.state.value,
                "error": job.error,
            }
        )

    thread = threading.Thread(target=work, name=f"train-{job.id}", daemon=True)
    thread.start()
    return thread
