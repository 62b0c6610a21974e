"""ROS and Foxglove: a stored run as MCAP (GET /api/runs/{id}/mcap), and a ROS bag uploaded
as a new run (POST /api/runs/rosbag: a ROS 1 `.bag`, or a ROS 2 bag's folder as a zip),
streamed to disk and imported as a job (`server.bag_import`)."""

from __future__ import annotations

import io
from typing import Annotated

from fastapi import APIRouter, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import Response

from imulab.calibration.contract import parse_calibration
from imulab.interop.mcap_export import write_run_mcap
from imulab.server.bag_import import MAGIC_BYTES, ImportDetail, Upload, bag_kind, zip_members
from imulab.server.errors import UploadTooLarge
from imulab.server.routes.common import app_state, run_rig
from imulab.storage import NotFound

router = APIRouter(prefix="/api")
Topic = Annotated[str | None, Query(max_length=200)]


@router.get("/runs/{run_id}/mcap", response_class=Response)
def run_mcap(
    run_id: str, request: Request, calibration: Annotated[str | None, Query(max_length=80)] = None
) -> Response:
    """The run as MCAP for Foxglove: raw and calibrated readings, joints, the rig's transform
    tree, the fused orientation with its σ, the poses as events. `calibration` names one of
    the run's calibrations (default: its latest, if it has one)."""
    state = app_state(request)
    data = state.storage.sweep_data(run_id)
    cal_id = calibration or next((c.id for c in state.storage.calibrations(run_id)), None)
    cal = parse_calibration(state.storage.calibration_json(cal_id), cal_id) if cal_id else None
    buffer = io.BytesIO()
    write_run_mcap(buffer, data, run_rig(state, run_id), cal)
    return Response(
        buffer.getvalue(),
        media_type="application/octet-stream",
        headers={"Content-Disposition": f'attachment; filename="{run_id}.mcap"'},
    )


async def _receive(request: Request, upload: Upload, limit: int) -> None:
    """The request body written to `upload.body` as it streams, a chunk at a time: refused
    (413) once it passes `limit` bytes, at once when its declared length is over; refused
    (422) once its first bytes show it is no bag."""
    declared = request.headers.get("content-length", "")
    if declared.isdigit() and int(declared) > limit:
        raise UploadTooLarge(f"bag upload of {int(declared)} bytes exceeds the {limit}-byte limit")
    head = b""
    with upload.body.open("wb") as out:
        async for chunk in request.stream():
            upload.size += len(chunk)
            if upload.size > limit:
                raise UploadTooLarge(f"bag upload exceeds the {limit}-byte limit")
            if len(head) < MAGIC_BYTES:
                head += chunk[:MAGIC_BYTES]
                if len(head) >= MAGIC_BYTES:
                    bag_kind(head)
            out.write(chunk)
    if bag_kind(head) == "zip":
        await run_in_threadpool(zip_members, upload.body, limit)


@router.post("/runs/rosbag", status_code=202, response_model_exclude_none=True)
async def import_rosbag(
    request: Request,
    filename: Annotated[str, Query(max_length=200)] = "upload.bag",
    imu_topic: Topic = None,
    mag_topic: Topic = None,
    temp_topic: Topic = None,
) -> ImportDetail:
    """A ROS bag (the request body: a ROS 1 .bag, or a ROS 2 bag's folder as a zip) imported
    as a new run, as `imulab import rosbag` does: its IMU, magnetometer and thermometer topics
    (the only one of each type unless named). The body streams to disk (413 past the bag
    limit, 422 once it is plainly no bag); the answer is the import job, at once: GET
    /api/jobs/{id} gives its progress and, once completed, `detail.run_id`, or `detail.error`
    (a truncated bag); DELETE /api/jobs/{id} cancels it. A failed or cancelled import stores
    nothing. 409 while two imports are already queued or running."""
    state = app_state(request)
    importer = state.importer
    importer.room()
    upload = importer.receive(filename, (imu_topic, mag_topic, temp_topic))
    try:
        await _receive(request, upload, state.settings.max_bag_bytes)
    except BaseException:
        upload.discard()
        raise
    job, _ = importer.submit(upload)
    return job.detail()


@router.get("/runs/rosbag/{job_id}", response_model_exclude_none=True)
def rosbag_import(job_id: str, request: Request) -> ImportDetail:
    """A bag import job: its status, progress and phase, then its run or its error."""
    view = app_state(request).jobs.view(job_id)
    if view.kind != "import":
        raise NotFound(f"job {job_id} is a {view.kind}, not a bag import")
    return ImportDetail.model_validate(view.detail)
