"""Training as a server job: a thread per job, progress on the document stream, cancel."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Any

from imulab.acquisition.storage import new_id
from imulab.acquisition.sweep_csv import SweepData
from imulab.calibration.contract import Calibration
from imulab.learning.model_file import NetworkModel
from imulab.learning.train import TrainingCancelled, TrainOptions, train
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
    cancel: threading.Event = field(default_factory=threading.Event)

    def as_dict(self) -> dict[str, Any]:
        metrics = self.model.model_dump().get("metrics") if self.model is not None else None
        return {
            "id": self.id,
            "run_id": self.run_id,
            "arch": self.options.arch,
            "inputs": self.options.inputs,
            "state": self.state,
            "epoch": self.epoch,
            "train_loss": self.train_loss,
            "validation_loss": self.validation_loss,
            "history": self.history,
            "error": self.error,
            "metrics": metrics,
        }


def start_training(
    job: TrainingJob,
    data: SweepData,
    rig: RigConfig,
    cal: Calibration | None,
    documents: Hub[dict[str, Any]],
) -> threading.Thread:
    """Run the job in its own thread, publishing progress documents as it goes."""
    last_sent = 0.0

    def progress(epoch: int, train_loss: float, val_loss: float) -> bool:
        nonlocal last_sent
        job.epoch, job.train_loss, job.validation_loss = epoch, train_loss, val_loss
        job.history.append((epoch, train_loss, val_loss))
        now = time.monotonic()
        if now - last_sent >= PROGRESS_EVERY_S:
            last_sent = now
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
        job.state = "running"
        try:
            job.model = train(data, rig, job.options, cal, progress)
            job.state = "completed"
        except TrainingCancelled:
            job.state = "cancelled"
        except Exception as exc:  # the job reports it; the server goes on
            job.state, job.error = "failed", str(exc)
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
