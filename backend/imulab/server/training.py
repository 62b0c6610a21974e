"""Training as a server job: a thread per job, progress on the document stream, cancel."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from imulab.acquisition.storage import Storage, new_id
from imulab.acquisition.sweep_csv import SweepData
from imulab.calibration.contract import Calibration
from imulab.learning.advice import needs_calibration
from imulab.learning.dataset import split_by_pose, static_rows
from imulab.learning.model_file import NetworkModel
from imulab.learning.train import (
    TrainingCancelled,
    TrainOptions,
    default_calibration,
    predict_angles,
    train,
)
from imulab.rig.config import RigConfig
from imulab.server.hubs import Hub

PROGRESS_EVERY_S = 0.2


@dataclass
class TrainingJob:
    run_id: str
    options: TrainOptions
    id: str = field(default_factory=lambda: new_id("train"))
    state: str = "queued"
    epoch: int = 0
    train_loss: float | None = None
    validation_loss: float | None = None
    history: list[tuple[int, float, float]] = field(default_factory=list)
    error: str | None = None
    model: NetworkModel | None = None
    # Per held-out (test) pose: [q1 true, q2 true, q1 predicted, q2 predicted], degrees.
    test_poses: list[list[float]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)  # warnings, and what was done for it
    calibration_id: str | None = None  # the calibration it trained with, if any
    cancel: threading.Event = field(default_factory=threading.Event)

    def as_dict(self) -> dict[str, Any]:
        metrics = self.model.model_dump().get("metrics") if self.model is not None else None
        return {
            "id": self.id,
            "kind": "train",
            "status": self.state,
            "run_id": self.run_id,
            "arch": self.options.arch,
            "inputs": self.options.inputs,
            "state": self.state,
            "epoch": self.epoch,
            "max_epochs": self.options.max_epochs,
            "train_loss": self.train_loss,
            "validation_loss": self.validation_loss,
            "history": self.history,
            "error": self.error,
            "metrics": metrics,
            "test_poses": self.test_poses,
            "notes": self.notes,
            "calibration_id": self.calibration_id,
        }

    def record(self) -> dict[str, Any]:
        """What storage keeps: the job and, once trained, the model itself."""
        model = self.model.model_dump() if self.model is not None else None
        return {**self.as_dict(), "model": model}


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
    documents: Hub[dict[str, Any]],
    storage: Storage,
    finished: Callable[[TrainingJob], object] = lambda job: None,
    device: str | None = None,
) -> threading.Thread:
    """Run the job in its own thread, publishing progress documents and storing the job;
    `finished` is called once it is stored for good (its model then lives in storage)."""
    last_sent = 0.0

    def save() -> None:
        storage.save_job(job.id, "train", job.run_id, job.state, job.record())

    def progress(epoch: int, train_loss: float, val_loss: float) -> bool:
        nonlocal last_sent
        job.epoch, job.train_loss, job.validation_loss = epoch, train_loss, val_loss
        job.history.append((epoch, train_loss, val_loss))
        now = time.monotonic()
        if now - last_sent >= PROGRESS_EVERY_S:
            last_sent = now
            save()
            documents.publish(
                {
                    "kind": "train",
                    "job_id": job.id,
                    "run_id": job.run_id,
                    "epoch": epoch,
                    "train_loss": train_loss,
                    "validation_loss": val_loss,
                }
            )
        return not job.cancel.is_set()

    def work() -> None:
        nonlocal cal
        job.state = "running"
        save()
        try:
            if cal is None and needs_calibration(job.options.arch, job.options.inputs):
                cal = default_calibration(data, rig, device)
                job.calibration_id = storage.add_calibration(job.run_id, "full", cal.to_json())
                job.notes.append(
                    f"no calibration chosen: fitted one with the full method from the run "
                    f"({job.calibration_id})"
                )
                save()
            job.model = train(data, rig, job.options, cal, progress)
            job.test_poses = test_pose_predictions(job.model, data, rig, job.options.seed)
            job.state = "completed"
        except TrainingCancelled:
            job.state = "cancelled"
        except Exception as exc:  # the job reports it; the server goes on
            job.state, job.error = "failed", str(exc)
        save()
        finished(job)
        documents.publish(
            {
                "kind": "train_stop",
                "job_id": job.id,
                "run_id": job.run_id,
                "state": job.state,
                "error": job.error,
            }
        )

    thread = threading.Thread(target=work, name=f"train-{job.id}", daemon=True)
    thread.start()
    return thread
