"""Calibrations: list them, download one (JSON, C header, imucal), use one for the live
stream, its per-pose diagnostics, and every device's calibrations over time (History)."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Query, Request
from fastapi.responses import Response

from imulab.calibration.contract import CalibrationError, parse_calibration
from imulab.calibration.diagnostics import diagnostics
from imulab.calibration.fit import METHODS
from imulab.calibration.history import device_history
from imulab.interop.calibration_exports import c_header, imucal_json, px4_thermal_params
from imulab.server.responses import ActiveCalibration, CalibrationRow, Diagnostics, History
from imulab.server.routes.common import app_state, attachment

router = APIRouter(prefix="/api")


@router.get("/methods")
def methods() -> list[str]:
    return list(METHODS)


@router.get("/calibrations")
def list_calibrations(
    request: Request, run_id: Annotated[str | None, Query(max_length=64)] = None
) -> list[CalibrationRow]:
    rows = app_state(request).storage.calibrations(run_id)
    return [CalibrationRow.model_validate(r, from_attributes=True) for r in rows]


@router.get("/calibrations/active")
def active_calibration(request: Request) -> ActiveCalibration:
    active = app_state(request).active_calibration
    return ActiveCalibration(id=active[0] if active else None)


@router.delete("/calibrations/active")
def deactivate_calibration(request: Request) -> ActiveCalibration:
    app_state(request).activate(None, None)
    return ActiveCalibration(id=None)


@router.post("/calibrations/{cal_id}/activate")
def activate_calibration(cal_id: str, request: Request) -> ActiveCalibration:
    """Make the live stream carry calibrated values (and the fused orientation) with it."""
    state = app_state(request)
    state.activate(cal_id, parse_calibration(state.storage.calibration_json(cal_id), cal_id))
    return ActiveCalibration(id=cal_id)


@router.get("/calibrations/{cal_id}/export", response_class=Response)
def export_calibration(
    cal_id: str, request: Request, format: Literal["c-header", "imucal", "px4-params"]
) -> Response:
    """The calibration as a C header for firmware, as imucal's JSON, or as PX4's thermal
    compensation parameters (422 where it has no temperature model)."""
    cal = parse_calibration(app_state(request).storage.calibration_json(cal_id), cal_id)
    if format == "c-header":
        return attachment(c_header(cal), "text/x-c", f"{cal_id}.h")
    if format == "px4-params":
        return attachment(px4_thermal_params(cal), "text/plain", f"{cal_id}.params")
    return attachment(imucal_json(cal), "application/json", f"{cal_id}.imucal.json")


@router.get("/calibrations/{cal_id}", response_class=Response)
def get_calibration(cal_id: str, request: Request) -> Response:
    """The calibration JSON (contract 2), as a download."""
    text = app_state(request).storage.calibration_json(cal_id)
    return attachment(text, "application/json", f"{cal_id}.json")


@router.get("/calibrations/{cal_id}/diagnostics")
def calibration_diagnostics(cal_id: str, request: Request) -> Diagnostics:
    """Per pose: raw and calibrated clouds, norm residuals, gyro bias, coverage."""
    storage = app_state(request).storage
    cal = parse_calibration(storage.calibration_json(cal_id), cal_id)
    row = storage.calibration(cal_id)
    data = storage.sweep_data(row.run_id)
    return Diagnostics(
        id=cal_id, run_id=row.run_id, method=row.method, **dict(diagnostics(data, cal))
    )


@router.get("/history")
def history(request: Request) -> History:
    """Every stored calibration, of every rig, grouped by device and method, oldest first,
    with the drift of what both ends determined."""
    storage = app_state(request).storage
    readable, unreadable = [], []
    for row in storage.calibrations():
        try:  # one bad file (another tool's, a broken write) must not hide every device
            cal = parse_calibration(storage.calibration_json(row.id), row.id)
            readable.append((row.model_dump(), cal))
        except CalibrationError:
            unreadable.append(row.id)
    return History(**dict(device_history(readable)), unreadable=unreadable)
