"""What the command line says to an operator (issue 27, item 10): another tool's capture is
refused naming the import that reads it; a fit's printed residuals say which they are."""

from __future__ import annotations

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
