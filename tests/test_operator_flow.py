"""The operator's flow the second time: the installed mount outlives a sweep, a reconnect and a
restart, and a sweep that starts on another mount asks for the remount first."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from imulab.data.sweep_csv import parse_sweep_csv
from imulab.server.app import create_app
from imulab.server.settings import ServerSettings
from tests.conftest import HUNG_S, local_client
from tests.test_api import connect

TIMEOUT_S = HUNG_S  # a limit for a hang, not a pace


def served(db: Path) -> TestClient:
    return local_client(create_app(ServerSettings(database=db, viser_port=None)))


@pytest.fixture
def db(tmp_path: Path) -> Path:
    return tmp_path / "db.sqlite"


@pytest.fixture
def client(db: Path) -> Iterator[TestClient]:
    with served(db) as c:
        yield c


def until(client: TestClient, job_id: str, done: Any) -> dict[str, Any]:
    deadline = time.monotonic() + TIMEOUT_S
    while not done(job := client.get(f"/api/sweeps/{job_id}").json()):
        assert time.monotonic() < deadline, job
        time.sleep(0.02)
    return dict(job)


def sweep_through_remounts(client: TestClient, body: dict[str, Any]) -> tuple[str, list[int]]:
    """Run a sweep, confirming each remount it asks for; (run id, mounts asked for)."""
    job = client.post("/api/sweeps", json=body).json()
    asked: list[int] = []
    while (state := until(client, job["id"], lambda j: j["remount"] or j["exit_status"]))[
        "exit_status"
    ] is None:
        asked.append(state["remount"]["mount"])
        assert state["state"] == "waiting_remount"
        client.post(f"/api/sweeps/{job['id']}/remounted")
        until(client, job["id"], lambda j: j["remount"] is None or j["exit_status"])
    assert state["exit_status"] == "success", state
    return job["id"], asked


def fused_errors(client: TestClient, batches: int) -> list[float]:
    errors: list[float] = []
    with client.websocket_connect("/ws/live?max_hz=50") as live:
        for _ in range(batches):
            fused = live.receive_json().get("fused") or {}
            if "error_deg" in fused:
                errors.append(fused["error_deg"])
    return errors


def test_two_sweeps_in_a_row_keep_the_mount_and_the_fused_orientation(client: TestClient) -> None:
    connect(client, seed=13)
    first, asked = sweep_through_remounts(client, {"plan": "quick", "mounts": 2})
    assert asked == [1]
    assert client.get("/api/rig/mount").json() == {"mount": 1, "name": "quarter turn about tool x"}
    cal_id = client.post(f"/api/runs/{first}/fit", json={"method": "full"}).json()["id"]
    client.post(f"/api/calibrations/{cal_id}/activate")
    settled = fused_errors(client, 60)[-20:]  # the filter's start is past by then
    assert settled and max(settled) < 1.0

    # the second sweep starts on mount 0: it asks for that remount before its first pose
    job = client.post("/api/sweeps", json={"plan": "quick"}).json()
    waiting = until(client, job["id"], lambda j: j["remount"] is not None)
    assert waiting["remount"]["mount"] == 0 and waiting["poses_done"] == 0
    assert "is on mount 1" in waiting["remount"]["instruction"]
    client.post(f"/api/sweeps/{job['id']}/remounted")
    until(client, job["id"], lambda j: j["exit_status"] is not None)
    data = parse_sweep_csv(client.get(f"/api/runs/{job['id']}/csv").text)
    assert set(np.unique(data.mount)) == {0}  # labelled as the mount it was recorded on
    kinds = [d["kind"] for d in client.get(f"/api/runs/{job['id']}/documents").json()]
    assert kinds.index("remounted") < kinds.index("pose")
    assert client.get("/api/rig/mount").json()["mount"] == 0
    after = fused_errors(client, 60)[-20:]
    assert after and max(after) < 1.0  # the live view follows the installed mount


def test_the_installed_mount_outlives_a_reconnect_and_a_restart(db: Path) -> None:
    with served(db) as client:
        connect(client, seed=4)
        sweep_through_remounts(client, {"plan": "quick", "mounts": 2})
        connect(client, seed=4)  # a reconnect: the IMU has not moved
        assert client.get("/api/rigs").json()["connected"]["installed_mount"] == 1
    with served(db) as client:  # a restarted server on the same database
        connect(client, seed=4)
        assert client.get("/api/rig/mount").json()["mount"] == 1
        # a one-mount sweep asks to go back to mount 0, and nothing is recorded before it
        job = client.post("/api/sweeps", json={"plan": "quick"}).json()
        assert until(client, job["id"], lambda j: j["remount"])["remount"]["mount"] == 0
        client.delete(f"/api/sweeps/{job['id']}")


def gravity_direction(client: TestClient) -> np.ndarray:
    """The raw accelerometer's mean direction over a few live batches (the rig at rest)."""
    with client.websocket_connect("/ws/live?max_hz=50") as live:
        acc = [s[1:4] for _ in range(10) for s in live.receive_json()["samples"]]
    mean = np.mean(acc, axis=0)
    return np.asarray(mean / np.linalg.norm(mean))


def test_the_operator_declares_the_mount_by_hand(client: TestClient) -> None:
    connect(client, seed=6)
    flat = gravity_direction(client)
    assert client.post("/api/rig/mount", json={"mount": 1}).json()["mount"] == 1
    # the simulated IMU was put there: gravity turned a quarter turn in the sensor
    turned = gravity_direction(client)
    assert np.degrees(np.arccos(np.clip(flat @ turned, -1, 1))) > 45
    _, asked = sweep_through_remounts(client, {"plan": "quick", "mounts": 2})
    assert asked == [0, 1]  # the plan starts on mount 0: back there first, then on to 1
    bad = client.post("/api/rig/mount", json={"mount": 5})
    assert bad.status_code == 422 and "not one of rig" in bad.json()["detail"]
    running = client.post("/api/sweeps", json={"plan": "seed"}).json()
    refused = client.post("/api/rig/mount", json={"mount": 0})
    assert refused.status_code == 409
    client.delete(f"/api/sweeps/{running['id']}")


