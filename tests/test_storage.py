"""SQLite storage: runs and documents as they come, CSV export, and surviving a crash."""

from __future__ import annotations

import io
import sqlite3
import subprocess
import sys
import time
from contextlib import closing
from pathlib import Path

import pytest

from imulab.acquisition.executor import SweepExecutor
from imulab.acquisition.plans import PRESETS
from imulab.acquisition.storage import NotFound, Storage
from imulab.acquisition.sweep_csv import parse_sweep_csv, write_rows
from imulab.devices.sim.rig import SimRig
from imulab.rig.config import RigConfig


def test_a_run_is_stored_with_its_documents_and_truth(
    rig_config: RigConfig, tmp_path: Path
) -> None:
    storage = Storage(tmp_path / "db.sqlite")
    rig = SimRig(rig_config, seed=2)
    SweepExecutor(rig, rig_config, PRESETS["quick"], "run-a", storage, truth=rig.truth()).run()
    record = storage.run("run-a")
    assert record.status == "completed" and record.poses_done == 24 and record.has_truth
    docs = storage.documents("run-a")
    assert [d["kind"] for d in docs][:2] == ["start", "pose"] and docs[-1]["kind"] == "stop"
    assert "rows" not in docs[1] and docs[1]["samples"] == 10
    truth = storage.truth("run-a")
    assert truth is not None
    assert truth["calibration"]["accelerometer"]["bias"] == rig.error_model.acc_bias_g.tolist()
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
from imulab.acquisition.plans import PRESETS
from imulab.acquisition.storage import Storage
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
        deadline = time.monotonic() + 30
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
    storage = Storage(db)
    record = storage.run("run-crash")
    assert record.status == "interrupted" and record.poses_done >= 5
    poses = sorted({r[2] for r in storage.rows("run-crash") if r[2] >= 0})  # type: ignore[operator]
    assert poses == list(range(record.poses_done))  # every committed pose is whole
    static_counts = [sum(1 for r in storage.rows("run-crash") if r[2] == p) for p in poses]
    assert set(static_counts) == {20}
    storage.close()
