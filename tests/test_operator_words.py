"""What the command line says to an operator (issue 27, item 10): another tool's capture is
refused naming the import that reads it; a fit's printed residuals say which they are."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from imulab.cli import main


def test_fit_of_an_imucal_session_points_to_its_import(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    session = tmp_path / "example_ferraris_session.csv"
    session.write_text("n_samples,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z\n0,0,0,9.81,0,0,0\n")
    assert main(["fit", str(session), "--out", str(tmp_path / "cal.json")]) == 2
    err = capsys.readouterr().err
    assert "is not a sweep CSV but an imucal session" in err and "imulab import imucal" in err
    assert not (tmp_path / "cal.json").exists()


def test_a_six_axis_fit_prints_no_magnetometer_figure_and_names_its_residual(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = tmp_path / "run.csv"
    assert main(["sweep", "--plan", "quick", "--seed", "2", "--out", str(run)]) == 0
    lines = run.read_text().splitlines()
    header = lines[0].split(",")
    mag = [header.index(c) for c in ("mx", "my", "mz")]
    six = [
        ",".join("" if i in mag else v for i, v in enumerate(line.split(","))) for line in lines[1:]
    ]
    (tmp_path / "six.csv").write_text("\n".join([lines[0], *six]) + "\n")
    capsys.readouterr()
    out = str(tmp_path / "cal.json")
    assert main(["fit", str(tmp_path / "six.csv"), "--method", "ellipsoid", "--out", out]) == 0
    err = capsys.readouterr().err
    assert "the norm residual of each pose's mean" in err and "accelerometer" in err
    assert (
        "nan" not in err and "magnetometer" not in err.split("RMS over the poses")[1].split("\n")[0]
    )


def test_the_cli_and_the_plan_page_give_the_plan_check_from_one_report(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from imulab.server.app import create_app
    from imulab.server.settings import ServerSettings

    from .conftest import local_client

    plan = {
        "name": "custom",
        "q1": {"start_deg": 0, "stop_deg": 270, "step_deg": 90},
        "q2": {"start_deg": 0, "stop_deg": 300, "step_deg": 75},
        "samples_per_pose": 20,
        "mounts": 2,
    }
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(plan))
    toml = tmp_path / "custom.toml"
    toml.write_text(
        "samples_per_pose = 20\nmounts = 2\n[q1]\nstart_deg = 0\nstop_deg = 270\nstep_deg = 90\n"
        "[q2]\nstart_deg = 0\nstop_deg = 300\nstep_deg = 75\n"
    )
    assert main(["plan", "check", str(toml), "--json"]) == 0
    cli = json.loads(capsys.readouterr().out)
    with local_client(create_app(ServerSettings(database=tmp_path / "db", viser_port=None))) as c:
        page = c.post("/api/plans/preview", json={"plan": plan}).json()["check"]
    assert page["duration_words"] == cli["duration_words"] and "at least" in cli["duration_words"]
    assert [(r["name"], r["unit"], r["determined"]) for r in page["rows"]] == [
        (r["name"], r["unit"], r["determined"]) for r in cli["rows"]
    ]
    for a, b in zip(page["rows"], cli["rows"], strict=True):
        assert a["std"] == pytest.approx(b["std"], rel=1e-9)
    names = {r["name"]: r for r in cli["rows"]}
    assert names["gyro bias"]["unit"] == "°/s" and names["acc bias x"]["unit"] == "g"
    assert names["mount 1 rotation x"]["unit"] == "rad" and names["field y"]["unit"] == "µT"
    assert all(r["unit"] for r in cli["rows"])  # every σ says its unit
    assert main(["plan", "check", str(toml)]) == 0
    text = capsys.readouterr().out
    assert cli["duration_words"] in text and "predicted held-out orientation error" in text
    assert "gyro bias" in text and "mount 1 rotation x" in text
