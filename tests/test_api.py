"""The server's API: the operator flow end to end, and 4xx answers for bad input."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from imulab.calibration.contract import parse_calibration
from imulab.data.sweep_csv import parse_sweep_csv
from imulab.server.app import create_app
from imulab.server.messages import DocumentMessage, LiveBatch, Message
from imulab.server.settings import ServerSettings, UnsafeBindError
from tests.conftest import HUNG_S, local_client

SIM_SPEED = 100.0


@pytest.fixture
def client(tmp_path: Path) -> Iterator[TestClient]:
    settings = ServerSettings(database=tmp_path / "db.sqlite", viser_port=None)
    with local_client(create_app(settings)) as c:
        yield c


def connect(client: TestClient, seed: int = 0) -> dict[str, Any]:
    response = client.post(
        "/api/rig/connect", json={"kind": "sim", "seed": seed, "speed": SIM_SPEED}
    )
    assert response.status_code == 200, response.text
    return response.json()


def typed(message: dict[str, Any], model: type[Message]) -> dict[str, Any]:
    """`message` as received, after checking it is exactly what its model sends: no key the
    model lacks, none left out or sent as null where the model says otherwise."""
    assert model.model_validate(message).model_dump(mode="json") == message
    return message


def wait_for_sweep(client: TestClient, job_id: str, timeout: float = HUNG_S) -> dict[str, Any]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = client.get(f"/api/sweeps/{job_id}").json()
        if job["exit_status"] is not None:
            return job
        time.sleep(0.05)
    raise AssertionError(f"sweep {job_id} did not finish")


def wait_for_job(client: TestClient, job_id: str, timeout: float = HUNG_S) -> dict[str, Any]:
    """The job (GET /api/jobs/{id}) once it has ended."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = client.get(f"/api/jobs/{job_id}").json()
        if job["status"] not in ("queued", "running", "paused"):
            return dict(job)
        time.sleep(0.05)
    raise AssertionError(f"job {job_id} did not end")


def test_quick_sweep_fit_and_download(client: TestClient) -> None:
    assert connect(client, seed=9)["kind"] == "sim"
    started = client.post("/api/sweeps", json={"plan": "quick"})
    assert started.status_code == 201
    job = wait_for_sweep(client, started.json()["id"])
    assert job["exit_status"] == "success" and job["poses_done"] == 24
    run_id = job["run_id"]
    assert client.get("/api/runs").json()[0]["id"] == run_id

    csv = client.get(f"/api/runs/{run_id}/csv")
    assert csv.status_code == 200 and csv.headers["content-type"].startswith("text/csv")
    data = parse_sweep_csv(csv.text)
    assert len(np.unique(data.pose[data.pose >= 0])) == 24

    fitted = client.post(f"/api/runs/{run_id}/fit", json={"method": "seed"})
    assert fitted.status_code == 201, fitted.text
    cal_id = fitted.json()["id"]
    download = client.get(f"/api/calibrations/{cal_id}")
    assert "attachment" in download.headers["content-disposition"]
    cal = parse_calibration(download.text)
    truth = client.get(f"/api/runs/{run_id}/truth").json()
    np.testing.assert_allclose(
        cal.gyroscope.bias, truth["calibration"]["gyroscope"]["bias"], atol=0.1
    )
    assert client.get(f"/api/runs/{run_id}").json()["calibrations"][0]["id"] == cal_id


def test_disconnect_stops_the_device_thread(client: TestClient) -> None:
    connect(client)
    assert client.get("/api/rigs").json()["connected"]["kind"] == "sim"
    assert client.post("/api/rig/disconnect").status_code == 200
    assert client.get("/api/rigs").json()["connected"] is None
    assert client.post("/api/sweeps", json={"plan": "quick"}).status_code == 409


