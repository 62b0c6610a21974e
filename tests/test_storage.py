"""SQLite storage: runs and documents as they come, CSV export, and surviving a crash."""

from __future__ import annotations

import io
import sqlite3
import subprocess
import sys
import time
import uuid
from contextlib import closing
from pathlib import Path

import numpy as np
import pytest

from imulab.acquisition.executor import SweepExecutor
from imulab.data.plans import PRESETS
from imulab.data.sweep_csv import parse_sweep_csv, write_rows
from imulab.devices.sim.rig import SimRig
from imulab.rig.config import RigConfig
from imulab.server.app import create_app
from imulab.server.settings import ServerSettings
from imulab.storage import NotFound, Owner, Storage
from tests.conftest import HUNG_S, local_client, run_sim_sweep


def test_a_run_is_stored_with_its_documents_and_truth(
    rig_config: RigConfig, tmp_path: Path
) -> None:
    storage = Storage(tmp_path / "db.sqlite")
    rig = SimRig(rig_config, seed=2)
    SweepExecutor(rig, rig_config, PRESETS["quick"], "run-a", storage, truth=rig.truth()).run()
    record = storage.run("run-a")
    assert record.status == "completed" and record.poses_done == 24 and record.has_truth
    # the description as the run's start stored it: an in-process rig's has no ports
    assert record.rig == rig.describe().as_json() and "ports" not in record.rig
    docs = storage.documents("run-a")
    assert [d["kind"] for d in docs][:2] == ["start", "pose"] and docs[-1]["kind"] == "stop"
    assert "rows" not in docs[1] and docs[1]["samples"] == 10
    truth = storage.truth("run-a")
    assert truth is not None
    assert truth == rig.truth()  # every part of it, as the simulator knows it
    assert truth.calibration.accelerometer.bias == rig.error_model.acc_bias_g.tolist()
    text = io.StringIO()
    write_rows(text, storage.rows("run-a"))
    data = parse_sweep_csv(text.getvalue())
    assert (data.pose >= 0).sum() == 240
    storage.close()


def test_unknown_ids_raise_not_found(tmp_path: Path) -> None:
    storage = Storage(tmp_path / "db.sqlite")
    with pytest.raises(NotFound):
        storage.run("nope")
    with pytest.raises(NotFound):
        storage.calibration_json("nope")
    storage.close()


CRASHING_SWEEP = """
import sys
from imulab.acquisition.executor import SweepExecutor
from imulab.data.plans import PRESETS
from imulab.storage import Storage
from imulab.devices.sim.rig import SimRig
from imulab.rig.config import load_rig_config
config = load_rig_config()
storage = Storage(sys.argv[1])
rig = SimRig(config, seed=0, speed=20.0)
SweepExecutor(rig, config, PRESETS["seed"], "run-crash", storage).run()
"""


def test_kill_9_mid_sweep_loses_at_most_the_pose_in_progress(tmp_path: Path) -> None:
    db = tmp_path / "db.sqlite"
    proc = subprocess.Popen([sys.executable, "-c", CRASHING_SWEEP, str(db)])
    try:
        deadline = time.monotonic() + HUNG_S
        while time.monotonic() < deadline:
            time.sleep(0.2)
            if db.exists():
                try:  # a plain reader: no start-up repair
                    with closing(sqlite3.connect(db)) as conn:
                        row = conn.execute("SELECT poses_done FROM runs").fetchone()
                except sqlite3.OperationalError:  # the schema is not there yet
                    continue
                if row and row[0] >= 5:
                    break
        proc.kill()
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    storage = Storage(db, Owner(rig="bench"))  # the next recorder: it repairs on start
    record = storage.run("run-crash")
    assert record.status == "interrupted" and record.poses_done >= 5
    poses = sorted({r.pose for r in storage.rows("run-crash") if r.pose >= 0})
    assert poses == list(range(record.poses_done))  # every committed pose is whole
    static_counts = [sum(1 for r in storage.rows("run-crash") if r.pose == p) for p in poses]
    assert set(static_counts) == {20}
    storage.close()


@pytest.fixture(params=["sqlite", "postgresql"])
def database(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    """Each storage test runs on a SQLite file and on a real PostgreSQL server."""
    if request.param == "sqlite":
        return str(tmp_path / "db.sqlite")
    url: str = request.getfixturevalue("postgres_url")
    return url


def test_every_database_keeps_a_run_its_documents_samples_and_calibrations(
    rig_config: RigConfig, database: str
) -> None:
    storage = Storage(database)
    rig = SimRig(rig_config, seed=4)
    run_id = f"run-{uuid.uuid4().hex[:8]}"  # the PostgreSQL database is shared by the session
    SweepExecutor(rig, rig_config, PRESETS["quick"], run_id, storage, truth=rig.truth()).run()
    record = storage.run(run_id)
    assert record.status == "completed" and record.poses_done == 24 and record.has_truth
    assert run_id in [r.id for r in storage.runs()]
    kinds = [d["kind"] for d in storage.documents(run_id)]
    assert kinds[0] == "start" and kinds.count("pose") == 24 and kinds[-1] == "stop"
    text = io.StringIO()
    write_rows(text, storage.rows(run_id))
    stored = parse_sweep_csv(text.getvalue())
    _, direct = run_sim_sweep(rig_config, PRESETS["quick"], seed=4)
    assert np.array_equal(stored.pose, direct.pose)  # recording order survives the round trip
    np.testing.assert_allclose(stored.acc_g, direct.acc_g, rtol=0, atol=1e-12)
    cal_id = storage.add_calibration(run_id, "seed", '{"x": 1}')
    assert storage.calibration_json(cal_id) == '{"x": 1}'
    assert [c.id for c in storage.calibrations(run_id)] == [cal_id]
    storage.close()
    # a stored file that is no calibration is named in History, which still answers
    with local_client(create_app(ServerSettings(database=database, viser_port=None))) as client:
        history = client.get("/api/history")
        assert history.status_code == 200, history.text
        assert cal_id in history.json()["unreadable"]


def test_jobs_are_stored_and_a_restart_fails_the_ones_left_running(database: str) -> None:
    storage = Storage(database)
    done, running = f"train-{uuid.uuid4().hex[:8]}", f"train-{uuid.uuid4().hex[:8]}"
    storage.save_job(done, "train", None, "running", {"epoch": 1})
    storage.save_job(done, "train", None, "completed", {"epoch": 9})
    storage.save_job(running, "train", None, "running", {"epoch": 3})
    with pytest.raises(ValueError, match="unknown job status"):
        storage.save_job(done, "train", None, "finished", {})
    storage.close()
    reopened = Storage(database, Owner(rig=f"rig-{uuid.uuid4().hex[:6]}"))  # a server starts
    assert reopened.job(done).status == "completed"
    assert reopened.job(done).detail == {"epoch": 9}
    left = reopened.job(running)
    assert left.status == "failed" and "server stopped" in left.detail["reason"]
    assert {done, running} <= {j.id for j in reopened.jobs(kind="train")}
    with pytest.raises(NotFound):
        reopened.job("nope")
    reopened.close()
