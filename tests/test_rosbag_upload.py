"""A ROS bag uploaded on the Results page (issue 28): the body streams to disk and imports as a
job with progress and cancel; the run it makes fits and downloads as MCAP; a truncated bag
fails its job saying so, and neither a failure nor a cancel leaves a half run or loses a
stored one.

Intermediate states are reached by the test's own hand: the job's progress report is held on
an event where a test needs it to stop, never by timing."""

from __future__ import annotations

import io
import json
import tempfile
import threading
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient
from mcap.reader import make_reader

from imulab.calibration.contract import Calibration, parse_calibration
from imulab.data.sweep_csv import SweepData, parse_sweep_csv, read_sweep_csv
from imulab.server import bag_import
from imulab.server.app import create_app
from imulab.server.settings import ServerSettings

from .conftest import HUNG_S, local_client
from .test_api import wait_for_job
from .test_rosbag import Kind, handheld_calibration, handheld_csv, short, write_bag

__all__ = ["handheld_calibration", "handheld_csv", "short"]  # the fixtures this file shares
pytestmark = pytest.mark.xdist_group("rosbag")


@pytest.fixture
def client(tmp_path: Path) -> Iterator[TestClient]:
    settings = ServerSettings(database=tmp_path / "db.sqlite", viser_port=None)
    with local_client(create_app(settings)) as c:
        yield c


def zipped(folder: Path) -> bytes:
    """A ROS 2 bag's folder as a browser would upload it: zipped, the folder inside."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for file in folder.iterdir():
            archive.write(file, f"{folder.name}/{file.name}")
    return buffer.getvalue()


def upload(client: TestClient, body: bytes, filename: str = "capture") -> dict[str, Any]:
    """POST the bag: the answer is its import job, at once."""
    answer = client.post(f"/api/runs/rosbag?filename={filename}", content=body)
    assert answer.status_code == 202, answer.text
    job = answer.json()
    assert job["kind"] == "import" and job["status"] in ("queued", "running")
    assert job["bytes"] == len(body)
    return dict(job)


def imported(client: TestClient, body: bytes, filename: str = "capture") -> dict[str, Any]:
    """The bag uploaded and imported: its ended job's detail, as GET /api/runs/rosbag/{id}."""
    job = wait_for_job(client, upload(client, body, filename)["id"])
    answer = client.get(f"/api/runs/rosbag/{job['id']}")
    assert answer.status_code == 200
    return dict(answer.json())


def run_ids(client: TestClient) -> list[str]:
    return [r["id"] for r in client.get("/api/runs").json()]


def upload_folder_gone(job_id: str) -> bool:
    return not list(Path(tempfile.gettempdir()).glob(f"imulab-{job_id}-*"))


@pytest.mark.parametrize("kind", ["ros1", "mcap"])
def test_an_uploaded_bag_imports_as_a_job_whose_run_fits_and_downloads_as_mcap(
    kind: Kind,
    client: TestClient,
    handheld_csv: Path,
    handheld_calibration: Calibration,
    tmp_path: Path,
) -> None:
    data = read_sweep_csv(handheld_csv)
    source = write_bag(data, tmp_path, kind)
    body = source.read_bytes() if kind == "ros1" else zipped(source.parent)
    job = imported(client, body)
    assert job["status"] == "completed", job
    assert job["progress"] == {"done": 100, "total": 100} and job["phase"] == "done"
    assert any("timed by the messages' header stamps" in n for n in job["notes"])
    assert upload_folder_gone(job["id"])
    run = client.get(f"/api/runs/{job['run_id']}").json()
    assert run["status"] == "completed" and run["plan"]["source"] == "capture"
    assert run["poses_done"] == run["poses_total"] == len(set(data.pose[data.pose >= 0]))
    stored = parse_sweep_csv(client.get(f"/api/runs/{run['id']}/csv").text)
    np.testing.assert_array_equal(stored.pose, data.pose)
    np.testing.assert_allclose(stored.acc_g, data.acc_g, rtol=1e-8)
    np.testing.assert_allclose(stored.mag_uT, data.mag_uT, rtol=1e-8)
    if kind == "ros1":
        return  # the stored run is the same: fitting and downloading it once is enough
    fitted = client.post(f"/api/runs/{run['id']}/fit", json={"method": "ellipsoid"})
    assert fitted.status_code == 201, fitted.text
    cal = parse_calibration(json.dumps(fitted.json()["calibration"]))
    np.testing.assert_allclose(
        cal.accelerometer.matrix, handheld_calibration.accelerometer.matrix, rtol=1e-6, atol=1e-9
    )
    mcap = client.get(f"/api/runs/{run['id']}/mcap")
    assert mcap.status_code == 200
    assert mcap.headers["content-disposition"].endswith(f'{run["id"]}.mcap"')
    summary = make_reader(io.BytesIO(mcap.content)).get_summary()
    assert summary is not None and summary.statistics is not None
    counts = {
        summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()
    }
    # no rig: no joints and no DH frames; the fused orientation in a magnetic-north frame
    assert counts["/imu/raw"] == counts["/imu/calibrated"] == counts["/tf"] == len(data)
    assert "/joints" not in counts and counts["/poses"] == len(set(data.pose[data.pose >= 0]))


