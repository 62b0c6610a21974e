"""Domain errors to HTTP answers: every bad input gets a 4xx naming the problem."""

from __future__ import annotations

import math
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from imulab.calibration.contract import CalibrationError
from imulab.calibration.poses import FitError
from imulab.data.plans import PlanError
from imulab.data.sweep_csv import SweepCsvError
from imulab.devices.faults import NotInjectable, UnknownFault
from imulab.devices.interfaces import DeviceError
from imulab.devices.ports import PortNotOffered
from imulab.devices.registry import RigSettingsError, UnknownRigError
from imulab.jobs import BusyError, JobEnded, JobNotHere
from imulab.noise.capture import NoiseError
from imulab.server.bag_import import NotABag
from imulab.server.state import ConnectFailed, NotConnectedError
from imulab.storage import NotFound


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
    NoiseError: 422,
    CalibrationError: 422,
    BadUpload: 422,
    NotABag: 422,
    PortNotOffered: 422,
    UnknownFault: 422,
    NotInjectable: 409,
    UploadTooLarge: 413,
    BusyError: 409,
    JobEnded: 409,
    JobNotHere: 409,
    NotConnectedError: 409,
    DeviceError: 503,
}


ECHO_TEXT_LIMIT = 200


def json_safe(value: Any, text_limit: int | None = None) -> Any:
    """`value` as JSON can carry it: NaN, infinity and other objects as their text (a 422
    must be able to echo what it refuses, 1e400 or NaN included); strings cut to
    `text_limit` characters (a refused 1 MB field is not sent back whole)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else repr(value)
    if isinstance(value, str):
        cut = text_limit is not None and len(value) > text_limit
        return value[:text_limit] + "…" if cut else value
    if isinstance(value, int | bool) or value is None:
        return value
    if isinstance(value, dict):
        return {str(k): json_safe(v, text_limit) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v, text_limit) for v in value]
    return json_safe(str(value), text_limit)


def validation_error(_: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, RequestValidationError)
    return JSONResponse({"detail": json_safe(exc.errors(), ECHO_TEXT_LIMIT)}, status_code=422)


def install_error_handlers(app: FastAPI) -> None:
    app.add_exception_handler(RequestValidationError, validation_error)
    for exc_type, status in STATUS.items():

        def handler(_: Request, exc: Exception, status: int = status) -> JSONResponse:
            message = exc.args[0] if exc.args else str(exc)
            return JSONResponse({"detail": str(message)}, status_code=status)

        app.add_exception_handler(exc_type, handler)

    def connect_failed(request: Request, exc: Exception) -> JSONResponse:
        assert isinstance(exc, ConnectFailed)
        status = next((STATUS[t] for t in type(exc.cause).__mro__ if t in STATUS), 500)
        return JSONResponse({"detail": str(exc)}, status_code=status)

    app.add_exception_handler(ConnectFailed, connect_failed)