def test_a_failed_connect_keeps_the_rig_that_was_connected(client: TestClient) -> None:
    connect(client, seed=2)
    bad = client.post("/api/rig/connect", json={"kind": "real"})  # the config names no ports
    assert bad.status_code == 503 and "names no [ports]" in bad.json()["detail"]
    assert "connected again" in bad.json()["detail"]
    rig = client.get("/api/rigs").json()["connected"]
    assert rig["kind"] == "sim" and rig["seed"] == 2


def test_a_sweep_from_before_a_reconnect_still_answers(client: TestClient) -> None:
    connect(client, seed=2)
    job = client.post("/api/sweeps", json={"plan": "seed"}).json()
    until(client, job["id"], lambda j: j["poses_done"] >= 1)
    busy = client.post("/api/rig/connect", json={"kind": "sim"})  # refused while it runs…
    assert busy.status_code == 409
    client.delete(f"/api/sweeps/{job['id']}")
    until(client, job["id"], lambda j: j["exit_status"] is not None)
    connect(client, seed=3)  # …and fine once it has stopped
    old = client.get(f"/api/sweeps/{job['id']}")
    assert old.status_code == 200 and old.json()["exit_status"] == "aborted"
    assert len(client.get(f"/api/sweeps/{job['id']}/poses").json()) == 868
    steer = client.post(f"/api/sweeps/{job['id']}/resume")
    assert steer.status_code == 409 and "has ended" in steer.json()["detail"]
    assert client.get("/api/sweeps/run-nope").status_code == 404


def test_an_operator_rehearses_a_fault_on_the_simulated_rig(client: TestClient) -> None:
    connect(client, seed=5)
    faults = client.get("/api/rig/faults").json()
    assert "servo-silent" in faults["available"] and faults["active"] == []
    job = client.post("/api/sweeps", json={"plan": "quick"}).json()
    until(client, job["id"], lambda j: j["poses_done"] >= 2)
    assert client.post("/api/rig/faults", json={"fault": "imu-stalled"}).json()["active"] == [
        "imu-stalled"
    ]
    paused = until(client, job["id"], lambda j: j["state"] == "fault")
    assert "IMU stream stalled" in paused["fault"]
    assert client.delete("/api/rig/faults").json()["active"] == []
    client.post(f"/api/sweeps/{job['id']}/resume")
    done = until(client, job["id"], lambda j: j["exit_status"] is not None)
    assert done["exit_status"] == "success" and done["poses_done"] == 24
    bad = client.post("/api/rig/faults", json={"fault": "gremlins"})
    assert bad.status_code == 422 and "no fault 'gremlins'" in bad.json()["detail"]


def test_history_compares_only_what_both_calibrations_determined(rig_config: Any) -> None:
    from imulab.calibration.fit import fit
    from imulab.calibration.history import device_history
    from imulab.data.plans import PRESETS
    from tests.conftest import run_sim_sweep

    _, two = run_sim_sweep(rig_config, PRESETS["quick"].model_copy(update={"mounts": 2}), seed=9)
    _, one = run_sim_sweep(rig_config, PRESETS["quick"], seed=9, run_seed=1)  # interrupted
    first, second = (fit([d], "full", device="imu-9") for d in (two, one))
    rows = [
        {"id": f"cal-{i}", "run_id": f"run-{i}", "method": "full", "created": float(i)}
        for i in range(2)
    ]
    (group,) = device_history(zip(rows, (first, second), strict=True)).devices
    drift = group.drift
    # one mount leaves the accelerometer's z column at its prior: no drift to speak of
    assert drift["acc_scale_z"].determined is False and drift["acc_scale_z"].sigmas is None
    assert drift["acc_bias_x"].determined is True
    determined = [d.sigmas for d in drift.values() if d.sigmas is not None]
    assert determined and max(determined) < 5  # the same part: within a few σ


def test_a_fit_is_a_job_that_can_be_left_to_run(client: TestClient) -> None:
    connect(client, seed=7)
    run_id, _ = sweep_through_remounts(client, {"plan": "quick"})
    started = client.post(f"/api/runs/{run_id}/fit", json={"method": "seed", "wait": False})
    assert started.status_code == 202
    job = started.json()
    assert job["kind"] == "fit" and job["run_id"] == run_id
    deadline = time.monotonic() + TIMEOUT_S
    while (view := client.get(f"/api/jobs/{job['id']}").json())["status"] != "completed":
        assert view["status"] in ("queued", "running") and time.monotonic() < deadline, view
        time.sleep(0.02)
    assert view["progress"] == {"done": 1, "total": 1}
    cal_id = view["detail"]["calibration_id"]
    assert client.get(f"/api/calibrations/{cal_id}").status_code == 200
    docs = client.get(f"/api/jobs/{job['id']}/documents").json()
    assert docs[-1]["kind"] == "fit_stop" and docs[-1]["calibration_id"] == cal_id
    # a fit that fails is a job that says why, and the waiting form answers 422
    bad = client.post(f"/api/runs/{run_id}/fit", json={"method": "nope"})
    assert bad.status_code == 422 and "unknown method 'nope'" in bad.json()["detail"]
    failed = client.get("/api/jobs", params={"kind": "fit", "status": "failed"}).json()
    assert failed and "unknown method" in failed[0]["detail"]["error"]
