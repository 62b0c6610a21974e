"""Stored runs of every rig: list (by rig, by device), one run, its documents, its truth, its
samples as the sweep CSV, and fitting it (a fit job)."""

from __future__ import annotations

import asyncio
import io
from typing import Annotated, Any

from fastapi import APIRouter, Query, Request
from fastapi.responses import JSONResponse, Response
from pydantic import Field

from imulab.calibration.contract import parse_calibration
from imulab.calibration.ground_truth import GroundTruth
from imulab.calibration.method_names import DEFAULT_METHOD
from imulab.data.mountings import MountPolicy
from imulab.data.sweep_csv import write_rows
from imulab.interop.kalibr import imu_yaml
from imulab.jobs import JobView
from imulab.noise.capture import NoiseReport
from imulab.server.noise_jobs import NoiseDetail, report_view
from imulab.server.responses import (
    CalibrationRow,
    FitResult,
    NoiseReportView,
    RunDetail,
    RunView,
)
from imulab.server.routes.common import Body, app_state, attachment
from imulab.storage import NotFound

router = APIRouter(prefix="/api")
Filter = Annotated[str | None, Query(max_length=200)]


class FitRequest(Body):
    method: Annotated[str, Field(max_length=32)] = DEFAULT_METHOD
    with_runs: Annotated[list[Annotated[str, Field(max_length=64)]], Field(max_length=20)] = Field(
        default_factory=list,
        description="further runs of the same IMU, fitted jointly with this one",
    )
    mounts: MountPolicy = Field(
        "auto",
        description="several runs: auto joins the mounts recorded on one mounting of the "
        "IMU (not remounted in between), same joins each mount across them, new keeps "
        "every run's mounts apart",
    )
    wait: bool = Field(
        True,
        description="answer with the calibration once fitted; false: at once, with the job "
        "(202), whose end arrives on /ws/documents",
    )


@router.get("/runs")
def list_runs(request: Request, rig: Filter = None, device: Filter = None) -> list[RunView]:
    """Runs of every rig sharing the database, newest first; `rig` or `device` filter them."""
    return [
        RunView.model_validate(r, from_attributes=True)
        for r in app_state(request).storage.runs(rig, device)
    ]


@router.get("/runs/{run_id}")
def get_run(run_id: str, request: Request) -> RunDetail:
    storage = app_state(request).storage
    calibrations = [
        CalibrationRow.model_validate(c, from_attributes=True) for c in storage.calibrations(run_id)
    ]
    return RunDetail(**storage.run(run_id).model_dump(), calibrations=calibrations)


@router.get("/runs/{run_id}/documents")
def run_documents(run_id: str, request: Request) -> list[dict[str, Any]]:
    """The run's documents in order: start, pose (without rows), remount, fault, stop."""
    return app_state(request).storage.documents(run_id)


@router.get("/runs/{run_id}/truth", response_model_exclude_none=True)
def run_truth(run_id: str, request: Request) -> GroundTruth:
    """The simulator's true parameters of a simulated run."""
    truth = app_state(request).storage.truth(run_id)
    if truth is None:
        raise NotFound(f"run {run_id} was not simulated: it has no ground truth")
    return truth


@router.get("/runs/{run_id}/csv", response_class=Response)
def run_csv(run_id: str, request: Request) -> Response:
    """The run as the sweep CSV (contract 1)."""
    buffer = io.StringIO()
    storage = app_state(request).storage
    write_rows(buffer, storage.rows(run_id), mountings=storage.mountings(run_id) or None)
    return attachment(buffer.getvalue(), "text/csv", f"{run_id}.csv")


@router.post(
    "/runs/{run_id}/fit",
    status_code=201,
    responses={202: {"model": JobView}},
    response_model_exclude_none=True,
)
async def fit_run(run_id: str, body: FitRequest, request: Request) -> FitResult:
    """Fit a stored run, as a job off the request thread, with the rig config the run was
    recorded with. By default the answer waits for the calibration (201); with
    `wait: false` it is the job at once (202)."""
    state = app_state(request)
    job, future = state.fitter.submit(run_id, body.method, body.with_runs, body.mounts)
    if not body.wait:
        view = state.jobs.view(job.id)
        return JSONResponse(view.model_dump(mode="json"), status_code=202)  # type: ignore[return-value]
    cal_id = await asyncio.wrap_future(future)  # a FitError here is the route's 422
    cal = parse_calibration(state.storage.calibration_json(cal_id), cal_id)
    return FitResult(id=cal_id, job_id=job.id, run_id=run_id, method=body.method, calibration=cal)


async def _noise_of(run_id: str, request: Request) -> NoiseReport:
    """The run's noise report: kept from its last analysis, else analysed as a job that the
    request awaits holding no server thread (one noise worker; 409 past two queued)."""
    noise = app_state(request).noise
    kept = noise.kept(run_id)
    if kept is not None:
        return kept
    _, future = noise.submit(run_id)
    return await asyncio.wrap_future(future)  # a NoiseError here is the route's 422


@router.get("/runs/{run_id}/noise")
async def run_noise(run_id: str, request: Request) -> NoiseReportView:
    """A static hold's noise (imulab noise): per axis the fitted white noise, bias
    instability and random walk with σ, the Allan curves, and the datasheet's densities; a
    run that is not a static capture is a 422 saying why. Answered at once after an
    analysis of the run; else it is analysed as a noise job, which this request awaits (POST
    starts one and answers at once)."""
    return report_view(await _noise_of(run_id, request))


@router.post("/runs/{run_id}/noise", status_code=202, response_model_exclude_none=True)
def start_noise(run_id: str, request: Request) -> NoiseDetail:
    """Analyse a static hold's noise as a job, at once: GET /api/noise/{job_id} gives its
    phase and, once completed, `report` (or `error`: a run that is no static capture);
    DELETE /api/jobs/{id} cancels it. 409 while two analyses are queued or running."""
    job, _ = app_state(request).noise.submit(run_id)
    return job.detail()


@router.get("/noise/{job_id}", response_model_exclude_none=True)
def noise_job(job_id: str, request: Request) -> NoiseDetail:
    """A noise job: its status and phase, then its report or its error."""
    view = app_state(request).jobs.view(job_id)
    if view.kind != "noise":
        raise NotFound(f"job {job_id} is a {view.kind}, not a noise analysis")
    return NoiseDetail.model_validate(view.detail)


@router.get("/runs/{run_id}/noise/imu.yaml", response_class=Response)
async def run_noise_yaml(run_id: str, request: Request, rostopic: Filter = None) -> Response:
    """Kalibr's imu.yaml of a static hold."""
    text = imu_yaml(await _noise_of(run_id, request), rostopic or "/imu0")
    return attachment(text, "application/yaml", f"{run_id}-imu.yaml")
