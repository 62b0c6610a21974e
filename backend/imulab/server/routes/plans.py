"""Plans: the presets, a plan's check (predicted σ, what it leaves undetermined, duration)
and its preview (the poses, and the IMU at each in the 3D view)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Request
from pydantic import Field

from imulab.acquisition.plans import PRESETS, PlanError, SweepPlan, expand, resolve_plan
from imulab.calibration.plan_check import check_plan
from imulab.calibration.plan_optimizer import optimize
from imulab.calibration.plan_words import plan_words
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
    return PlanCheck.model_validate(plan_words(check_plan(plan, rig)))


@router.post("/plans/preview")
def plan_preview(body: PlanRequest, request: Request) -> PlanPreview:
    """The plan's poses in order, its check (duration, σ, warnings), and the 3D preview."""
    state = app_state(request)
    plan = plan_of(body.plan, body.mounts)
    plan.check_against(state.rig_config)
    poses = expand(plan)
    if len(poses) > PREVIEW_POSES_MAX:
        raise PlanError(f"{len(poses)} poses: more than the {PREVIEW_POSES_MAX} a preview shows")
    if state.scene is not None:
        state.scene.show_plan(
            state.rig_config, [(p.mount, p.q1_deg, p.q2_deg) for p in poses if p.mount == 0]
        )
    return PlanPreview(
        plan=plan,
        poses=[(p.mount, p.q1_deg, p.q2_deg) for p in poses],
        check=PlanCheck.model_validate(plan_words(check_plan(plan, state.rig_config))),
    )


class OptimizeRequest(Body):
    """Either the rig time to spend or the accuracy to reach."""

    budget_s: Annotated[float, Field(gt=0, le=48 * 3600)] | None = None
    target_deg: Annotated[float, Field(gt=0, lt=90)] | None = None
    mounts: Annotated[int, Field(ge=1, le=16)] = 2


@router.post("/plans/optimize")
def plan_optimize(body: OptimizeRequest, request: Request) -> OptimizedPlan:
    """The poses, order and samples per pose with the lowest predicted held-out orientation
    error within `budget_s` of rig time (or the shortest plan reaching `target_deg`), checked,
    beside the seed grid's figures; its poses shown in the 3D preview. 422 naming the problem
    (a budget too short names the shortest that would do)."""
    state = app_state(request)
    rig = state.rig_config
    result = optimize(rig, budget_s=body.budget_s, target_deg=body.target_deg, mounts=body.mounts)
    poses = expand(result.plan)
    if state.scene is not None:
        state.scene.show_plan(rig, [(p.mount, p.q1_deg, p.q2_deg) for p in poses if p.mount == 0])
    return OptimizedPlan(
        plan=result.plan,
        poses=[(p.mount, p.q1_deg, p.q2_deg) for p in poses],
        check=PlanCheck.model_validate(plan_words(check_plan(result.plan, rig))),
        seed_grid=PlanCheck.model_validate(
            plan_words(check_plan(resolve_plan("seed", body.mounts), rig))
        ),
    )


@router.delete("/plans/preview")
def clear_plan_preview(request: Request) -> PreviewCleared:
    scene = app_state(request).scene
    if scene is not None:
        scene.clear_plan()
    return PreviewCleared(poses=0)