def test_live_and_document_websockets(client: TestClient) -> None:
    connect(client)
    with client.websocket_connect("/ws/live?max_hz=50") as live:
        batch = typed(live.receive_json(), LiveBatch)
        assert len(batch["samples"][0]) == 10 and batch["q"] is not None
        assert np.linalg.norm(batch["samples"][0][1:4]) == pytest.approx(1.0, abs=0.15)
        assert len(batch["samples"]) <= 3  # decimated to 50/s in 50 ms batches
    with client.websocket_connect("/ws/documents") as docs:
        job = client.post("/api/sweeps", json={"plan": "quick"}).json()
        kinds = []
        while not kinds or kinds[-1] != "stop":
            doc = typed(docs.receive_json(), DocumentMessage)
            assert doc["run_id"] == job["id"]
            kinds.append(doc["kind"])
    assert kinds[0] == "start" and kinds.count("pose") == 24


def test_live_stream_carries_calibrated_values_once_a_calibration_is_active(
    client: TestClient,
) -> None:
    connect(client, seed=12)
    job = client.post("/api/sweeps", json={"plan": "quick"}).json()
    wait_for_sweep(client, job["id"])
    cal_id = client.post(f"/api/runs/{job['id']}/fit", json={}).json()["id"]
    assert client.post(f"/api/calibrations/{cal_id}/activate").json() == {"id": cal_id}
    with client.websocket_connect("/ws/live?max_hz=200") as live:
        raw_norms, cal_norms = [], []
        while len(cal_norms) < 60:
            batch = typed(live.receive_json(), LiveBatch)
            assert batch["calibration"] == cal_id
            raw_norms += [np.linalg.norm(s[1:4]) for s in batch["samples"]]
            cal_norms += [np.linalg.norm(c[:3]) for c in batch["calibrated"]]
    # at rest the calibrated gravity is 1 g to the noise; the raw one is off by the errors
    assert abs(np.mean(cal_norms) - 1.0) < 0.002
    assert abs(np.mean(raw_norms) - 1.0) > 3 * abs(np.mean(cal_norms) - 1.0)
    assert client.delete("/api/calibrations/active").json() == {"id": None}
    with client.websocket_connect("/ws/live") as live:
        assert "calibrated" not in live.receive_json()
    assert client.post("/api/calibrations/nope/activate").status_code == 404


def test_pause_resume_abort_over_the_api(client: TestClient) -> None:
    connect(client)
    job = client.post("/api/sweeps", json={"plan": "seed"}).json()
    assert client.post("/api/sweeps", json={"plan": "quick"}).status_code == 409
    client.post(f"/api/sweeps/{job['id']}/pause")
    deadline = time.monotonic() + HUNG_S
    while client.get(f"/api/sweeps/{job['id']}").json()["state"] != "paused":
        assert time.monotonic() < deadline
        time.sleep(0.02)
    client.post(f"/api/sweeps/{job['id']}/resume")
    assert client.delete(f"/api/sweeps/{job['id']}").status_code == 200
    final = wait_for_sweep(client, job["id"])
    assert final["exit_status"] == "aborted"
    assert client.get(f"/api/runs/{job['id']}").json()["status"] == "aborted"


def test_remount_prompt_and_confirmation(client: TestClient) -> None:
    connect(client)
    job = client.post("/api/sweeps", json={"plan": "quick", "mounts": 2}).json()
    deadline = time.monotonic() + HUNG_S
    while (state := client.get(f"/api/sweeps/{job['id']}").json())["remount"] is None:
        assert time.monotonic() < deadline
        time.sleep(0.02)
    assert state["state"] == "waiting_remount" and "mount 1" in state["remount"]["instruction"]
    client.post(f"/api/sweeps/{job['id']}/remounted")
    assert wait_for_sweep(client, job["id"])["poses_done"] == 48


