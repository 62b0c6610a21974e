"""Domain errors to HTTP answers: every bad input gets a 4xx naming the problem."""

from __future__ import annotations

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse

from imulab.acquisition.plans import PlanError
from imulab.acquisition.storage import NotFound
from imulab.acquisition.sweep_csv import SweepCsvError
from imulab.calibration.contract import CalibrationError
from imulab.calibration.poses import FitError
from imulab.devices.interfaces import DeviceError
from imulab.devices.registry import RigSettingsError, UnknownRigError
from imulab.server.session import BusyError
from imulab.server.state import NotConnectedError


class UploadTooLarge(ValueError):
    """An upload over the size limit."""


class BadUpload(ValueError):
    """An upload that is not what the endpoint takes."""


STATUS: dict[type[Exception], int] = {
    NotFound: 404,
    UnknownRigError: 404,
    RigSettingsError: 422,
    PlanError: 422,
    SweepCsvError: 422,
    FitError: 422,
    CalibrationError: 422,
    BadUpload: 422,
    UploadTooLarge: 413,
    BusyError: 409,
    NotConnectedError: 409,
    DeviceError: 503,
}


def install_error_handlers(app: FastAPI) -> None:
    for exc_type, status in STATUS.items():

        def handler(_: Request, exc: Exception, status: int = status) -> JSONResponse:
            message = exc.args[0] if exc.args else str(exc)
            return JSONResponse({"detail": str(message)}, status_code=status)

        app.add_exception_handler(exc_type, handler)
