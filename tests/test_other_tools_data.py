"""Other people's captures in their own units: imu_tk's layout in counts or in SI units with
coarse Unix-epoch stamps, and e-compasses without a gyroscope, against the simulator's truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from imulab.calibration.fit import fit
from imulab.cli import main
from imulab.data.sweep_csv import COLUMNS, SweepData, read_sweep_csv, write_sweep_csv
from imulab.devices.sim.error_model import ImuErrorModel
from imulab.devices.sim.handheld import HandheldCapture, handheld_capture
from imulab.interop.imu_tk import read_imu_tk
from imulab.interop.units import G_MPS2, UnitsError, detect_units

# Its module-scoped fixtures are built once: all its tests on one worker.
pytestmark = pytest.mark.xdist_group("other_tools_data")

EPOCH_S = 1_734_000_000.0  # a ROS bag's stamps


def capture(seed: int, **kwargs: object) -> HandheldCapture:
    rng = np.random.default_rng(seed)
    return handheld_capture(ImuErrorModel.draw(rng), rng, **kwargs)  # type: ignore[arg-type]


def write_imu_tk(folder: Path, cap: HandheldCapture, acc_scale: float, gyro_scale: float) -> None:
    """imu_tk's two files as a ROS fork writes them: epoch stamps at 10 ms resolution (the
    100 Hz samples jitter, so stamps repeat and skip), values scaled to its units."""
    jitter = np.random.default_rng(0).uniform(-0.004, 0.004, len(cap.t))
    stamps = np.floor((EPOCH_S + cap.t + jitter) / 0.01) * 0.01
    for name, values in (("acc", cap.acc_g * acc_scale), ("gyro", cap.gyro_dps * gyro_scale)):
        table = np.column_stack([stamps, values])
        np.savetxt(folder / f"{name}.mat", table, fmt=["%.2f", "%.9g", "%.9g", "%.9g"])


@pytest.fixture(scope="module")
def handheld() -> HandheldCapture:
    return capture(21, shots=36)


@pytest.mark.parametrize(
    ("acc_scale", "gyro_scale", "units"),
    [(G_MPS2, np.pi / 180, ("m/s2", "rad/s")), (1.0, 1.0, ("g", "deg/s"))],
    ids=["SI (m/s², rad/s)", "g and deg/s"],
)
def test_an_imu_tk_capture_in_any_units_imports_and_fits_to_the_truth(
    handheld: HandheldCapture,
    tmp_path: Path,
    acc_scale: float,
    gyro_scale: float,
    units: tuple[str, str],
    capsys: pytest.CaptureFixture[str],
) -> None:
    write_imu_tk(tmp_path, handheld, acc_scale, gyro_scale)
    imported = read_imu_tk(tmp_path / "acc.mat", tmp_path / "gyro.mat")
    assert (imported.units.acc, imported.units.gyro) == units
    assert any("repeated: put on a uniform" in n for n in imported.notes)
    out = tmp_path / "run.csv"
    argv = ["import", "imu-tk", str(tmp_path / "acc.mat"), str(tmp_path / "gyro.mat")]
    assert main([*argv, "--out", str(out)]) == 0
    said = capsys.readouterr().err
    assert f"accelerometer {units[0]}, gyroscope {units[1]}" in said
    data = read_sweep_csv(out)
    poses = len(np.unique(data.pose[data.pose >= 0]))
    assert poses >= 30  # the shots, found whatever the stamps' resolution
    cal = fit([data], "ellipsoid")
    model = handheld.model
    # the part's truth (the ellipsoid method's frame is the accelerometer's: compare what is
    # frame-free: the bias, and the calibrated gravity's norm)
    np.testing.assert_allclose(cal.accelerometer.bias, model.acc_bias_g, atol=2e-3)
    np.testing.assert_allclose(cal.gyroscope.bias, model.gyro_bias_dps, atol=0.05)
    assert cal.model_dump()["report"]["acc_norm_residual_mg_rms_per_sample"] < 3.0


def test_the_xsens_counts_are_found_as_counts(shared_data: Path) -> None:
    folder = shared_data / "imu_tk_xsens"
    imported = read_imu_tk(folder / "xsens_acc.mat", folder / "xsens_gyro.mat")
    assert (imported.units.acc, imported.units.gyro) == ("counts", "counts")
    assert imported.notes[0].startswith("units: accelerometer counts")


def test_units_it_cannot_tell_are_refused_and_can_be_given(
    handheld: HandheldCapture, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    write_imu_tk(tmp_path, handheld, 100.0, 1.0)  # |a| = 100 at rest: no unit gives that
    with pytest.raises(UnitsError, match=r"at rest it reads \|a\| = 10\d\.\d"):
        read_imu_tk(tmp_path / "acc.mat", tmp_path / "gyro.mat")
    argv = ["import", "imu-tk", str(tmp_path / "acc.mat"), str(tmp_path / "gyro.mat")]
    assert main([*argv, "--out", str(tmp_path / "x.csv")]) == 2
    assert "give --units" in capsys.readouterr().err and not (tmp_path / "x.csv").exists()
    # a gyroscope that never turns cannot be told deg/s from rad/s
    still = capture(3, shots=4, move_s=0.01)
    flat = np.zeros_like(still.gyro_dps) + 0.01
    with pytest.raises(UnitsError, match="gyroscope's units"):
        detect_units(still.t, still.acc_g * G_MPS2, flat)
    write_imu_tk(tmp_path, handheld, G_MPS2, np.pi / 180)
    given = ["--units", "m/s2,rad/s", "--out", str(tmp_path / "y.csv")]
    assert main([*argv, *given]) == 0
    assert "(given)" in capsys.readouterr().err


# --- accelerometer + magnetometer parts (e-compasses): no gyroscope -----------------------
def compass_csv(path: Path, cap: HandheldCapture) -> None:
    """The capture as a sweep CSV, each held shot one pose, as an e-compass tool writes it."""
    shot = np.cumsum(np.diff(np.concatenate([[0], cap.still.astype(int)])) == 1) - 1
    pose = np.where(cap.still, shot, -1)
    data = SweepData.without_rig(cap.t, pose, cap.acc_g, cap.gyro_dps, "e-compass", cap.mag_uT)
    write_sweep_csv(path, data.rows())


def test_an_e_compass_without_a_gyroscope_is_calibrated(tmp_path: Path) -> None:
    cap = capture(33, shots=40, gyroscope=False)
    path = tmp_path / "compass.csv"
    compass_csv(path, cap)
    header = path.read_text().splitlines()[0].split(",")
    assert header == list(COLUMNS)
    data = read_sweep_csv(path)
    assert not data.has_gyroscope and data.has_magnetometer
    cal = fit([data], "ellipsoid")
    model = cal.model_dump()
    assert model["gyroscope"]["fitted"] is False
    np.testing.assert_array_equal(cal.gyroscope.matrix, np.eye(3))
    assert any("no gyroscope" in n for n in model["report"]["notes"])
    np.testing.assert_allclose(cal.accelerometer.bias, cap.model.acc_bias_g, atol=2e-3)
    np.testing.assert_allclose(cal.magnetometer.bias, cap.model.mag_bias_uT, atol=0.5)
    # accelerometer and magnetometer in one frame: the gravity–field angle, pose by pose, is
    # the site's (the simulated field is 25° below the horizon: 115° from "up")
    acc, _, mag = cal.apply(data.acc_g, data.gyro_dps, data.mag_uT)
    poses = np.unique(data.pose[data.pose >= 0])
    a = np.array([acc[data.pose == p].mean(axis=0) for p in poses])
    m = np.array([mag[data.pose == p].mean(axis=0) for p in poses])
    angle = np.degrees(
        np.arccos(np.sum(a * m, axis=1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(m, axis=1)))
    )
    field = np.array([26.9, -3.8, -12.7])
    truth = np.degrees(np.arccos(field[2] / np.linalg.norm(field)))
    assert np.std(angle) < 0.2 and abs(np.mean(angle) - truth) < 0.3
    # the CLI, and its gates, the same
    out = tmp_path / "cal.json"
    assert main(["fit", str(path), "--method", "ellipsoid", "--out", str(out)]) == 0


def test_gyroscope_columns_empty_on_some_rows_only_are_refused(tmp_path: Path) -> None:
    cap = capture(34, shots=8, gyroscope=True)
    gyro = cap.gyro_dps.copy()
    gyro[5] = np.nan
    data = SweepData.without_rig(cap.t, np.zeros(len(cap.t), dtype=np.int64), cap.acc_g, gyro, "x")
    path = tmp_path / "mixed.csv"
    write_sweep_csv(path, data.rows())
    with pytest.raises(ValueError, match="gyroscope columns are empty on some rows only"):
        read_sweep_csv(path)