@pytest.mark.parametrize(
    ("method", "path", "body", "status", "message"),
    [
        ("post", "/api/rig/connect", {"kind": "robot"}, 404, "unknown rig 'robot'"),
        ("post", "/api/sweeps", {"plan": "quick"}, 409, "no rig is connected"),
        ("get", "/api/runs/nope", None, 404, "no run 'nope'"),
        ("get", "/api/calibrations/nope", None, 404, "no calibration 'nope'"),
        (
            "post",
            "/api/rig/connect",
            {"kind": "sim", "speed": 0},
            422,
            "greater than or equal to 0.01",
        ),
        ("post", "/api/rig/connect", {"kind": "emulated", "speed": 500}, 422, "at most 20×"),
        (
            "post",
            "/api/plans/check",
            {
                "plan": {
                    "name": "fine",
                    "samples_per_pose": 3,
                    "q1": {"start_deg": 0, "stop_deg": 270, "step_deg": 5},
                    "q2": {"start_deg": 0, "stop_deg": 300, "step_deg": 1},
                }
            },
            422,
            "16555 poses: more than the 5000 the console checks",
        ),
        ("post", "/api/plans/optimize", {"budget_s": 60, "mounts": 3}, 422, "defines 2 mount"),
    ],
)
def test_bad_requests_get_clear_4xx(
    client: TestClient,
    method: str,
    path: str,
    body: dict[str, Any] | None,
    status: int,
    message: str,
) -> None:
    response = getattr(client, method)(path, **({"json": body} if body is not None else {}))
    assert response.status_code == status
    assert message in response.text


def test_plan_outside_the_joint_limits_is_422(client: TestClient) -> None:
    connect(client)
    plan = {
        "q1": {"start_deg": 0, "stop_deg": 300, "step_deg": 100},
        "q2": {"start_deg": 0, "stop_deg": 100, "step_deg": 50},
        "samples_per_pose": 3,
    }
    response = client.post("/api/sweeps", json={"plan": plan})
    assert response.status_code == 422
    assert "q1 stop 300° is outside the joint's limits 0–270°" in response.json()["detail"]
    assert client.get("/api/runs").json() == []  # nothing was started or stored
    bad_preset = client.post("/api/sweeps", json={"plan": "../etc/passwd"})
    assert bad_preset.status_code == 404


def test_uploaded_csv_missing_columns_is_422(client: TestClient) -> None:
    response = client.post("/api/fits", content=b"t,mount,pose\n0,0,0\n")
    assert response.status_code == 422
    assert "missing column(s): q1_cmd" in response.json()["detail"]
    assert client.post("/api/fits", content=b"\xff\xfe").status_code == 422


def test_token_guards_every_call(tmp_path: Path) -> None:
    settings = ServerSettings(
        host="0.0.0.0", database=tmp_path / "db.sqlite", viser_port=None, token="s3cret"
    )
    with local_client(create_app(settings)) as c:
        assert c.get("/api/health").status_code == 401
        assert c.get("/api/health", headers={"Authorization": "Bearer wrong"}).status_code == 401
        assert c.get("/api/health", headers={"Authorization": "Bearer s3cret"}).status_code == 200
        assert c.get("/api/health?token=s3cret").status_code == 401  # the page's alone
        page = c.get("/?token=s3cret", follow_redirects=False)
        assert page.status_code == 303 and page.headers["location"] == "/"  # out of the URL
        assert "imulab_token" in page.headers["set-cookie"]
        assert "HttpOnly" in page.headers["set-cookie"]
        assert c.get("/api/health").status_code == 200  # the cookie now carries it
    with pytest.raises(UnsafeBindError):
        create_app(ServerSettings(host="0.0.0.0", viser_port=None))


def test_live_fused_orientation_follows_the_rig_and_says_why_when_it_cannot(
    client: TestClient,
) -> None:
    connect(client, seed=13)
    job = client.post("/api/sweeps", json={"plan": "quick", "mounts": 2}).json()
    deadline = time.monotonic() + HUNG_S
    while (state := client.get(f"/api/sweeps/{job['id']}").json())["exit_status"] is None:
        if state["remount"] is not None:
            client.post(f"/api/sweeps/{job['id']}/remounted")
        assert time.monotonic() < deadline
        time.sleep(0.05)
    full_id = client.post(f"/api/runs/{job['id']}/fit", json={"method": "full"}).json()["id"]
    seed_id = client.post(f"/api/runs/{job['id']}/fit", json={"method": "seed"}).json()["id"]
    # the rig now rests on mount 1, the last one the sweep used
    client.post(f"/api/calibrations/{full_id}/activate")
    with client.websocket_connect("/ws/live?max_hz=50") as live:
        errors = []
        first_t = last_t = None
        # 150 s of the rig's own (sensor) time filtered, however fast this machine runs it
        while first_t is None or last_t - first_t < 150.0:
            message = typed(live.receive_json(), LiveBatch)
            first_t = message["samples"][0][0] if first_t is None else first_t
            last_t = message["samples"][-1][0]
            if "error_deg" in message["fused"]:
                errors.append(message["fused"]["error_deg"])
    assert errors and errors[-1] < 1.0
    client.post(f"/api/calibrations/{seed_id}/activate")
    with client.websocket_connect("/ws/live") as live:
        fused = typed(live.receive_json(), LiveBatch)["fused"]
    assert "error_deg" not in fused and "no mount rotations" in fused["note"]


