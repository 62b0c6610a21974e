"""Jobs as one resource: sweeps, fits and trainings with a status, progress and history.

Statuses: queued, running, paused, completed, failed, cancelled. Storage keeps every job;
the ones this process is running are answered from memory, where they are freshest.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, Query, Request

from imulab.acquisition.storage import JOB_STATUSES, NotFound
from imulab.server.api import app_state
from imulab.server.session import BusyError

router = APIRouter(prefix="/api")
Kind = Literal["sweep", "fit", "train"]
Status = Literal["queued", "running", "paused", "completed", "failed", "cancelled"]
FINISHED = ("completed", "failed", "cancelled")
assert set(JOB_STATUSES) == set(Status.__args__)  # type: ignore[attr-defined]


def _live(request: Request, job_id: str) -> dict[str, Any] | None:
    state = app_state(request)
    session = state.session
    if session is not None and job_id in session.jobs:
        return session.jobs[job_id].as_dict()
    training = state.trainings.get(job_id)
    return training.as_dict() if training is not None else None


def _view(request: Request, stored: dict[str, Any]) -> dict[str, Any]:
    live = _live(request, stored["id"])
    if live is not None:
        detail, status = live, live.get("status", stored["status"])
    else:  # the record's status: a restart marks what it interrupted, the detail is as saved
        detail = {k: v for k, v in stored["detail"].items() if k != "model"}
        status = stored["status"]
    done, total = _progress(stored["kind"], detail)
    return {
        "id": stored["id"],
        "kind": stored["kind"],
        "run_id": stored["run_id"],
        "status": status,
        "created": stored["created"],
        "updated": stored["updated"],
        "progress": {"done": done, "total": total},
        "detail": detail,
    }


def _progress(kind: str, detail: dict[str, Any]) -> tuple[int, int]:
    if kind == "sweep":
        return int(detail.get("poses_done", 0)), int(detail.get("poses_total", 0))
    if kind == "train":
        return int(detail.get("epoch", 0)), int(detail.get("max_epochs", 0))
    return (1, 1) if detail.get("calibration_id") else (0, 1)


@router.get("/jobs")
def list_jobs(
    request: Request,
    kind: Kind | None = None,
    run_id: Annotated[str | None, Query(max_length=64)] = None,
    status: Status | None = None,
) -> list[dict[str, Any]]:
    """Every job, newest first; filter by kind, run or status."""
    jobs = [_view(request, j) for j in app_state(request).storage.jobs(kind, run_id)]
    return [j for j in jobs if status is None or j["status"] == status]


@router.get("/jobs/{job_id}")
def get_job(job_id: str, request: Request) -> dict[str, Any]:
    return _view(request, app_state(request).storage.job(job_id))


@router.delete("/jobs/{job_id}")
def cancel_job(job_id: str, request: Request) -> dict[str, Any]:
    """Cancel a queued, running or paused sweep or training."""
    state = app_state(request)
    stored = state.storage.job(job_id)
    view = _view(request, stored)
    if view["status"] in FINISHED:
        raise BusyError(f"job {job_id} has already ended ({view['status']}); nothing to cancel")
    session = state.session
    if session is not None and job_id in session.jobs:
        session.jobs[job_id].control.abort()
    elif job_id in state.trainings:
        state.trainings[job_id].cancel.set()
    else:
        raise NotFound(f"job {job_id} is not running in this server")
    return _view(request, stored)


@router.get("/jobs/{job_id}/documents")
def job_documents(job_id: str, request: Request) -> list[dict[str, Any]]:
    """A sweep's documents (start, pose, remount, fault, stop) or a training's epochs."""
    state = app_state(request)
    stored = state.storage.job(job_id)
    if stored["kind"] == "sweep":
        return state.storage.documents(stored["run_id"])
    if stored["kind"] == "train":
        history = _view(request, stored)["detail"].get("history", [])
        return [
            {"kind": "epoch", "epoch": e, "train_loss": t, "validation_loss": v}
            for e, t, v in history
        ]
    return []
