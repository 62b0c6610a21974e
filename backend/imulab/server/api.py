"""REST routes: plans, sweeps (as resources), runs, fits and calibrations."""

from __future__ import annotations

import io
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import Response
from pydantic import BaseModel, ConfigDict, Field

from imulab.acquisition.plans import PRESETS, SweepPlan, expand, resolve_plan
from imulab.acquisition.storage import NotFound, new_id
from imulab.acquisition.sweep_csv import parse_sweep_csv, write_rows
from imulab.calibration.contract import Calibration, parse_calibration
from imulab.calibration.fit import DEFAULT_METHOD, METHODS, fit, source_entry
from imulab.calibration.plan_check import check_plan
from imulab.interop.calibration_exports import c_header, imucal_json
from imulab.rig.config import RigConfig
from imulab.server.errors import BadUpload, UploadTooLarge
from imulab.server.live_fusion import LiveFusion
from imulab.server.session import BusyError, SweepJob
from imulab.server.state import AppState

router = APIRouter(prefix="/api")


class Body(BaseModel):
    """A request body: NaN and infinity are refused (422), as JSON itself would have them."""

    model_config = ConfigDict(allow_inf_nan=False)


def app_state(request: Request) -> AppState:
    state: AppState = request.app.state.imulab
    return state


class SweepRequest(Body):
    plan: str | SweepPlan = "quick"
    mounts: Annotated[int, Field(ge=1, le=16)] | None = None


class FitRequest(Body):
    method: Annotated[str, Field(max_length=32)] = DEFAULT_METHOD


@router.get("/health")
def health() -> dict[str, str]:
    return {"status": "ok"}


@router.get("/viz")
def viz(request: Request) -> dict[str, Any]:
    scene = app_state(request).scene
    # The page is relayed under the app (path), so a remote browser gets it behind the token.
    if scene is None:
        return {"port": None, "path": None}
    return {"port": scene.port, "path": "/viser/"}


@router.get("/plans")
def plans() -> dict[str, Any]:
    return {
        name: {**p.model_dump(), "poses": p.poses_per_mount() * p.mounts}
        for name, p in PRESETS.items()
    }


class PlanCheckRequest(Body):
    plan: str | SweepPlan = "quick"
    mounts: Annotated[int, Field(ge=1, le=16)] | None = None


def plan_of(plan: str | SweepPlan, mounts: int | None) -> SweepPlan:
    if isinstance(plan, str):
        return resolve_plan_preset(plan, mounts)
    return plan if mounts is None else plan.model_copy(update={"mounts": mounts})


@router.post("/plans/check")
def plan_check(body: PlanCheckRequest, request: Request) -> dict[str, Any]:
    """Predicted uncertainty per parameter, observability warnings and duration of a plan."""
    plan = plan_of(body.plan, body.mounts)
    plan.check_against(app_state(request).rig_config)
    return check_plan(plan, app_state(request).rig_config)


# --- sweeps --------------------------------------------------------------------------------
def _job(request: Request, job_id: str) -> SweepJob:
    """A sweep the connected rig is running or ran; one from an earlier connection or server
    has ended and cannot be steered (409), an unknown one is 404."""
    session = app_state(request).session
    if session is not None and job_id in session.jobs:
        return session.jobs[job_id]
    stored = _stored_sweep(request, job_id)
    raise BusyError(f"sweep {job_id} has ended ({stored['status']}): nothing to steer")


def _stored_sweep(request: Request, job_id: str) -> dict[str, Any]:
    try:
        stored = app_state(request).storage.job(job_id)
    except NotFound:
        raise NotFound(f"no sweep {job_id!r}") from None
    if stored["kind"] != "sweep":
        raise NotFound(f"no sweep {job_id!r} ({job_id} is a {stored['kind']} job)")
    return stored


@router.post("/sweeps", status_code=201)
def start_sweep(body: SweepRequest, request: Request) -> dict[str, Any]:
    session = app_state(request).require_session()
    return session.start_sweep(plan_of(body.plan, body.mounts)).as_dict()


def resolve_plan_preset(name: str, mounts: int | None) -> SweepPlan:
    """Presets only: the API never opens a plan file by a path the client names."""
    if name not in PRESETS:
        raise NotFound(f"no plan preset {name!r}; presets: {', '.join(PRESETS)}")
    return resolve_plan(name, mounts)