def test_an_adaptive_sweep_through_the_api(client: TestClient) -> None:
    connect(client, seed=12)
    bad = client.post("/api/sweeps", json={"adaptive": {"budget_s": 0}, "mounts": 1})
    assert bad.status_code == 422
    started = client.post(
        "/api/sweeps", json={"adaptive": {"budget_s": 30, "target_deg": None}, "mounts": 1}
    )
    assert started.status_code == 201, started.text
    job = wait_for_sweep(client, started.json()["id"])
    adaptive = job["adaptive"]
    assert adaptive["steps"] and adaptive["stopped"].startswith("budget spent")
    poses = client.get(f"/api/sweeps/{job['id']}/poses").json()
    assert len(poses) == job["poses_total"] == job["poses_done"]
    run = client.get(f"/api/runs/{job['run_id']}").json()
    assert run["poses_total"] == run["poses_done"] == job["poses_done"]  # as re-planned
    kinds = [d["kind"] for d in client.get(f"/api/runs/{job['run_id']}/documents").json()]
    assert kinds.count("replan") == len(adaptive["steps"])
    queued = client.post("/api/plans/optimize", json={"budget_s": 60})
    assert queued.status_code == 202, queued.text  # a job at once: no worker is held
    assert queued.json()["status"] in ("queued", "running")
    wait_for_job(client, queued.json()["id"])
    optimized = client.get(f"/api/plans/optimize/{queued.json()['id']}").json()
    assert optimized["status"] == "completed" and optimized["progress"]["done"] == 100
    body = optimized["result"]
    assert body["check"]["duration_s"] <= 60 and body["seed_grid"]["poses"] == 1736
    too_short = client.post("/api/plans/optimize", json={"budget_s": 3}).json()
    wait_for_job(client, too_short["id"])
    failed = client.get(f"/api/plans/optimize/{too_short['id']}").json()
    assert failed["status"] == "failed" and "shortest budget" in failed["error"]
    sweep_job = client.get(f"/api/plans/optimize/{job['id']}")
    assert sweep_job.status_code == 404 and "not a plan optimization" in sweep_job.text
    listed = client.get("/api/jobs", params={"kind": "optimize", "status": "failed"}).json()
    assert [j["id"] for j in listed] == [too_short["id"]]
    neither = client.post("/api/plans/optimize", json={"mounts": 2})
    assert neither.status_code == 422 and "one of them" in neither.text


def test_a_live_row_without_a_magnetometer_is_strict_json_with_nulls() -> None:
    """A 6-axis IMU's missing readings go out as null, not NaN (no JSON parser but Python's
    takes NaN; the console's would drop the whole batch)."""
    from imulab.devices.interfaces import ImuSample
    from imulab.server.live_view import LiveSample

    nan = float("nan")
    sample = ImuSample(1.5, (0.0, 0.0, 1.0), (0.1, 0.2, 0.3), (nan, nan, nan), 25.0)
    row = json.loads(LiveSample(sample, None).row_json, parse_constant=_no_constant)
    assert row == [1.5, 0.0, 0.0, 1.0, 0.1, 0.2, 0.3, None, None, None]


def _no_constant(name: str) -> None:
    raise AssertionError(f"{name} is not JSON")
