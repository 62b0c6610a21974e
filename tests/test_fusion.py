"""Sensor fusion scored against the rig's own orientation."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imulab.calibration.contract import Calibration, CalibrationError, identity_calibration
from imulab.calibration.fit import fit
from imulab.calibration.poses import FitError
from imulab.cli import main
from imulab.data.plans import resolve_plan
from imulab.data.sweep_csv import SweepData, write_sweep_csv
from imulab.devices.sim.truth import HELD_OUT_PLAN
from imulab.fusion.mahony import MahonyFilter, MahonyGains
from imulab.fusion.scoring import fuse, orientation_errors, score
from imulab.rig.config import RigConfig
from imulab.rig.kinematics import RigKinematics

from .conftest import run_sim_sweep
from .test_full_fit import MEDIUM

# Its module-scoped fixtures are built once: all its tests on one worker.
pytestmark = pytest.mark.xdist_group("fusion")


@pytest.fixture(scope="module")
def session(rig_config: RigConfig) -> tuple[SweepData, Calibration, Calibration]:
    _, data = run_sim_sweep(rig_config, MEDIUM.model_copy(update={"mounts": 2}), seed=61)
    return data, fit([data], "full", rig=rig_config), fit([data], "seed", rig=rig_config)


def test_fused_orientation_is_near_the_rigs_and_calibration_is_what_gets_it_there(
    session: tuple[SweepData, Calibration, Calibration], rig_config: RigConfig
) -> None:
    data, full, seed = session
    report = score(
        {"raw": identity_calibration(), "seed": seed, "full": full}, full, data, rig_config
    )
    # the floor: the rig reference itself (0.12° joint noise, 0.07° gear play) and, static,
    # the magnetometer's heading noise averaged by the gyro; the robust filter (the default)
    # trades some of the Kalman filter's precision on clean motion (0.12°) for robustness
    assert report["full"].static.rms_deg < 0.5
    assert report["full"].moving.rms_deg < 1.5
    # its heading converges over its first seconds (9 s time constant) after each start
    assert report["full"].static.max_deg < 3.0
    for part in ("static", "moving"):
        full, seed, raw = (getattr(report[name], part).rms_deg for name in ("full", "seed", "raw"))
        assert full < seed < raw, (part, full, seed, raw)


def test_gyro_bias_is_tracked() -> None:
    field = np.array([26.9, -3.8, -12.7])
    R = Rotation.from_euler("xyz", [20, -35, 60], degrees=True).as_matrix()
    acc, mag = R.T @ [0.0, 0.0, 1.0], R.T @ field
    bias = np.array([0.5, -0.3, 0.8])
    filt = MahonyFilter(field, MahonyGains(kp=1.0, ki=0.1))
    for _ in range(6000):  # 60 s at 100 Hz, holding still with a biased gyro
        filt.update(bias, acc, mag, 0.01)
    np.testing.assert_allclose(filt.bias_dps, bias, atol=0.02)
    w, x, y, z = filt.q
    err = Rotation.from_quat([x, y, z, w]).as_matrix().T @ R
    assert np.degrees(np.linalg.norm(Rotation.from_matrix(err).as_rotvec())) < 0.1


def test_a_magnetic_disturbance_is_rejected(
    session: tuple[SweepData, Calibration, Calibration], rig_config: RigConfig
) -> None:
    whole, full, _ = session
    data = whole.select(whole.t < 40)  # the Python filter runs 20 s either side of the tool
    mounts, field = full.rig_frame("the test")
    kin = RigKinematics(rig_config, full.rig_geometry())
    mag = data.mag_uT.copy()
    window = (data.t > 20) & (data.t < 30)
    mag[window] += [40.0, 25.0, -10.0]  # a steel tool next to the rig for ten seconds
    disturbed = replace(data, mag_uT=mag)
    filt_err = orientation_errors(fuse(full, disturbed, field), disturbed, mounts, kin)
    trusting = MahonyGains(mag_norm_tolerance=10.0, mag_dip_tolerance_deg=180.0)
    naive_err = orientation_errors(fuse(full, disturbed, field, trusting), disturbed, mounts, kin)
    clean_err = orientation_errors(fuse(full, data, field), data, mounts, kin)
    # the gyro carries the heading through it: within a degree of the undisturbed run
    assert filt_err[window].max() < clean_err[window].max() + 1.0
    assert naive_err[window].max() > 3 * clean_err[window].max()


def test_bad_input(
    session: tuple[SweepData, Calibration, Calibration],
    rig_config: RigConfig,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    data, full, seed = session
    with pytest.raises(CalibrationError, match="needs a full-method calibration"):
        score({"seed": seed}, seed, data, rig_config)
    six_axis = SweepData.without_rig(data.t, data.pose, data.acc_g, data.gyro_dps, "6-axis")
    with pytest.raises(FitError, match="no magnetometer"):
        fuse(full, six_axis, np.array([27.0, 0.0, -13.0]))
    sweep = tmp_path / "s.csv"
    write_sweep_csv(sweep, data.rows())
    (tmp_path / "seed.json").write_text(seed.to_json())
    (tmp_path / "full.json").write_text(full.to_json())
    assert main(["orientation", str(sweep), "--calibration", str(tmp_path / "seed.json")]) == 2
    assert "full-method calibration" in capsys.readouterr().err
    assert (
        main(
            [
                "orientation",
                str(sweep),
                "--calibration",
                str(tmp_path / "full.json"),
                "--compare",
                str(tmp_path / "seed.json"),
                "--filter",  # the Python filters take a minute here; test_kalman scores "all"
                "robust",
            ]
        )
        == 0
    )
    table = capsys.readouterr().out
    assert "raw" in table and "seed" in table and "full" in table and "(robust)" in table


def test_a_calibration_of_another_imu_is_refused(
    session: tuple[SweepData, Calibration, Calibration], rig_config: RigConfig
) -> None:
    data, full, _ = session
    other = full.model_copy(deep=True)
    other.accelerometer.matrix = (np.array(other.accelerometer.matrix) * 1.2).tolist()
    with pytest.raises(FitError, match="belongs to another IMU"):
        score({"other": other}, other, data, rig_config)


def test_the_robust_filter_holds_the_rig_static_goal_on_held_out_motion(
    rig_config: RigConfig,
) -> None:
    """Issue 24 item 4: fused ≤ 0.3° static, ≤ 1° moving on the rig. The robust filter once held
    0.38–0.45° on such parts (the ESKF 0.14–0.15°; now 0.15–0.19°): each mount's first fast move
    tilted its start, every servo move's centripetal acceleration its gravity, and the heading
    followed the tilt."""
    _, sweep = run_sim_sweep(rig_config, resolve_plan("quick", 2), seed=1)
    cal = fit([sweep], "full", rig=rig_config)
    _, held = run_sim_sweep(rig_config, HELD_OUT_PLAN, seed=1, run_seed=101)
    result = score({"cal": cal}, cal, held, rig_config, kind="robust")["cal"]
    assert result.static.rms_deg is not None and result.moving.rms_deg is not None
    assert result.static.rms_deg < 0.3
    assert result.moving.rms_deg < 1.0
