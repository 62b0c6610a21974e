"""ROS and Foxglove: a stored run as MCAP (GET /api/runs/{id}/mcap), and a ROS bag uploaded
as a new run (POST /api/runs/rosbag: a ROS 1 `.bag`, or a ROS 2 bag's folder as a zip)."""

from __future__ import annotations

import io
import tempfile
import zipfile
from pathlib import Path
from typing import Annotated

from fastapi import APIRouter, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import Response

from imulab.calibration.contract import parse_calibration
from imulab.data.documents import PoseDone, RunStart, RunStop
from imulab.data.states import ExitStatus
from imulab.data.sweep_csv import Row, SweepData
from imulab.interop.mcap_export import write_run_mcap
from imulab.interop.rosbag import ImportedBag, read_rosbag
from imulab.server.errors import BadUpload
from imulab.server.responses import RunView
from imulab.server.routes.common import app_state, run_rig
from imulab.server.routes.uploads import read_limited
from imulab.server.state import AppState
from imulab.storage.store import new_id

router = APIRouter(prefix="/api")
Topic = Annotated[str | None, Query(max_length=200)]
ROS1_MAGIC = b"#ROSBAG V2.0"
ZIP_MAGIC = b"PK\x03\x04"
ROWS_PER_DOCUMENT = 20_000  # a long still interval is stored in pieces of this many rows


@router.get("/runs/{run_id}/mcap", response_class=Response)
def run_mcap(
    run_id: str, request: Request, calibration: Annotated[str | None, Query(max_length=80)] = None
) -> Response:
    """The run as MCAP for Foxglove: raw and calibrated readings, joints, the rig's transform
    tree, the fused orientation with its σ, the poses as events. `calibration` names one of
    the run's calibrations (default: its latest, if it has one)."""
    state = app_state(request)
    data = state.storage.sweep_data(run_id)
    cal_id = calibration or next((c["id"] for c in state.storage.calibrations(run_id)), None)
    cal = parse_calibration(state.storage.calibration_json(cal_id), cal_id) if cal_id else None
    buffer = io.BytesIO()
    write_run_mcap(buffer, data, run_rig(state, run_id), cal)
    return Response(
        buffer.getvalue(),
        media_type="application/octet-stream",
        headers={"Content-Disposition": f'attachment; filename="{run_id}.mcap"'},
    )


def _import(body: bytes, topics: tuple[str | None, str | None, str | None]) -> ImportedBag:
    """The uploaded bag, written to a temporary folder and imported (off the event loop)."""
    with tempfile.TemporaryDirectory(prefix="imulab-bag-") as folder:
        root = Path(folder)
        if body.startswith(ROS1_MAGIC):
            bag = root / "upload.bag"
            bag.write_bytes(body)
        elif body.startswith(ZIP_MAGIC):
            bag = _unzip_ros2(body, root)
        else:
            raise BadUpload(
                "the upload is not a ROS bag: send a ROS 1 .bag, or a ROS 2 bag's folder "
                "(metadata.yaml and its .db3 or .mcap) as a zip"
            )
        return read_rosbag(bag, *topics)


def _unzip_ros2(body: bytes, root: Path) -> Path:
    """The ROS 2 bag folder inside a zip: the folder holding metadata.yaml. Members are
    written by their base names only (no path from the archive reaches the disk)."""
    try:
        archive = zipfile.ZipFile(io.BytesIO(body))
    except zipfile.BadZipFile as exc:
        raise BadUpload(f"the zip is damaged: {exc}") from None
    with archive:
        names = [n for n in archive.namelist() if not n.endswith("/")]
        metas = [n for n in names if Path(n).name == "metadata.yaml"]
        if len(metas) != 1:
            raise BadUpload(f"the zip holds {len(metas)} metadata.yaml; a ROS 2 bag has one")
        parent = Path(metas[0]).parent
        bag = root / "bag"
        bag.mkdir()
        for name in names:
            if Path(name).parent == parent:
                (bag / Path(name).name).write_bytes(archive.read(name))
    return bag


def _store(state: AppState, imported: ImportedBag, filename: str) -> str:
    """The imported capture as a stored run: a start, its rows in pieces (one per still
    interval, cut at ROWS_PER_DOCUMENT), a stop."""
    data, run_id = imported.data, new_id("bag")
    poses = int(data.pose.max()) + 1 if (data.pose >= 0).any() else 0
    plan = {"name": "rosbag import", "source": filename, "notes": imported.notes}
    rig = {"kind": "rosbag", "topics": {"imu": imported.topics.imu, "mag": imported.topics.mag}}
    storage = state.storage
    storage(RunStart(run_id, plan, rig, poses, rig_config=state.rig_config.model_dump()))
    done = 0
    for rows, pose in _pieces(data):
        done = max(done, pose + 1)
        nan = (float("nan"), float("nan"))
        storage(PoseDone(run_id, pose, 0, nan, nan, done, poses, rows))
    storage(RunStop(run_id, ExitStatus.SUCCESS, f"imported from {filename}", done))
    return run_id


def _pieces(data: SweepData) -> list[tuple[list[Row], int]]:
    """(rows, last pose in them) ending at each still interval's end, or every
    ROWS_PER_DOCUMENT rows."""
    rows = data.rows()
    pieces, start, last = [], 0, -1
    for i, pose in enumerate(data.pose.tolist()):
        last = max(last, pose)
        ends = i + 1 == len(rows) or (pose >= 0 and data.pose[i + 1] != pose)
        if ends or i + 1 - start >= ROWS_PER_DOCUMENT:
            pieces.append((rows[start : i + 1], last))
            start = i + 1
    return pieces


@router.post("/runs/rosbag", status_code=201)
async def import_rosbag(
    request: Request,
    filename: Annotated[str, Query(max_length=200)] = "upload.bag",
    imu_topic: Topic = None,
    mag_topic: Topic = None,
    temp_topic: Topic = None,
) -> RunView:
    """A ROS bag (the request body) imported as a new run, as `imulab import rosbag` does:
    its IMU, magnetometer and thermometer topics (the only one of each type unless named)."""
    state = app_state(request)
    body = await read_limited(request, state.settings.max_upload_bytes)
    imported = await run_in_threadpool(_import, body, (imu_topic, mag_topic, temp_topic))
    run_id = await run_in_threadpool(_store, state, imported, filename)
    return RunView.model_validate(state.storage.run(run_id).as_dict())
