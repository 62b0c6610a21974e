"""Sweeps as resources: start one, steer it (pause, resume, remounted, abort), its poses.

A sweep this server runs is answered live; one from an earlier connection or server from
storage, as it was last stored (and it cannot be steered: 409)."""

from __future__ import annotations

from fastapi import APIRouter, Request

from imulab.calibration.adaptive import adaptive_plan
from imulab.data.plans import Adaptive, SweepPlan, expand
from imulab.jobs import BusyError
from imulab.server.routes.common import app_state
from imulab.server.routes.plans import PlanRequest, plan_of
from imulab.service.session import SweepDetail, SweepJob
from imulab.storage import JobRecord, NotFound

router = APIRouter(prefix="/api")
LISTED_SWEEPS = 20


def _stored(request: Request, job_id: str) -> JobRecord:
    try:
        stored = app_state(request).storage.job(job_id)
    except NotFound:
        raise NotFound(f"no sweep {job_id!r}") from None
    if stored.kind != "sweep":
        raise NotFound(f"no sweep {job_id!r} ({job_id} is a {stored.kind} job)")
    return stored


def _live(request: Request, job_id: str) -> SweepJob:
    """A sweep this server runs now; one that has ended cannot be steered."""
    job = app_state(request).jobs.live(job_id)
    if isinstance(job, SweepJob):
        return job
    stored = _stored(request, job_id)
    raise BusyError(f"sweep {job_id} has ended ({stored.status}): nothing to steer")


def _detail(request: Request, job_id: str) -> SweepDetail:
    job = app_state(request).jobs.live(job_id)
    if isinstance(job, SweepJob):
        return job.detail()
    stored = _stored(request, job_id)
    return SweepDetail.model_validate(
        {"run_id": job_id, **stored.detail, "id": job_id, "status": stored.status}
    )


class SweepRequest(PlanRequest):
    """A plan to run; or, with `adaptive`, an adaptive sweep (its first spread planned here)
    on `mounts` mounts (default 2)."""

    adaptive: Adaptive | None = None


@router.post("/sweeps", status_code=201)
def start_sweep(body: SweepRequest, request: Request) -> SweepDetail:
    state = app_state(request)
    session = state.require_session()
    if body.adaptive is not None:
        a = body.adaptive
        plan = adaptive_plan(state.rig_config, a.budget_s, a.target_deg, body.mounts or 2)
    else:
        plan = plan_of(body.plan, body.mounts)
    job = session.start_sweep(plan)
    return job.detail()


@router.get("/sweeps")
def list_sweeps(request: Request) -> list[SweepDetail]:
    """This rig's latest sweeps, oldest first (the last one is the newest)."""
    state = app_state(request)
    stored = state.storage.jobs(kind="sweep", rig=state.rig_name)[:LISTED_SWEEPS]
    return [_detail(request, j.id) for j in reversed(stored)]


@router.get("/sweeps/{job_id}")
def get_sweep(job_id: str, request: Request) -> SweepDetail:
    """The sweep's state; after a reconnect or a restart, as it was last stored."""
    return _detail(request, job_id)


@router.get("/sweeps/{job_id}/poses")
def sweep_poses(job_id: str, request: Request) -> list[tuple[int, int, float, float]]:
    """The sweep's poses in visiting order: [index, mount, q1_deg, q2_deg]."""
    detail = _detail(request, job_id)
    if not detail.plan:
        raise NotFound(f"sweep {job_id} was stored without its plan")
    if detail.adaptive is not None:  # re-planned as it went: what it visits now
        return [(i, m, q1, q2) for i, m, q1, q2 in detail.adaptive.planned]
    plan = SweepPlan.model_validate(detail.plan)
    return [(p.index, p.mount, p.q1_deg, p.q2_deg) for p in expand(plan)]


@router.post("/sweeps/{job_id}/pause")
def pause_sweep(job_id: str, request: Request) -> SweepDetail:
    job = _live(request, job_id)
    job.control.pause()
    return job.detail()


@router.post("/sweeps/{job_id}/resume")
def resume_sweep(job_id: str, request: Request) -> SweepDetail:
    job = _live(request, job_id)
    job.control.resume()
    return job.detail()


@router.post("/sweeps/{job_id}/remounted")
def confirm_remount(job_id: str, request: Request) -> SweepDetail:
    job = _live(request, job_id)
    remount = job.remount  # read once: the device thread clears it
    if remount is None:
        raise NotFound(f"sweep {job_id} is not waiting for a remount")
    job.control.confirm_remount(remount.mount)
    return job.detail()


@router.delete("/sweeps/{job_id}")
@router.post("/sweeps/{job_id}/abort")
def abort_sweep(job_id: str, request: Request) -> SweepDetail:
    job = _live(request, job_id)
    job.control.abort()
    return job.detail()