@router.get("/sweeps")
def list_sweeps(request: Request) -> list[dict[str, Any]]:
    session = app_state(request).session
    return [j.as_dict() for j in session.jobs.values()] if session is not None else []


@router.get("/sweeps/{job_id}")
def get_sweep(job_id: str, request: Request) -> dict[str, Any]:
    """The sweep's state; after a reconnect or a restart, as it was last stored."""
    session = app_state(request).session
    if session is not None and job_id in session.jobs:
        return session.jobs[job_id].as_dict()
    stored = _stored_sweep(request, job_id)
    return {**stored["detail"], "status": stored["status"]}


@router.get("/sweeps/{job_id}/poses")
def sweep_poses(job_id: str, request: Request) -> list[list[float]]:
    """The sweep's poses in visiting order: [index, mount, q1_deg, q2_deg]."""
    session = app_state(request).session
    if session is not None and job_id in session.jobs:
        plan = session.jobs[job_id].plan
    else:
        plan = SweepPlan.model_validate(_stored_sweep(request, job_id)["detail"]["plan"])
    return [[p.index, p.mount, p.q1_deg, p.q2_deg] for p in expand(plan)]


@router.post("/sweeps/{job_id}/pause")
def pause_sweep(job_id: str, request: Request) -> dict[str, Any]:
    job = _job(request, job_id)
    job.control.pause()
    return job.as_dict()


@router.post("/sweeps/{job_id}/resume")
def resume_sweep(job_id: str, request: Request) -> dict[str, Any]:
    job = _job(request, job_id)
    job.control.resume()
    return job.as_dict()


@router.post("/sweeps/{job_id}/remounted")
def confirm_remount(job_id: str, request: Request) -> dict[str, Any]:
    job = _job(request, job_id)
    if job.remount is None:
        raise NotFound(f"sweep {job_id} is not waiting for a remount")
    job.control.confirm_remount(int(job.remount["mount"]))
    return job.as_dict()


@router.delete("/sweeps/{job_id}")
@router.post("/sweeps/{job_id}/abort")
def abort_sweep(job_id: str, request: Request) -> dict[str, Any]:
    job = _job(request, job_id)
    job.control.abort()
    return job.as_dict()


# --- runs and fits -------------------------------------------------------------------------
@router.get("/runs")
def list_runs(request: Request) -> list[dict[str, Any]]:
    return [r.as_dict() for r in app_state(request).storage.runs()]


@router.get("/runs/{run_id}")
def get_run(run_id: str, request: Request) -> dict[str, Any]:
    storage = app_state(request).storage
    return {**storage.run(run_id).as_dict(), "calibrations": storage.calibrations(run_id)}


@router.get("/runs/{run_id}/documents")
def run_documents(run_id: str, request: Request) -> list[dict[str, Any]]:
    return app_state(request).storage.documents(run_id)


@router.get("/runs/{run_id}/truth")
def run_truth(run_id: str, request: Request) -> dict[str, Any]:
    truth = app_state(request).storage.truth(run_id)
    if truth is None:
        raise NotFound(f"run {run_id} was not simulated: it has no ground truth")
    return truth


def run_csv_text(request: Request, run_id: str) -> str:
    buffer = io.StringIO()
    write_rows(buffer, app_state(request).storage.rows(run_id))
    return buffer.getvalue()


def attachment(content: str, media_type: str, filename: str) -> Response:
    """A download: the browser saves `content` as `filename`."""
    return Response(
        content,
        media_type=media_type,
        headers={"Content-Disposition": f'attachment; filename="{filename}"'},
    )


@router.get("/runs/{run_id}/csv")
def run_csv(run_id: str, request: Request) -> Response:
    return attachment(run_csv_text(request, run_id), "text/csv", f"{run_id}.csv")


