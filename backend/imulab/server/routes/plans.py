"""Plans: the presets, a plan's check (predicted σ, what it leaves undetermined, duration)
and its preview (the poses, and the IMU at each in the 3D view)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Request
from pydantic import Field

from imulab.calibration.plan_check import assess_plan
from imulab.data.plans import (
    PRESETS,
    PlanError,
    PlannedPose,
    SweepPlan,
    expand,
    resolve_plan,
)
from imulab.server.planning import OptimizeDetail
from imulab.server.responses import (
    OptimizedPlan,
    PlanCheck,
    PlanPreview,
    PresetPlan,
    PreviewCleared,
)
from imulab.server.routes.common import Body, app_state
from imulab.storage import NotFound

router = APIRouter(prefix="/api")
PREVIEW_POSES_MAX = 5000


class PlanRequest(Body):
    plan: str | SweepPlan = "quick"
    mounts: Annotated[int, Field(ge=1, le=16)] | None = None


def plan_of(plan: str | SweepPlan, mounts: int | None) -> SweepPlan:
    """A preset by name, or the plan given; `mounts` overrides its count."""
    if isinstance(plan, str):
        if plan not in PRESETS:  # the API never opens a plan file by a path a client names
            raise NotFound(f"no plan preset {plan!r}; presets: {', '.join(PRESETS)}")
        return resolve_plan(plan, mounts)
    if mounts is None or mounts == plan.mounts:
        return plan
    if plan.explicit:
        raise PlanError(
            f"plan {plan.name!r} lists its poses on {plan.mounts} mount(s): its mounts are its "
            f"poses', not {mounts}"
        )
    return plan.model_copy(update={"mounts": mounts})


def bounded(plan: SweepPlan) -> list[PlannedPose]:
    """The plan's poses, refused past what a request checks in seconds (the command line's
    `imulab plan check` has no such bound)."""
    poses = expand(plan)
    if len(poses) > PREVIEW_POSES_MAX:
        raise PlanError(
            f"{len(poses)} poses: more than the {PREVIEW_POSES_MAX} the console checks and "
            "previews (imulab plan check takes any plan)"
        )
    return poses


@router.get("/plans")
def plans() -> dict[str, PresetPlan]:
    return {
        name: PresetPlan(**p.model_dump(exclude={"poses"}), poses=p.total_poses())
        for name, p in PRESETS.items()
    }


@router.post("/plans/check")
def plan_check(body: PlanRequest, request: Request) -> PlanCheck:
    """Predicted uncertainty per parameter, observability warnings and duration of a plan."""
    rig = app_state(request).rig_config
    plan = plan_of(body.plan, body.mounts)
    plan.check_against(rig)
    bounded(plan)
    return PlanCheck.of(assess_plan(plan, rig))


@router.post("/plans/preview")
def plan_preview(body: PlanRequest, request: Request) -> PlanPreview:
    """The plan's poses in order, its check (duration, σ, warnings), and the 3D preview."""
    state = app_state(request)
    plan = plan_of(body.plan, body.mounts)
    plan.check_against(state.rig_config)
    poses = bounded(plan)
    if state.scene is not None:
        state.scene.show_plan(
            state.rig_config, [(p.mount, p.q1_deg, p.q2_deg) for p in poses if p.mount == 0]
        )
    return PlanPreview(
        plan=plan,
        poses=[(p.mount, p.q1_deg, p.q2_deg) for p in poses],
        check=PlanCheck.of(assess_plan(plan, state.rig_config)),
    )


class OptimizeRequest(Body):
    """Either the rig time to spend or the accuracy to reach."""

    budget_s: Annotated[float, Field(gt=0, le=48 * 3600)] | None = None
    target_deg: Annotated[float, Field(gt=0, lt=90)] | None = None
    mounts: Annotated[int, Field(ge=1, le=16)] = 2


@router.post("/plans/optimize", status_code=202, response_model_exclude_none=True)
def plan_optimize(body: OptimizeRequest, request: Request) -> OptimizeDetail:
    """Start a search, as a job, for the poses, order and samples per pose with the lowest
    predicted held-out orientation error within `budget_s` of rig time (or the shortest plan
    reaching `target_deg`). The answer is the job, at once: GET /api/plans/optimize/{id}
    gives its progress and, once completed, `result` (the plan, its poses and check beside
    the seed grid's), or `error` (a budget too short names the shortest that would do);
    DELETE /api/jobs/{id} cancels it. 422 for a request no search can answer, 409 while two
    optimizations are already queued or running."""
    state = app_state(request)
    rig = state.rig_config
    if (body.budget_s is None) == (body.target_deg is None):
        raise PlanError("give a rig-time budget or a target orientation error (one of them)")
    if body.mounts > len(rig.mounts):
        raise PlanError(f"rig {rig.name!r} defines {len(rig.mounts)} mount(s), not {body.mounts}")
    scene = state.scene

    def show(result: OptimizedPlan) -> None:
        if scene is not None:
            scene.show_plan(rig, [p for p in result.poses if p[0] == 0])

    job, _ = state.planner.submit(rig, body.budget_s, body.target_deg, body.mounts, show)
    return job.detail()


@router.get("/plans/optimize/{job_id}", response_model_exclude_none=True)
def plan_optimization(job_id: str, request: Request) -> OptimizeDetail:
    """An optimization job: its status, progress and phase, then its result or error."""
    view = app_state(request).jobs.view(job_id)
    if view.kind != "optimize":
        raise NotFound(f"job {job_id} is a {view.kind}, not a plan optimization")
    return OptimizeDetail.model_validate(view.detail)


@router.delete("/plans/preview")
def clear_plan_preview(request: Request) -> PreviewCleared:
    scene = app_state(request).scene
    if scene is not None:
        scene.clear_plan()
    return PreviewCleared(poses=0)
