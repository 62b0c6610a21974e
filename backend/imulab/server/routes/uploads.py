"""Fitting a sweep CSV a client uploads: nothing is stored. The body is counted as it
streams (413 past the limit, before the rest is read) and parsed and fitted in a worker
thread, so the server keeps answering and the live stream keeps flowing."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Request
from fastapi.concurrency import run_in_threadpool

from imulab.calibration.contract import Calibration
from imulab.calibration.fit import fit, source_entry
from imulab.calibration.method_names import DEFAULT_METHOD
from imulab.data.sweep_csv import parse_sweep_csv
from imulab.rig.config import RigConfig
from imulab.server.errors import BadUpload, UploadTooLarge
from imulab.server.responses import UploadFit
from imulab.server.routes.common import app_state

router = APIRouter(prefix="/api")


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


@router.post("/fits", status_code=200, response_model_exclude_none=True)
async def fit_upload(
    request: Request, method: Annotated[str, Query(max_length=32)] = DEFAULT_METHOD
) -> UploadFit:
    """Fit an uploaded sweep CSV (the request body); nothing is stored."""
    state = app_state(request)
    body = await read_limited(request, state.settings.max_upload_bytes)
    cal = await run_in_threadpool(fit_csv_upload, body, method, state.rig_config)
    return UploadFit(method=method, calibration=cal)
