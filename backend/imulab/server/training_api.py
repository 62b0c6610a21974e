"""REST routes for training networks on stored runs, as jobs."""

from __future__ import annotations

import json
from typing import Annotated, Any, Literal

import numpy as np
from fastapi import APIRouter, Request
from fastapi.responses import Response
from pydantic import Field

from imulab.acquisition.storage import NotFound
from imulab.acquisition.sweep_csv import parse_sweep_csv
from imulab.calibration.contract import parse_calibration
from imulab.learning.advice import advise
from imulab.learning.dataset import split_by_pose, static_rows
from imulab.learning.train import TrainOptions
from imulab.server.api import Body, app_state, attachment, run_csv_text
from imulab.server.session import BusyError
from imulab.server.training import TrainingJob, start_training

router = APIRouter(prefix="/api")
MAX_CONCURRENT_TRAININGS = 2  # each holds a core and its sweep in memory


class TrainRequest(Body):
    arch: Literal["seed", "sincos", "hybrid", "sklearn"] = "hybrid"
    inputs: Literal["raw", "calibrated"] = "calibrated"
    calibration_id: Annotated[str | None, Field(max_length=64)] = None
    seed: Annotated[int, Field(ge=0, lt=2**32)] = 0
    max_epochs: Annotated[int, Field(ge=1, le=100000)] = 2000


def _training(request: Request, job_id: str) -> TrainingJob:
    """A training this server is running; one that has ended is a 409, an unknown one 404."""
    try:
        return app_state(request).trainings[job_id]
    except KeyError:
        stored = _stored_training(request, job_id)
        raise BusyError(f"training {job_id} has already ended ({stored['status']})") from None


@router.get("/runs/{run_id}/train/advice")
def train_advice(
    run_id: str,
    request: Request,
    arch: Literal["seed", "sincos", "hybrid", "sklearn"] = "hybrid",
    inputs: Literal["raw", "calibrated"] = "calibrated",
) -> dict[str, Any]:
    """Before training: the run's poses against what the route needs, and whether a
    calibration will be fitted for it (none chosen and the route needs one)."""
    record = app_state(request).storage.run(run_id)
    return advise(arch, inputs, record.poses_done).as_dict()


@router.post("/runs/{run_id}/train", status_code=201)
def start_train(run_id: str, body: TrainRequest, request: Request) -> dict[str, Any]:
    """Train a network on a stored run; progress arrives on /ws/documents. A route that
    needs a calibration, given none, fits one with the full method from the run (stored
    with the run's calibrations) and says so in the job's `notes`."""
    state = app_state(request)
    if len(state.trainings) >= MAX_CONCURRENT_TRAININGS:
        raise BusyError(
            f"{len(state.trainings)} trainings are running; wait for one to end or cancel one"
        )
    data = parse_sweep_csv(run_csv_text(request, run_id), f"run {run_id}")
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
    state.trainings[job.id] = job
    start_training(
        job,
        data,
        state.rig_config,
        cal,
        state.documents,
        state.storage,
        finished=lambda done: state.trainings.pop(done.id, None),  # stored: its model too
        device=state.storage.run(run_id).rig.get("device_id"),
    )
    return job.as_dict()


def _stored_training(request: Request, job_id: str) -> dict[str, Any]:
    """A training this server process ran, or one stored by an earlier one."""
    job = app_state(request).trainings.get(job_id)
    if job is not None:
        return job.record()
    stored = app_state(request).storage.job(job_id)
    if stored["kind"] != "train":
        raise NotFound(f"no training job {job_id!r}")
    detail: dict[str, Any] = stored["detail"]
    return {**detail, "status": stored["status"], "state": stored["status"]}


@router.get("/trainings")
def list_trainings(request: Request, run_id: str | None = None) -> list[dict[str, Any]]:
    """Training jobs, newest first (without their models)."""
    stored = app_state(request).storage.jobs(kind="train", run_id=run_id)
    return [
        {k: v for k, v in _stored_training(request, j["id"]).items() if k != "model"}
        for j in stored
    ]


@router.get("/trainings/{job_id}")
def get_training(job_id: str, request: Request) -> dict[str, Any]:
    return {k: v for k, v in _stored_training(request, job_id).items() if k != "model"}


@router.delete("/trainings/{job_id}")
def cancel_training(job_id: str, request: Request) -> dict[str, Any]:
    job = _training(request, job_id)
    job.cancel.set()
    return job.as_dict()


@router.get("/trainings/{job_id}/model")
def training_model(job_id: str, request: Request) -> Response:
    job = _stored_training(request, job_id)
    if job.get("model") is None:
        raise NotFound(f"training {job_id} has no model ({job['state']})")
    return attachment(json.dumps(job["model"]), "application/json", f"{job_id}.json")
