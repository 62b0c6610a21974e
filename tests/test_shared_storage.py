"""One lab, several rigs, one database: migrations that keep an existing database's rows,
servers that own their rig's runs and jobs, and runs refitted with the rig they came from."""

from __future__ import annotations

import json
import time
import urllib.request
from pathlib import Path
from typing import Any

import pytest
import sqlalchemy as sa
from alembic import command

from imulab.acquisition.executor import SweepExecutor
from imulab.data.plans import PRESETS
from imulab.devices.sim.rig import SimRig
from imulab.rig.config import RigConfig
from imulab.storage import Owner, Progress, Storage, StorageError, migrate
from imulab.storage.engine import database_url, make_engine

from .conftest import HUNG_S, served_imulab
from .postgres import fresh_database


@pytest.fixture(params=["sqlite", "postgresql"])
def empty_database(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    if request.param == "sqlite":
        return str(tmp_path / "db.sqlite")
    return fresh_database(request.getfixturevalue("postgres_url"))


def old_database(where: str) -> None:
    """A database as imulab made it before migrations: the first schema's tables, made
    directly (no alembic_version), with a run, its documents and samples, a calibration
    and two jobs in it."""
    engine = make_engine(database_url(where))
    config = migrate.alembic_config()
    with engine.begin() as conn:
        config.attributes["connection"] = conn
        command.upgrade(config, migrate.BASELINE)
        conn.execute(sa.text("DROP TABLE alembic_version"))
        conn.execute(
            sa.text(
                "INSERT INTO runs VALUES ('run-old', 1.0, 'completed', '', "
                '\'{"kind": "sim", "device_id": "sim-imu-3"}\', \'{"name": "quick"}\', '
                "NULL, 24, 24)"
            )
        )
        conn.execute(
            sa.text(
                "INSERT INTO documents VALUES ('run-old', 1, 'start', 1.0, '{\"kind\": \"start\"}')"
            )
        )
        for k in range(5):
            conn.execute(
                sa.text(
                    "INSERT INTO samples (run_id, t, mount, pose, ax, ay, az, gx, gy, gz, "
                    f"mx, my, mz) VALUES ('run-old', {k}, 0, 0, 0, 0, 1, 0, 0, 0, 20, 0, -10)"
                )
            )
        conn.execute(
            sa.text("INSERT INTO calibrations VALUES ('cal-old', 'run-old', 'seed', 2.0, '{}')")
        )
        detail = json.dumps({"poses_done": 24, "poses_total": 24, "status": "completed"})
        conn.execute(
            sa.text(
                "INSERT INTO jobs VALUES ('run-old', 'sweep', 'run-old', 'completed', 1, 2, :d)"
            ),
            {"d": detail},
        )
        conn.execute(
            sa.text(
                "INSERT INTO jobs VALUES ('train-old', 'train', 'run-old', 'running', 1, 2, :d)"
            ),
            {"d": json.dumps({"epoch": 7, "max_epochs": 100, "status": "running"})},
        )
    engine.dispose()


def test_an_existing_database_is_upgraded_in_place_without_losing_rows(
    empty_database: str,
) -> None:
    old_database(empty_database)
    storage = Storage(empty_database, Owner(rig="lab-rig"))  # a server starts on it
    assert migrate.current(storage.engine) == migrate.head()
    run = storage.run("run-old")
    assert run.status == "completed" and run.poses_done == 24
    assert run.device_id == "sim-imu-3"  # found in the run's description
    assert len(list(storage.rows("run-old"))) == 5
    assert [d["kind"] for d in storage.documents("run-old")] == ["start"]
    assert storage.calibration("cal-old").method == "seed"
    assert storage.mountings("run-old") == {}  # recorded before mountings were named
    sweep = storage.job("run-old")
    assert sweep.status == "completed" and sweep.progress == Progress(done=24, total=24)
    # a job left running by the old server, which had no owners: interrupted now
    assert storage.job("train-old").status == "failed"
    assert storage.job("train-old").progress == Progress(done=7, total=100)
    storage.close()
    again = Storage(empty_database)  # and a second start has nothing more to do
    assert migrate.current(again.engine) == migrate.head()
    assert again.run("run-old").poses_done == 24
    again.close()


def test_a_rigs_installed_mount_from_before_mountings_is_its_first_mounting(
    tmp_path: Path,
) -> None:
    where = str(tmp_path / "db.sqlite")
    engine = make_engine(database_url(where))
    config = migrate.alembic_config()
    with engine.begin() as conn:
        config.attributes["connection"] = conn
        command.upgrade(config, "0003")
        conn.execute(sa.text("INSERT INTO rig_state VALUES ('lab/sim', 1, 5.0)"))
    engine.dispose()
    storage = Storage(where, Owner(rig="lab"))
    assert storage.installed_mount("lab/sim") == 1
    with storage.engine.connect() as conn:
        assert conn.execute(sa.text("SELECT mountings FROM rig_state")).scalar() == 1
    storage.set_installed_mount("lab/sim", 0)  # a remount: the IMU's second mounting
    with storage.engine.connect() as conn:
        assert conn.execute(sa.text("SELECT mountings FROM rig_state")).scalar() == 2
    storage.close()


def test_a_server_marks_only_its_own_rigs_stale_runs(
    rig_config: RigConfig, empty_database: str
) -> None:
    a = Storage(empty_database, Owner(rig="rig-a"))
    SweepExecutor(SimRig(rig_config, seed=1), rig_config, PRESETS["quick"], "run-a", a).run()
    with a.engine.begin() as conn:  # rig A's run as if still recording
        conn.execute(sa.text("UPDATE runs SET status = 'running' WHERE id = 'run-a'"))
    b = Storage(empty_database, Owner(rig="rig-b"))  # another rig's server starts…
    assert b.run("run-a").status == "running" and not b.run("run-a").stale  # …A is alive
    with pytest.raises(StorageError, match="rig 'rig-a' is already served"):
        Storage(empty_database, Owner(rig="rig-a"))  # two live servers for one rig
    a.close()  # A says goodbye; its run left 'running' is now its rig's to repair
    assert b.run("run-a").status == "running"
    a2 = Storage(empty_database, Owner(rig="rig-a"))
    assert b.run("run-a").status == "interrupted"
    assert {r.rig_name for r in b.runs()} == {"rig-a"} and b.runs(rig="rig-b") == []
    a2.close()
    b.close()


def get(url: str) -> Any:
    with urllib.request.urlopen(url, timeout=30) as response:
        return json.loads(response.read())


def post(url: str, body: dict[str, Any]) -> Any:
    request = urllib.request.Request(
        url, data=json.dumps(body).encode(), headers={"Content-Type": "application/json"}
    )
    with urllib.request.urlopen(request, timeout=60) as response:
        return json.loads(response.read())


def test_two_servers_on_one_postgresql_one_sweeps_while_the_other_restarts(
    postgres_url: str, tmp_path: Path
) -> None:
    db = fresh_database(postgres_url)
    # rig B is built differently: its second mount is turned the other way
    other = tmp_path / "rig-b.toml"
    seed_toml = (Path(__file__).parents[1] / "backend/imulab/rig/configs/seed.toml").read_text()
    other.write_text(seed_toml.replace("rpy_deg = [90.0, 0.0, 0.0]", "rpy_deg = [-90.0, 0.0, 0.0]"))
    # a fast clock: A's sweep reaches the remount between its mounts at once and waits there,
    # its run active, while B comes and goes (a state held, not one caught in passing)
    common = ["--db", db, "--no-3d", "--rig", "sim", "--sim-speed", "1000"]
    rig_b = [*common, "--rig-name", "rig-b", "--rig-config", str(other)]
    with served_imulab(*common, "--rig-name", "rig-a") as (a, _):
        sweep = post(a + "/api/sweeps", {"plan": "quick", "mounts": 2})
        deadline = time.monotonic() + HUNG_S
        while (state := get(f"{a}/api/sweeps/{sweep['id']}"))["remount"] is None:
            assert time.monotonic() < deadline and state["exit_status"] is None, state
            time.sleep(0.05)
        run_on_a = get(f"{a}/api/runs/{sweep['id']}")
        assert run_on_a["status"] in ("running", "paused") and run_on_a["poses_done"] > 0
        with served_imulab(*rig_b) as (b, _):
            assert get(f"{b}/api/runs/{sweep['id']}") == run_on_a
        # B stopped; A's run is untouched, and B starts again while A still holds it
        with served_imulab(*rig_b) as (b, _):
            seen = get(f"{b}/api/runs/{sweep['id']}")
            assert seen == run_on_a and not seen["stale"]
            assert seen["rig_name"] == "rig-a"
            post(f"{a}/api/sweeps/{sweep['id']}/remounted", {})
            while (state := get(f"{a}/api/sweeps/{sweep['id']}"))["exit_status"] is None:
                assert time.monotonic() < deadline, state
                time.sleep(0.05)
            assert state["exit_status"] == "success"
            # B lists every rig's runs, filters them, and refits A's run with A's rig
            assert [r["id"] for r in get(f"{b}/api/runs?rig=rig-a")] == [sweep["id"]]
            assert get(f"{b}/api/runs?rig=rig-b") == []
            device = get(f"{b}/api/runs/{sweep['id']}")["device_id"]
            assert [r["id"] for r in get(f"{b}/api/runs?device={device}")] == [sweep["id"]]
            on_b = post(f"{b}/api/runs/{sweep['id']}/fit", {"method": "full"})["calibration"]
            on_a = post(f"{a}/api/runs/{sweep['id']}/fit", {"method": "full"})["calibration"]
            assert on_b["mounts"] == on_a["mounts"]  # the run's own kinematics, not B's
            jobs = get(f"{b}/api/jobs?kind=fit")
            assert {j["rig"] for j in jobs} == {"rig-a", "rig-b"}
            history = get(f"{b}/api/history")["devices"]
            assert {tuple(d["rigs"]) for d in history} == {("rig-a",)}
