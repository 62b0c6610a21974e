"""Exports (C header, imucal JSON) reproduce the calibration; imports and apply via the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from imulab.calibration.contract import Calibration
from imulab.calibration.fit import fit
from imulab.cli import main
from imulab.data.sweep_csv import SweepData, read_sweep_csv
from imulab.devices.sim.rig import SimRig
from imulab.interop.calibration_exports import c_header, imucal_json
from tests.conftest import compile_and_run_c

# Its module-scoped fixtures are built once: all its tests on one worker.
pytestmark = pytest.mark.xdist_group("interop")

RAW = np.array(
    [
        [0.11, -0.93, 0.27, 12.5, -3.25, 0.75, 31.0, -12.0, 44.0],
        [-0.5, 0.2, 0.84, -80.0, 2.0, 5.5, -5.0, 22.0, -30.0],
    ]
)


@pytest.fixture(scope="module")
def calibration(quick_sweep: tuple[SimRig, SweepData]) -> Calibration:
    return fit([quick_sweep[1]], "full")


def test_c_header_compiles_and_matches_python(calibration: Calibration, tmp_path: Path) -> None:
    rows = ",\n".join("{" + ", ".join(f"{v}f" for v in r) + "}" for r in RAW)
    out = compile_and_run_c(
        tmp_path,
        c_header(calibration),
        f"""
#include <stdio.h>
#include "imulab_calibration.h"
static const float RAW[{len(RAW)}][9] = {{{rows}}};
int main(void) {{
  for (int k = 0; k < {len(RAW)}; ++k) {{
    float acc[3], gyro[3], mag[3];
    imulab_calibrate(RAW[k], RAW[k] + 3, RAW[k] + 6, acc, gyro, mag);
    printf("%.7g %.7g %.7g %.7g %.7g %.7g %.7g %.7g %.7g\\n", acc[0], acc[1], acc[2],
           gyro[0], gyro[1], gyro[2], mag[0], mag[1], mag[2]);
  }}
  return 0;
}}
""",
    )
    from_c = np.array([[float(v) for v in line.split()] for line in out.splitlines()])
    acc, gyro, mag = calibration.apply(RAW[:, :3], RAW[:, 3:6], RAW[:, 6:])
    np.testing.assert_allclose(from_c, np.hstack([acc, gyro, mag]), rtol=1e-5, atol=1e-5)


def test_imucal_loads_the_export_and_calibrates_the_same(calibration: Calibration) -> None:
    from imucal import FerrarisCalibrationInfo

    info = FerrarisCalibrationInfo.from_json(imucal_json(calibration))
    acc_mps2, gyr = info.calibrate(RAW[:, :3] * 9.81, RAW[:, 3:6], "m/s^2", "deg/s")
    acc, gyro, _ = calibration.apply(RAW[:, :3], RAW[:, 3:6], RAW[:, 6:])
    np.testing.assert_allclose(acc_mps2 / 9.81, acc, atol=1e-9)
    np.testing.assert_allclose(gyr, gyro, atol=1e-9)


def _import_xsens(shared_data: Path, tmp_path: Path) -> Path:
    """imu_tk's Xsens capture as a sweep CSV, through the CLI."""
    folder, sweep = shared_data / "imu_tk_xsens", tmp_path / "xsens.csv"
    args = ["import", "imu-tk", str(folder / "xsens_acc.mat"), str(folder / "xsens_gyro.mat")]
    assert main([*args, "--out", str(sweep)]) == 0
    return sweep


def test_cli_import_fit_apply_export(shared_data: Path, tmp_path: Path) -> None:
    sweep = _import_xsens(shared_data, tmp_path)
    cal_path = tmp_path / "cal.json"
    assert main(["fit", str(sweep), "--method", "ellipsoid", "--out", str(cal_path)]) == 0
    calibrated = tmp_path / "calibrated.csv"
    assert main(["apply", str(cal_path), str(sweep), "--out", str(calibrated)]) == 0
    data = read_sweep_csv(calibrated)
    still = data.pose >= 0
    norm = np.linalg.norm(data.acc_g[still], axis=1)
    assert abs(np.mean(norm) - 1.0) < 1e-3 and np.std(norm) < 1e-3
    assert not data.has_magnetometer  # a 6-axis capture stays without magnetometer values
    header = tmp_path / "cal.h"
    assert main(["export", str(cal_path), "--format", "c-header", "--out", str(header)]) == 0
    assert "IMULAB_ACC_MATRIX[3][3]" in header.read_text()
    imucal_path = tmp_path / "imucal.json"
    assert main(["export", str(cal_path), "--format", "imucal", "--out", str(imucal_path)]) == 0
    assert json.loads(imucal_path.read_text())["cal_type"] == "Ferraris"


def test_full_and_seed_refuse_a_capture_without_magnetometer(
    shared_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sweep = _import_xsens(shared_data, tmp_path)
    assert main(["fit", str(sweep), "--out", str(tmp_path / "c.json")]) == 2
    assert "no magnetometer data" in capsys.readouterr().err
    assert not (tmp_path / "c.json").exists()


def test_import_errors_name_the_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "acc.mat"
    bad.write_text("1 2 3\n")
    assert main(["import", "imu-tk", str(bad), str(bad), "--out", str(tmp_path / "o.csv")]) == 2
    assert "must have 4 columns" in capsys.readouterr().err
    assert not (tmp_path / "o.csv").exists()
