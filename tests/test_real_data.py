"""Real sensors: imu_tk's Xsens capture and imucal's Ferraris session (../shared/data)."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest

from imulab.calibration.fit import fit
from imulab.data.sweep_csv import SweepData, parse_sweep_csv, write_rows
from imulab.interop.imu_tk import import_imu_tk
from imulab.interop.imucal import import_imucal

# Its module-scoped fixtures are built once: all its tests on one worker.
pytestmark = pytest.mark.xdist_group("real_data")

G_IMU_TK = 9.81744  # the gravity imu_tk used


def _as_sweep(rows: list[tuple[float | int | None, ...]]) -> SweepData:
    text = io.StringIO()
    write_rows(text, rows)
    return parse_sweep_csv(text.getvalue())


@pytest.fixture(scope="module")
def xsens(shared_data: Path) -> SweepData:
    folder = shared_data / "imu_tk_xsens"
    return _as_sweep(import_imu_tk(folder / "xsens_acc.mat", folder / "xsens_gyro.mat"))


def test_xsens_accelerometer_reaches_the_noise_as_imu_tk_does(xsens: SweepData) -> None:
    cal = fit([xsens], "ellipsoid")
    report = cal.model_dump()["report"]
    assert report["poses"] >= 36  # imu_tk found 38 still poses after the initial rest
    assert report["acc_norm_residual_mg_rms_per_sample"] <= 0.85  # imu_tk: 0.81 mg
    # ignoring misalignment, as the seed does, costs what the published figure says
    assert report["acc_norm_residual_mg_rms_per_sample_diagonal_model"] == pytest.approx(
        3.53, abs=0.15
    )
    bias_counts = np.array(cal.accelerometer.bias) * 4096 + 32768
    np.testing.assert_allclose(bias_counts, [33124.2, 33275.2, 32364.4], atol=1.5)
    counts_per_mps2 = 4096 / np.diag(cal.accelerometer.matrix) / G_IMU_TK
    np.testing.assert_allclose(counts_per_mps2, [414.46, 412.01, 414.65], rtol=2e-3)
    # the gyroscope from the hand rotations between the poses: consistent to a third of a
    # degree per rotation (no published reference for its matrix on this capture)
    assert report["gyro_transitions_used"] >= 30
    assert report["gyro_gravity_residual_deg_rms"] < 0.5


def test_imucal_session_agrees_with_imucals_ferraris_result(shared_data: Path) -> None:
    folder = shared_data / "imucal_example"
    data = _as_sweep(
        import_imucal(
            folder / "example_ferraris_session.csv",
            folder / "example_ferraris_session_list.json",
            102.4,
        )
    )
    cal = fit([data], "ellipsoid").model_dump()
    acc, gyro = cal["accelerometer"], cal["gyroscope"]
    # imucal's model is raw = K R x + b: its scale K is our matrix's inverse (diagonal here)
    K = 1 / np.diag(acc["matrix"])
    K_std = np.diag(acc["matrix_std"]) / np.diag(acc["matrix"]) ** 2
    published = {  # imucal 2.6.0, rounded as printed: half a last digit of rounding error
        "K": ([0.9967, 1.0024, 1.0234], 0.5e-4),
        "b_a": ([0.537, -0.616, 0.399], 0.5e-3),
        "b_g": ([-0.600, -0.370, 0.059], 0.5e-3),
    }
    ours = {
        "K": (K, K_std),
        "b_a": (np.array(acc["bias"]) * 9.81, np.array(acc["bias_std"]) * 9.81),
        "b_g": (np.array(gyro["bias"]), np.array(gyro["bias_std"])),
    }
    for name, (value, std) in ours.items():
        reference, rounding = published[name]
        tolerance = 3 * np.sqrt(std**2 + (rounding / np.sqrt(3)) ** 2)
        assert np.all(np.abs(value - reference) <= tolerance), (name, value, reference, tolerance)