@router.post("/runs/{run_id}/fit", status_code=201)
def fit_run(run_id: str, body: FitRequest, request: Request) -> dict[str, Any]:
    """Fit a stored run; the fit is recorded as a job (completed, or failed with the reason)."""
    storage = app_state(request).storage
    record = storage.run(run_id)
    job_id = new_id("fit")
    detail: dict[str, Any] = {"id": job_id, "kind": "fit", "run_id": run_id, "method": body.method}
    storage.save_job(job_id, "fit", run_id, "running", detail)
    try:
        text = run_csv_text(request, run_id)
        data = parse_sweep_csv(text, f"run {run_id}")
        cal = fit(
            [data],
            body.method,
            [source_entry(f"run {record.id}", text.encode())],
            rig=app_state(request).rig_config,
            device=record.rig.get("device_id"),
        )
        cal_id = storage.add_calibration(run_id, body.method, cal.to_json())
    except Exception as exc:
        storage.save_job(job_id, "fit", run_id, "failed", {**detail, "error": str(exc)})
        raise
    storage.save_job(job_id, "fit", run_id, "completed", {**detail, "calibration_id": cal_id})
    return {
        "id": cal_id,
        "job_id": job_id,
        "run_id": run_id,
        "method": body.method,
        "calibration": cal.model_dump(mode="json", exclude_none=True),
    }


async def read_limited(request: Request, limit: int) -> bytes:
    """The request body, counted as it streams: refused (413) once it passes `limit` bytes,
    before the rest is read, and at once when its declared length is over."""
    declared = request.headers.get("content-length", "")
    if declared.isdigit() and int(declared) > limit:
        raise UploadTooLarge(f"upload of {int(declared)} bytes exceeds the {limit}-byte limit")
    chunks: list[bytes] = []
    size = 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > limit:
            raise UploadTooLarge(f"upload exceeds the {limit}-byte limit")
        chunks.append(chunk)
    return b"".join(chunks)


def fit_csv_upload(body: bytes, method: str, rig: RigConfig) -> Calibration:
    """Parse and fit an uploaded sweep CSV (run off the event loop: it takes seconds)."""
    try:
        text = body.decode()
    except UnicodeDecodeError:
        raise BadUpload("the upload is not UTF-8 text (a sweep CSV)") from None
    data = parse_sweep_csv(text, "uploaded CSV")
    return fit([data], method, [source_entry("upload", body)], rig=rig)


@router.post("/fits", status_code=200)
async def fit_upload(
    request: Request, method: Annotated[str, Query(max_length=32)] = DEFAULT_METHOD
) -> dict[str, Any]:
    """Fit an uploaded sweep CSV (the request body); nothing is stored."""
    state = app_state(request)
    body = await read_limited(request, state.settings.max_upload_bytes)
    # Parsing and fitting in a worker thread: the server keeps answering, the stream flows.
    cal = await run_in_threadpool(fit_csv_upload, body, method, state.rig_config)
    return {"method": method, "calibration": cal.model_dump(mode="json", exclude_none=True)}


@router.get("/methods")
def methods() -> list[str]:
    return list(METHODS)


@router.get("/calibrations")
def list_calibrations(request: Request, run_id: str | None = None) -> list[dict[str, Any]]:
    return app_state(request).storage.calibrations(run_id)


@router.get("/calibrations/active")
def active_calibration(request: Request) -> dict[str, Any]:
    active = app_state(request).active_calibration
    return {"id": active[0] if active else None}


@router.delete("/calibrations/active")
def deactivate_calibration(request: Request) -> dict[str, Any]:
    state = app_state(request)
    state.active_calibration = None
    if state.session is not None:
        state.session.fusion = None
    return {"id": None}


@router.post("/calibrations/{cal_id}/activate")
def activate_calibration(cal_id: str, request: Request) -> dict[str, Any]:
    """Make the live stream carry calibrated values with this calibration."""
    state = app_state(request)
    cal = parse_calibration(state.storage.calibration_json(cal_id))
    state.active_calibration = (cal_id, cal)
    if state.session is not None:
        state.session.fusion = LiveFusion(cal_id, cal, state.rig_config)
    return {"id": cal_id}


@router.get("/calibrations/{cal_id}/export")
def export_calibration(
    cal_id: str, request: Request, format: Literal["c-header", "imucal"]
) -> Response:
    """The calibration as a C header for firmware, or as imucal's JSON."""
    cal = parse_calibration(app_state(request).storage.calibration_json(cal_id), cal_id)
    if format == "c-header":
        return attachment(c_header(cal), "text/x-c", f"{cal_id}.h")
    return attachment(imucal_json(cal), "application/json", f"{cal_id}.imucal.json")


@router.get("/calibrations/{cal_id}")
def get_calibration(cal_id: str, request: Request) -> Response:
    text = app_state(request).storage.calibration_json(cal_id)
    return attachment(text, "application/json", f"{cal_id}.json")
