"""The `imulab` command end to end, and its exit codes for bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from imulab.acquisition.sweep_csv import read_sweep_csv
from imulab.calibration.contract import load_calibration
from imulab.cli import main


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
