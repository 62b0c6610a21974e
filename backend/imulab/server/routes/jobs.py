"""Jobs as one resource: sweeps, fits and trainings, each with a status, progress, its
detail and documents; DELETE cancels one this server is running."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Query, Request

from imulab.jobs import JobKind, JobStatus, JobView
from imulab.server.routes.common import app_state

router = APIRouter(prefix="/api")


@router.get("/jobs")
def list_jobs(
    request: Request,
    kind: JobKind | None = None,
    run_id: Annotated[str | None, Query(max_length=64)] = None,
    status: JobStatus | None = None,
    rig: Annotated[str | None, Query(max_length=200)] = None,
) -> list[JobView]:
    """Every job of every rig, newest first; filter by kind, run, status or rig."""
    jobs = app_state(request).jobs.views(kind, run_id, rig)
    return [j for j in jobs if status is None or j.status == status]


@router.get("/jobs/{job_id}")
def get_job(job_id: str, request: Request) -> JobView:
    return app_state(request).jobs.view(job_id)


@router.delete("/jobs/{job_id}")
def cancel_job(job_id: str, request: Request) -> JobView:
    """Cancel a queued, running or paused job of this server."""
    return app_state(request).jobs.cancel(job_id)


@router.get("/jobs/{job_id}/documents")
def job_documents(job_id: str, request: Request) -> list[dict[str, Any]]:
    """What the job emitted, in order: a sweep's documents (start, pose, remount, fault,
    stop), a training's epochs, a fit's end."""
    return app_state(request).jobs.documents(job_id)
