"""Jobs as resources (sweeps, fits, trainings) that outlive the server, and the rig page's
calls: servo health, jog within the joint limits, torque off."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from imulab.server.app import create_app
from imulab.server.settings import ServerSettings
from tests.conftest import HUNG_S, local_client
from tests.test_api import connect, wait_for_sweep


def app_on(db: Path) -> TestClient:
    return local_client(create_app(ServerSettings(database=db, viser_port=None)))


def wait_job(
    client: TestClient, job_id: str, status: str, timeout: float = HUNG_S
) -> dict[str, Any]:
    deadline = time.monotonic() + timeout
    while (job := client.get(f"/api/jobs/{job_id}").json())["status"] != status:
        assert time.monotonic() < deadline, f"{job_id} stayed {job['status']}, not {status}"
        time.sleep(0.02)
    return job


def test_sweeps_and_fits_are_jobs_with_status_progress_and_history(tmp_path: Path) -> None:
    with app_on(tmp_path / "db.sqlite") as client:
        connect(client, seed=5)
        sweep = client.post("/api/sweeps", json={"plan": "quick"}).json()
        assert sweep["kind"] == "sweep" and sweep["status"] in ("queued", "running")
        done = wait_for_sweep(client, sweep["id"])
        job = client.get(f"/api/jobs/{sweep['id']}").json()
        assert job["status"] == "completed" and job["progress"] == {"done": 24, "total": 24}
        kinds = [d["kind"] for d in client.get(f"/api/jobs/{sweep['id']}/documents").json()]
        assert kinds[0] == "start" and kinds.count("pose") == 24 and kinds[-1] == "stop"

        fitted = client.post(f"/api/runs/{done['run_id']}/fit", json={"method": "seed"}).json()
        fit_job = client.get(f"/api/jobs/{fitted['job_id']}").json()
        assert fit_job["kind"] == "fit" and fit_job["status"] == "completed"
        assert fit_job["detail"]["calibration_id"] == fitted["id"]
        assert client.post(f"/api/runs/{done['run_id']}/fit", json={"method": "x"}).status_code
        failed = client.get("/api/jobs", params={"kind": "fit", "status": "failed"}).json()
        assert len(failed) == 1 and "unknown" in failed[0]["detail"]["error"].lower()
        deleted = client.delete(f"/api/jobs/{fitted['job_id']}")
        assert deleted.status_code == 409 and "already ended" in deleted.text

        long = client.post("/api/sweeps", json={"plan": "seed"}).json()
        client.post(f"/api/sweeps/{long['id']}/pause")
        assert wait_job(client, long["id"], "paused")["detail"]["state"] == "paused"
        assert client.delete(f"/api/jobs/{long['id']}").status_code == 200
        wait_job(client, long["id"], "cancelled")
        listed = {j["id"]: j["status"] for j in client.get("/api/jobs").json()}
        assert listed[sweep["id"]] == "completed" and listed[long["id"]] == "cancelled"
        assert client.get("/api/jobs", params={"status": "finished"}).status_code == 422


def test_servo_health_jog_and_torque(tmp_path: Path) -> None:
    with app_on(tmp_path / "db.sqlite") as client:
        assert client.get("/api/rig/health").status_code == 409  # nothing connected
        connect(client)
        health = client.get("/api/rig/health").json()["joints"]
        assert [j["servo_id"] for j in health] == [1, 2]
        assert all(j["voltage_v"] == pytest.approx(12.0) for j in health)
        assert client.post("/api/rig/jog", json={"q1_deg": 120, "q2_deg": 200}).status_code == 200
        deadline = time.monotonic() + HUNG_S
        while True:
            q = [j["q_deg"] for j in client.get("/api/rig/health").json()["joints"]]
            if abs(q[0] - 120) < 0.6 and abs(q[1] - 200) < 0.6:
                break
            assert time.monotonic() < deadline, f"the rig stopped at {q}, not (120, 200)"
            time.sleep(0.05)
        held = client.get("/api/rig/health").json()["joints"][0]["temperature_c"]
        outside = client.post("/api/rig/jog", json={"q1_deg": 300, "q2_deg": 10})
        assert outside.status_code == 422 and "outside its limits" in outside.text
        assert client.post("/api/rig/torque", json={"enabled": False}).json() == {"torque": False}
        freed = client.get("/api/rig/health").json()["joints"]
        assert freed[0]["temperature_c"] < held and all(j["load"] == 0 for j in freed)
        sweep = client.post("/api/sweeps", json={"plan": "seed"}).json()
        busy = client.post("/api/rig/jog", json={"q1_deg": 10, "q2_deg": 10})
        assert busy.status_code == 409 and "sweep owns the rig" in busy.text
        client.delete(f"/api/jobs/{sweep['id']}")
        wait_for_sweep(client, sweep["id"])
        # a late status packet in 20: a sweep rides it out; the health counts what it asked
        assert client.post("/api/rig/faults", json={"fault": "servo-late"}).status_code == 200
        quick = client.post("/api/sweeps", json={"plan": "quick"}).json()
        assert wait_for_sweep(client, quick["id"])["exit_status"] == "success"
        stop = client.get(f"/api/runs/{quick['id']}/documents").json()[-1]
        health = client.get("/api/rig/health").json()
        assert stop["kind"] == "stop" and stop["servo_retries"] > 10
        assert sum(j["retries"] for j in health["joints"]) >= stop["servo_retries"]


def test_the_server_runs_on_postgresql(postgres_url: str) -> None:
    """The whole flow (sweep, fit, jobs, history) with the database a PostgreSQL URL."""
    settings = ServerSettings(database=postgres_url, viser_port=None)
    with local_client(create_app(settings)) as client:
        connect(client, seed=21)
        job = client.post("/api/sweeps", json={"plan": "quick"}).json()
        wait_for_sweep(client, job["id"])
        fitted = client.post(f"/api/runs/{job['id']}/fit", json={"method": "seed"})
        assert fitted.status_code == 201, fitted.text
        assert client.get(f"/api/jobs/{job['id']}").json()["status"] == "completed"
        assert client.get(f"/api/calibrations/{fitted.json()['id']}/diagnostics").status_code == 200
        history = client.get("/api/history")
        assert history.status_code == 200, history.text
        devices = {d["device"] for d in history.json()["devices"]}
        assert "sim-imu-21" in devices


def test_a_restart_reports_the_jobs_it_interrupted_as_failed(tmp_path: Path) -> None:
    """A server killed mid-job leaves 'running' records; the next one says what happened,
    through both the jobs and the trainings routes."""
    from imulab.storage import Storage

    db = tmp_path / "db.sqlite"
    before = Storage(db)
    before.save_job("run-x", "sweep", "run-x", "running", {"status": "running", "poses_done": 3})
    before.save_job("train-x", "train", "run-x", "running", {"id": "train-x", "status": "running"})
    before.close()  # as if killed: nothing finished them
    with app_on(db) as client:
        for job_id in ("run-x", "train-x"):
            job = client.get(f"/api/jobs/{job_id}").json()
            assert job["status"] == "failed", job
            assert "server stopped" in job["detail"]["reason"]
        assert client.get("/api/trainings/train-x").json()["status"] == "failed"
        assert [j["id"] for j in client.get("/api/jobs?status=running").json()] == []
