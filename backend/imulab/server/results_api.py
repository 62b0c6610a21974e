"""REST routes behind the plan, results and history pages: a plan's poses (and their 3D
preview), a calibration's per-pose diagnostics, and each device's calibrations over time."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request

from imulab.acquisition.plans import PlanError, expand
from imulab.acquisition.sweep_csv import parse_sweep_csv
from imulab.calibration.contract import parse_calibration
from imulab.calibration.diagnostics import diagnostics
from imulab.calibration.history import device_history
from imulab.calibration.plan_check import check_plan
from imulab.server.api import PlanCheckRequest, app_state, plan_of, run_csv_text

router = APIRouter(prefix="/api")
PREVIEW_POSES_MAX = 5000


@router.post("/plans/preview")
def plan_preview(body: PlanCheckRequest, request: Request) -> dict[str, Any]:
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
    return {
        "plan": plan.model_dump(),
        "poses": [[p.mount, p.q1_deg, p.q2_deg] for p in poses],
        "check": check_plan(plan, state.rig_config),
    }


@router.delete("/plans/preview")
def clear_plan_preview(request: Request) -> dict[str, int]:
    scene = app_state(request).scene
    if scene is not None:
        scene.clear_plan()
    return {"poses": 0}


@router.get("/calibrations/{cal_id}/diagnostics")
def calibration_diagnostics(cal_id: str, request: Request) -> dict[str, Any]:
    """Per pose: raw and calibrated clouds, norm residuals, gyro bias, coverage."""
    storage = app_state(request).storage
    cal = parse_calibration(storage.calibration_json(cal_id), cal_id)
    row = storage.calibration(cal_id)
    data = parse_sweep_csv(run_csv_text(request, row["run_id"]), f"run {row['run_id']}")
    return {
        "id": cal_id,
        "run_id": row["run_id"],
        "method": row["method"],
        **diagnostics(data, cal),
    }


@router.get("/history")
def history(request: Request) -> dict[str, Any]:
    """Every stored calibration grouped by device and method, oldest first, with drift."""
    storage = app_state(request).storage
    rows = storage.calibrations()
    return device_history(
        (row, parse_calibration(storage.calibration_json(row["id"]), row["id"])) for row in rows
    )