def test_a_truncated_bag_fails_its_job_saying_so_and_the_stored_runs_stay(
    client: TestClient, short: SweepData, tmp_path: Path
) -> None:
    whole = write_bag(short, tmp_path / "whole", "ros1").read_bytes()
    kept = imported(client, whole, "kept")
    before = run_ids(client)
    kept_csv = client.get(f"/api/runs/{kept['run_id']}/csv").text
    job = imported(client, whole[: len(whole) // 2], "cut")
    assert job["status"] == "failed" and "run_id" not in job
    assert "truncated or damaged" in job["error"] and job["filename"] == "cut"
    assert run_ids(client) == before  # no half run …
    assert client.get(f"/api/runs/{kept['run_id']}/csv").text == kept_csv  # … nothing lost
    assert upload_folder_gone(job["id"])


class Held:
    """Holds the first import job to report a phase starting with `phase`, until released."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch, phase: str) -> None:
        self.reached, self.release = threading.Event(), threading.Event()
        real = bag_import.ImportJob.report

        def report(job: bag_import.ImportJob, done: int, said: str) -> None:
            if said.startswith(phase) and not self.reached.is_set():
                self.reached.set()
                if not self.release.wait(HUNG_S):
                    raise AssertionError("the test never released the import")
            real(job, done, said)

        monkeypatch.setattr(bag_import.ImportJob, "report", report)


@pytest.mark.parametrize("phase", ["reading the bag (", "storing the run ("])
def test_a_cancelled_import_stores_nothing_and_a_third_waits_no_longer_than_a_409(
    phase: str,
    client: TestClient,
    short: SweepData,
    monkeypatch: pytest.MonkeyPatch,
    tmp_path: Path,
) -> None:
    body = write_bag(short, tmp_path, "ros1").read_bytes()
    kept = imported(client, body, "kept")["run_id"]
    before = run_ids(client)
    held = Held(monkeypatch, phase)
    try:
        first = upload(client, body, "first")
        assert held.reached.wait(HUNG_S)
        if phase.startswith("storing"):  # its run is half stored now
            assert len(run_ids(client)) == len(before) + 1
        second = upload(client, body, "second")  # waits for the worker
        assert client.get(f"/api/jobs/{second['id']}").json()["status"] == "queued"
        refused = client.post("/api/runs/rosbag", content=body)
        assert refused.status_code == 409
        assert "already queued or running" in refused.json()["detail"]
        cancelled = client.delete(f"/api/jobs/{first['id']}")
        assert cancelled.status_code == 200 and cancelled.json()["status"] == "running"
    finally:
        held.release.set()  # a failed assertion above must not leave the worker held
    ended = wait_for_job(client, first["id"])
    assert ended["status"] == "cancelled" and ended["run_id"] is None
    done = wait_for_job(client, second["id"])
    assert done["status"] == "completed"
    assert run_ids(client) == [done["run_id"], *before] and kept in before
    assert upload_folder_gone(first["id"]) and upload_folder_gone(second["id"])


def test_what_is_no_bag_or_too_big_is_refused_before_a_job(
    client: TestClient, short: SweepData, tmp_path: Path
) -> None:
    answer = client.post("/api/runs/rosbag", content=b"t,mount,pose\n")
    assert answer.status_code == 422 and "not a ROS bag" in answer.json()["detail"]
    source = write_bag(short, tmp_path, "mcap").parent
    body = zipped(source)
    no_meta = io.BytesIO()
    with zipfile.ZipFile(no_meta, "w") as archive:
        archive.writestr("bag/data.mcap", b"\0")
    answer = client.post("/api/runs/rosbag", content=no_meta.getvalue())
    assert answer.status_code == 422 and "0 metadata.yaml" in answer.json()["detail"]
    answer = client.post("/api/runs/rosbag", content=body[: len(body) // 2])
    assert answer.status_code == 422 and "the zip is damaged" in answer.json()["detail"]
    assert client.get("/api/jobs?kind=import").json() == []
    small = ServerSettings(database=tmp_path / "small.sqlite", viser_port=None, max_bag_bytes=1000)
    with local_client(create_app(small)) as c:
        answer = c.post("/api/runs/rosbag", content=body)
        assert answer.status_code == 413 and "1000-byte limit" in answer.json()["detail"]
        streamed = c.post("/api/runs/rosbag", content=iter([body[:600], body[600:]]))
        assert streamed.status_code == 413 and "1000-byte limit" in streamed.json()["detail"]
        assert c.get("/api/jobs?kind=import").json() == [] and c.get("/api/runs").json() == []
