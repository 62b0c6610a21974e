"""Training networks on stored runs, as jobs: advice before, progress on /ws/documents,
cancel, and the trained model (from storage once the training has ended)."""

from __future__ import annotations

import json
from typing import Annotated, Any, Literal

import numpy as np
from fastapi import APIRouter, Query, Request
from fastapi.responses import Response
from pydantic import Field

from imulab.calibration.contract import parse_calibration
from imulab.jobs import BusyError, JobEnded
from imulab.learning.advice import advise
from imulab.learning.dataset import split_by_pose, static_rows
from imulab.learning.train import TrainOptions
from imulab.server.responses import TrainingAdviceView
from imulab.server.routes.common import Body, app_state, attachment, run_rig
from imulab.server.training import TrainDetail, TrainingJob, start_training
from imulab.storage import NotFound

router = APIRouter(prefix="/api")
MAX_CONCURRENT_TRAININGS = 2  # each holds a core and its sweep in memory
Arch = Literal["seed", "sincos", "hybrid", "sklearn"]
Inputs = Literal["raw", "calibrated"]


class TrainRequest(Body):
    arch: Arch = "hybrid"
    inputs: Inputs = "calibrated"
    calibration_id: Annotated[str | None, Field(max_length=64)] = None
    seed: Annotated[int, Field(ge=0, lt=2**32)] = 0
    max_epochs: Annotated[int, Field(ge=1, le=100000)] = 2000


def _stored_training(request: Request, job_id: str) -> dict[str, Any]:
    """A training this server is running (live), or one stored by any server."""
    jobs = app_state(request).jobs
    job = jobs.live(job_id)
    if isinstance(job, TrainingJob):
        return job.record().as_json()
    stored = jobs.storage.job(job_id)
    if stored.kind != "train":
        raise NotFound(f"no training job {job_id!r}")
    return {**stored.detail, "status": stored.status, "state": stored.status}


def _view(record: dict[str, Any]) -> TrainDetail:
    return TrainDetail.model_validate({k: v for k, v in record.items() if k != "model"})


@router.get("/runs/{run_id}/train/advice")
def train_advice(
    run_id: str, request: Request, arch: Arch = "hybrid", inputs: Inputs = "calibrated"
) -> TrainingAdviceView:
    """Before training: the run's poses against what the route needs, and whether a
    calibration will be fitted for it (none chosen and the route needs one)."""
    record = app_state(request).storage.run(run_id)
    return TrainingAdviceView.model_validate(advise(arch, inputs, record.poses_done).as_dict())


@router.post("/runs/{run_id}/train", status_code=201)
def start_train(run_id: str, body: TrainRequest, request: Request) -> TrainDetail:
    """Train a network on a stored run; progress arrives on /ws/documents. A route that
    needs a calibration, given none, fits one with the full method from the run (stored
    with the run's calibrations) and says so in the job's `notes`."""
    state = app_state(request)
    running = state.jobs.running("train")
    if len(running) >= MAX_CONCURRENT_TRAININGS:
        raise BusyError(f"{len(running)} trainings are running; wait for one to end or cancel one")
    data = state.storage.sweep_data(run_id)
    cal = None
    if body.calibration_id is not None:
        cal = parse_calibration(state.storage.calibration_json(body.calibration_id))
    options = TrainOptions(
        arch=body.arch, inputs=body.inputs, seed=body.seed, max_epochs=body.max_epochs
    )
    split_by_pose(static_rows(data), body.seed)  # refuse bad data now, not in the thread
    job = TrainingJob(run_id, options)
    advice = advise(body.arch, body.inputs, len(np.unique(data.pose[data.pose >= 0])))
    if advice.warning:
        job.notes.append(advice.warning)
    state.jobs.add(job)
    device = state.storage.run(run_id).rig.get("device_id")
    start_training(job, data, run_rig(state, run_id), cal, state.jobs, device)
    return job.detail()


@router.get("/trainings")
def list_trainings(
    request: Request, run_id: Annotated[str | None, Query(max_length=64)] = None
) -> list[TrainDetail]:
    """Training jobs of every rig, newest first (without their models)."""
    stored = app_state(request).storage.jobs(kind="train", run_id=run_id)
    return [_view(_stored_training(request, j.id)) for j in stored]


@router.get("/trainings/{job_id}")
def get_training(job_id: str, request: Request) -> TrainDetail:
    return _view(_stored_training(request, job_id))


@router.delete("/trainings/{job_id}")
def cancel_training(job_id: str, request: Request) -> TrainDetail:
    """Cancel a training this server runs; one that has ended is a 409."""
    try:
        app_state(request).jobs.cancel(job_id)
    except JobEnded as ended:
        raise BusyError(str(ended)) from None
    return _view(_stored_training(request, job_id))


@router.get("/trainings/{job_id}/model", response_class=Response)
def training_model(job_id: str, request: Request) -> Response:
    job = _stored_training(request, job_id)
    if job.get("model") is None:
        raise NotFound(f"training {job_id} has no model ({job['state']})")
    return attachment(json.dumps(job["model"]), "application/json", f"{job_id}.json")
