"""The `imulab` command end to end, and its exit codes for bad input."""

from __future__ import annotations

import json
import subprocess
import sys
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from imulab.calibration.contract import load_calibration
from imulab.cli import main
from imulab.data.sweep_csv import read_sweep_csv


def test_sweep_then_fit(tmp_path: Path) -> None:
    out = tmp_path / "run.csv"
    assert main(["sweep", "--rig", "sim", "--plan", "quick", "--seed", "4", "--out", str(out)]) == 0
    data = read_sweep_csv(out)
    assert len(np.unique(data.pose[data.pose >= 0])) == 24
    assert not (tmp_path / "run.csv.partial").exists()
    truth = json.loads((tmp_path / "run.truth.json").read_text())
    cal_path = tmp_path / "cal.json"
    assert main(["fit", str(out), "--method", "seed", "--out", str(cal_path)]) == 0
    cal = load_calibration(cal_path)
    np.testing.assert_allclose(
        cal.gyroscope.bias, truth["calibration"]["gyroscope"]["bias"], atol=0.1
    )
    assert cal.model_dump()["sources"][0]["name"] == "run.csv"


def test_two_mount_sweep_with_the_remount_done_by_the_simulator(tmp_path: Path) -> None:
    out = tmp_path / "two.csv"
    assert main(["sweep", "--plan", "quick", "--mounts", "2", "--out", str(out)]) == 0
    assert set(read_sweep_csv(out).mount) == {0, 1}


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ["sweep", "--rig", "robot", "--out", "x.csv"],
            "unknown rig 'robot'; available: emulated, real, sim",
        ),
        (["sweep", "--plan", "huge", "--out", "x.csv"], "neither a preset"),
        (["sweep", "--plan", "quick", "--mounts", "5", "--out", "x.csv"], "asks for 5 mounts"),
    ],
)
def test_bad_sweep_requests_exit_2_and_write_nothing(
    tmp_path: Path, args: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    args = [a if a != "x.csv" else str(tmp_path / "x.csv") for a in args]
    assert main(args) == 2
    assert message in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_fit_of_a_csv_missing_columns_keeps_the_old_calibration(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("t,mount,pose,ax,ay,az\n0,0,0,0,0,1\n")
    out = tmp_path / "cal.json"
    out.write_text("previous calibration")
    assert main(["fit", str(bad), "--out", str(out)]) == 2
    assert "missing column(s): q1_cmd, q2_cmd, q1, q2, gx" in capsys.readouterr().err
    assert out.read_text() == "previous calibration"


def test_the_installed_command_reports_errors_without_a_traceback(tmp_path: Path) -> None:
    exe = Path(sys.executable).with_name("imulab")
    result = subprocess.run(
        [str(exe), "fit", str(tmp_path / "none.csv"), "--out", "c.json"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 2
    assert "cannot read" in result.stderr and "Traceback" not in result.stderr


def test_serve_refuses_a_wide_bind_without_a_token(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["serve", "--host", "0.0.0.0", "--no-3d"]) == 2
    assert "refusing to listen on 0.0.0.0 without an access token" in capsys.readouterr().err


def test_fit_prints_the_quality_gates_and_names_the_device_the_sweep_recorded(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = tmp_path / "run.csv"
    assert (
        main(["sweep", "--plan", "quick", "--mounts", "2", "--seed", "8", "--out", str(run)]) == 0
    )
    meta = json.loads((tmp_path / "run.meta.json").read_text())
    assert meta["rig"]["device_id"] == "sim-imu-8" and meta["exit_status"] == "success"
    capsys.readouterr()
    for method in ("full", "seed", "ellipsoid"):
        out = tmp_path / f"{method}.json"
        assert main(["fit", str(run), "--method", method, "--out", str(out)]) == 0
        err = capsys.readouterr().err
        # two mounts of a simulated part: every method's accelerometer residuals are at the
        # noise (the gate's verdict, exactly)
        assert "quality gate, accelerometer: PASS" in err, err
        # the quick plan covers too little of the sphere for MotionCal's coverage gate
        assert "magnetometer: FAIL: coverage" in err and "sweep more poses" in err, err
        cal = json.loads(out.read_text())
        assert cal["device"] == "sim-imu-8"  # as a server fit of the same run would say
        assert set(cal["report"]["quality"]) == {"accelerometer", "gyroscope", "magnetometer"}
        assert "quality gate, gyroscope: " in err and "moves against the rig" in err, err


def test_a_rehearsed_fault_ends_a_cli_sweep_with_its_reason(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "f.csv"
    assert main(["sweep", "--plan", "quick", "--fault", "servo-silent@5", "--out", str(out)]) == 1
    assert "servo 2 does not answer" in capsys.readouterr().err
    data = read_sweep_csv(out)
    assert sorted(set(data.pose[data.pose >= 0])) == [0, 1, 2, 3, 4]  # the poses before it
    assert main(["sweep", "--fault", "gremlins", "--out", str(out)]) == 2
    assert "no fault 'gremlins'" in capsys.readouterr().err


def test_transient_faults_are_ridden_out_and_counted(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "t.csv"
    faults = ["--fault", "servo-late", "--fault", "imu-corrupt-line@3"]
    assert main(["sweep", "--plan", "quick", *faults, "--seed", "2", "--out", str(out)]) == 0
    said = capsys.readouterr().err
    link = json.loads((tmp_path / "t.meta.json").read_text())["link"]
    assert link["servo_retries"] > 10 and link["imu_corrupt_lines"] > 10
    assert f"rode out {link['servo_retries']} servo status packets" in said
    data = read_sweep_csv(out)
    assert sorted(set(data.pose[data.pose >= 0])) == list(range(24))  # every pose recorded
    # the skipped lines are gaps in the sensor time, not samples out of order
    assert np.all(np.diff(data.t) > 0)


def test_the_command_line_starts_without_the_heavy_libraries() -> None:
    """--version and --help import neither numpy, scipy, pydantic, SQLAlchemy nor torch: a
    command imports what it needs when it runs (bench/bench_cli_start.py times it)."""
    probe = (
        "import argparse, sys\n"
        "from imulab.cli import build_parser\n"
        "parser = build_parser()\n"
        "parser.format_help()\n"
        "sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))\n"
        "assert len(sub.choices) > 12\n"
        "for command in sub.choices.values():\n"
        "    command.format_help()\n"
        "heavy = ('numpy', 'scipy', 'pydantic', 'sqlalchemy', 'torch', 'fastapi', 'rosbags')\n"
        "print(sorted({m.split('.')[0] for m in sys.modules} & set(heavy)))\n"
    )
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]", done.stdout


def test_a_database_that_does_not_answer_is_one_line(tmp_path: Path) -> None:
    exe = Path(sys.executable).with_name("imulab")
    url = "postgresql+psycopg://lab:secret@127.0.0.1:1/imulab"
    result = subprocess.run(
        [str(exe), "serve", "--db", url, "--no-3d", "--rig", ""],
        capture_output=True,
        text=True,
        check=False,
        timeout=60,
    )
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "cannot open the database" in result.stderr and "secret" not in result.stderr


def test_serve_started_elsewhere_finds_the_built_console(tmp_path: Path) -> None:
    from tests.conftest import served_imulab

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    db = tmp_path / "db.sqlite"
    with served_imulab("--no-3d", "--rig", "", cwd=elsewhere, env={"IMULAB_DB": str(db)}) as (
        url,
        _,
    ):
        page = urllib.request.urlopen(url + "/", timeout=10).read().decode()
    assert "not built" not in page and "<script" in page
    assert db.is_file() and list(elsewhere.iterdir()) == []  # no var/ where it was started


def test_fit_writes_the_rigs_calibration_and_takes_it_as_the_next_prior(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = tmp_path / "run.csv"
    sweep = ["sweep", "--rig-config", "bracket-rig", "--plan", "quick", "--mounts", "2"]
    assert main([*sweep, "--seed", "5", "--out", str(run)]) == 0
    fit_args = ["fit", str(run), "--rig-config", "bracket-rig", "--method", "full"]
    first, rig_json = tmp_path / "cal.json", tmp_path / "rig.json"
    capsys.readouterr()
    assert main([*fit_args, "--out", str(first), "--rig-out", str(rig_json)]) == 0
    assert "rig: servo 2's axis is" in capsys.readouterr().err
    rig = json.loads(rig_json.read_text())
    assert rig["format"] == "imulab-rig-calibration" and "servo2_axis_deg" in rig["geometry"]
    assert rig == load_calibration(first).model_dump()["report"]["rig"]
    assert "servo2_field_uT" not in json.dumps(load_calibration(first).model_dump()["magnetometer"])

    # the same sweep again, the rig's calibration as its prior: what it knew is kept
    again = tmp_path / "again.json"
    assert main([*fit_args, "--out", str(again), "--rig-prior", str(rig_json)]) == 0
    std_first = rig["std"]["servo2_axis_deg"][0]
    std_again = load_calibration(again).model_dump()["report"]["rig"]["std"]["servo2_axis_deg"][0]
    assert 0 < std_again < std_first

    # a prior that is not a rig calibration, or a method that does not calibrate the rig:
    # exit 2, one line naming the problem, the calibration already written kept
    capsys.readouterr()
    first_text = first.read_text()
    (tmp_path / "bad.json").write_text('{"geometry": {"pot_gain": "steep"}}')
    assert main([*fit_args, "--out", str(first), "--rig-prior", str(tmp_path / "bad.json")]) == 2
    assert "bad.json is not an imulab rig calibration: geometry" in capsys.readouterr().err
    seed_rig = tmp_path / "seed-rig.json"
    assert main([*fit_args[:-1], "seed", "--out", str(first), "--rig-out", str(seed_rig)]) == 2
    assert "does not calibrate the rig" in capsys.readouterr().err
    assert first.read_text() == first_text and not seed_rig.exists()
