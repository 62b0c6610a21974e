"""The full method against the simulator's truth: errors within the reported uncertainty."""

from __future__ import annotations

import json
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from imulab.calibration.contract import Calibration
from imulab.calibration.fit import fit
from imulab.calibration.poses import FitError
from imulab.data.plans import GridAxis, SweepPlan
from imulab.data.sweep_csv import SweepData
from imulab.devices.sim.rig import SimRig
from imulab.devices.sim.truth import truth_in_fit_frame
from imulab.rig.config import RigConfig

from .conftest import run_sim_sweep, select_rows

# Its module-scoped fixtures are built once: all its tests on one worker.
pytestmark = pytest.mark.xdist_group("full_fit")

# 10 × 16 poses per mount: enough for every parameter, fast enough for the suite.
MEDIUM = SweepPlan(
    name="medium",
    q1=GridAxis(start_deg=0, stop_deg=270, step_deg=30),
    q2=GridAxis(start_deg=0, stop_deg=300, step_deg=20),
    samples_per_pose=20,
    settle_s=0.5,  # as the seed preset: the arm's ringing must die out below the gyro's noise
)


@pytest.fixture(scope="module")
def two_mounts(rig_config: RigConfig) -> tuple[SimRig, SweepData, Calibration]:
    rig, data = run_sim_sweep(rig_config, MEDIUM.model_copy(update={"mounts": 2}), seed=31)
    return rig, data, fit([data], "full", rig=rig_config)


def _z(fitted: Any, truth: np.ndarray, std: Any) -> np.ndarray:
    std = np.asarray(std, dtype=float)
    err = np.asarray(fitted, dtype=float) - truth
    return np.where(std > 0, err / np.where(std > 0, std, 1.0), 0.0)


def test_every_parameter_is_within_three_reported_sigma(
    two_mounts: tuple[SimRig, SweepData, Calibration],
) -> None:
    rig, _, cal = two_mounts
    truth = truth_in_fit_frame(rig)
    d = cal.model_dump()
    checks = {
        "acc bias": _z(cal.accelerometer.bias, truth.acc_bias, d["accelerometer"]["bias_std"]),
        "acc matrix": _z(
            cal.accelerometer.matrix, truth.acc_matrix, d["accelerometer"]["matrix_std"]
        ),
        "mag bias": _z(cal.magnetometer.bias, truth.mag_bias, d["magnetometer"]["bias_std"]),
        "mag matrix": _z(
            cal.magnetometer.matrix, truth.mag_matrix, d["magnetometer"]["matrix_std"]
        ),
        "gyro bias": _z(cal.gyroscope.bias, truth.gyro_bias, d["gyroscope"]["bias_std"]),
        "gyro matrix": _z(cal.gyroscope.matrix, truth.gyro_matrix, d["gyroscope"]["matrix_std"]),
        "g-sensitivity": _z(
            cal.gyroscope.g_sensitivity, truth.g_sensitivity, d["gyroscope"]["g_sensitivity_std"]
        ),
    }
    worst = {name: float(np.abs(z).max()) for name, z in checks.items()}
    assert max(worst.values()) < 3.0, worst
    # and the uncertainties are not inflated to get there: the z-scores look like N(0, 1)
    all_z = np.concatenate([z.ravel() for z in checks.values()])
    all_z = all_z[all_z != 0]
    assert 0.4 < np.sqrt(np.mean(all_z**2)) < 1.6


def test_the_full_model_reaches_the_noise_where_the_seed_model_cannot(
    two_mounts: tuple[SimRig, SweepData, Calibration],
    rig_config: RigConfig,
) -> None:
    rig, data, full = two_mounts
    seed = fit([data], "seed", rig=rig_config)
    full_mg = full.model_dump()["report"]["accelerometer_norm_residual_mg_rms"]
    seed_mg = seed.model_dump()["report"]["accelerometer_norm_residual_mg_rms"]
    pose_noise_mg = 1000 * rig.error_model.acc_noise_g * np.sqrt(np.pi / 2 / 20)
    assert full_mg < 1.5 * pose_noise_mg < seed_mg
    truth = truth_in_fit_frame(rig)
    full_err = np.abs(np.array(full.accelerometer.matrix) - truth.acc_matrix).max()
    assert full_err < 0.002


def test_mounts_and_field_are_recovered(two_mounts: tuple[SimRig, SweepData, Calibration]) -> None:
    rig, _, cal = two_mounts
    truth = truth_in_fit_frame(rig)
    d = cal.model_dump()
    for mount, R_true in zip(d["mounts"], truth.R_tool_imu, strict=True):
        R = np.array(mount["R_tool_imu"])
        angle = np.degrees(np.arccos(np.clip((np.trace(R.T @ R_true) - 1) / 2, -1, 1)))
        assert angle < 3 * max(mount["rotation_std_deg"]) + 0.01
    np.testing.assert_allclose(d["earth_field"]["world_uT"], rig.field_world_uT, atol=0.2)
    assert d["earth_field"]["dip_deg"] == pytest.approx(25.0, abs=0.5)


def test_quality_gates_and_observability_of_a_two_mount_session(
    two_mounts: tuple[SimRig, SweepData, Calibration],
) -> None:
    report = two_mounts[2].model_dump()["report"]
    assert report["quality"]["accelerometer"]["pass"] and report["quality"]["magnetometer"]["pass"]
    gyro = report["quality"]["gyroscope"]  # every move integrated against the rig's rotation
    assert gyro["pass"] and gyro["moves"] > 200 and gyro["reference"] == "rig"
    assert report["observability"]["accelerometer"]["undetermined"] == []
    assert report["observability"]["accelerometer"]["rank"] == 9
    assert report["gyro_moves_used"] > 200
    assert report["notes"] == []


def test_one_mount_keeps_the_out_of_plane_column_at_the_prior_and_says_so(
    rig_config: RigConfig,
) -> None:
    rig, data = run_sim_sweep(rig_config, MEDIUM, seed=32)
    cal = fit([data], "full", rig=rig_config)
    report = cal.model_dump()["report"]
    undetermined = report["observability"]["accelerometer"]["undetermined"]
    assert set(undetermined) == {"acc M[x,z]", "acc M[y,z]", "acc M[z,z]"}
    assert any("Remount the IMU as mount 1" in n for n in report["notes"])
    std = np.array(cal.model_dump()["accelerometer"]["matrix_std"])
    assert std[2, 2] == pytest.approx(0.03 / np.sqrt(3), rel=0.05)  # the datasheet's ±3 %
    truth = truth_in_fit_frame(rig)
    z = _z(cal.accelerometer.matrix, truth.acc_matrix, std)
    assert np.abs(z).max() < 3.0


def test_orientation_error_over_the_sphere_matches_the_reported_uncertainty(
    two_mounts: tuple[SimRig, SweepData, Calibration],
) -> None:
    """Calibrated gravity + field give orientation (TRIAD); score it on held-out
    orientations over the whole sphere against what the parameters' covariance predicts."""
    rig, _, cal = two_mounts
    truth = truth_in_fit_frame(rig)
    model = rig.error_model
    rng = np.random.default_rng(0)
    from scipy.spatial.transform import Rotation

    R_held_out = Rotation.random(500, random_state=rng).as_matrix()  # R_world_frame
    up, field_world = np.array([0.0, 0.0, 1.0]), rig.field_world_uT

    def triad(a: np.ndarray, m: np.ndarray) -> np.ndarray:
        z = a / np.linalg.norm(a, axis=1, keepdims=True)
        y = np.cross(z, m)
        y /= np.linalg.norm(y, axis=1, keepdims=True)
        return np.stack([np.cross(y, z), y, z], axis=2)  # R_frame_level

    a_frame = np.einsum("kji,j->ki", R_held_out, up)
    m_frame = np.einsum("kji,j->ki", R_held_out, field_world)
    # raw readings of those orientations, noise-free, through the true error model
    a_box = a_frame @ truth.Q_box_frame.T
    m_box = m_frame @ truth.Q_box_frame.T
    raw_a = np.linalg.solve(model.acc_matrix, a_box.T).T + model.acc_bias_g
    raw_m = np.linalg.solve(model.mag_matrix, m_box.T).T + model.mag_bias_uT
    acc, _, mag = cal.apply(raw_a, np.zeros_like(raw_a), raw_m)
    R_est, R_true = triad(acc, mag), triad(a_frame, m_frame)
    err = np.degrees(
        np.linalg.norm(
            Rotation.from_matrix(np.einsum("kji,kjl->kil", R_est, R_true)).as_rotvec(), axis=1
        )
    )
    rms = float(np.sqrt(np.mean(err**2)))
    # predicted: the acc/mag parameters' reported σ pushed through the same computation
    d = cal.model_dump()
    samples = []
    for _ in range(40):
        draw = cal.model_copy(deep=True)
        for sensor in ("accelerometer", "magnetometer"):
            block = getattr(draw, sensor)
            block.bias = list(np.array(block.bias) + rng.normal(0, d[sensor]["bias_std"]))
            block.matrix = (
                np.array(block.matrix) + rng.normal(0, d[sensor]["matrix_std"])
            ).tolist()
        a2, _, m2 = draw.apply(raw_a, np.zeros_like(raw_a), raw_m)
        e2 = np.linalg.norm(
            Rotation.from_matrix(np.einsum("kji,kjl->kil", triad(a2, m2), R_est)).as_rotvec(),
            axis=1,
        )
        samples.append(np.mean(np.degrees(e2) ** 2))
    predicted = float(np.sqrt(np.mean(samples)))
    assert rms < 0.1  # degrees: the calibration itself is not what limits orientation
    assert rms <= 1.5 * predicted, (rms, predicted)


def test_corrupted_serial_lines_do_not_move_the_fit(
    two_mounts: tuple[SimRig, SweepData, Calibration],
    rig_config: RigConfig,
) -> None:
    """One line in twenty garbled (a lost byte shifts a field): the trimmed pose means and
    the robust loss keep the calibration where the clean data put it."""
    _, data, clean = two_mounts
    rng = np.random.default_rng(5)
    acc, mag = data.acc_g.copy(), data.mag_uT.copy()
    bad = rng.random(len(data)) < 0.05
    acc[bad] *= rng.choice([-10.0, 10.0, 0.1], size=(bad.sum(), 1))
    mag[bad] += rng.normal(0, 200, (bad.sum(), 3))
    dirty = replace(data, acc_g=acc, mag_uT=mag, source="corrupted")
    cal = fit([dirty], "full", rig=rig_config)
    std = np.array(clean.model_dump()["accelerometer"]["matrix_std"])
    diff = np.abs(np.array(cal.accelerometer.matrix) - np.array(clean.accelerometer.matrix))
    assert np.all(diff <= 3 * std + 1e-9)
    np.testing.assert_allclose(cal.magnetometer.bias, clean.magnetometer.bias, atol=0.1)


def test_separate_sweep_files_fit_as_one_session(
    two_mounts: tuple[SimRig, SweepData, Calibration],
    rig_config: RigConfig,
) -> None:
    """Each file's mount 0 is the next physical mount: two one-mount files = one session."""
    _, data, joint = two_mounts

    def part(mount: int) -> SweepData:
        one = select_rows(data, data.mount == mount)
        return replace(
            one, mount=one.mount * 0, pose=np.where(one.pose >= 0, one.pose - mount * 160, -1)
        )

    cal = fit([part(0), part(1)], "full", rig=rig_config)
    np.testing.assert_allclose(cal.accelerometer.matrix, joint.accelerometer.matrix, atol=1e-6)
    assert cal.model_dump()["report"]["mounts"] == 2


def test_a_dead_channel_is_refused_by_every_method(
    two_mounts: tuple[SimRig, SweepData, Calibration],
    rig_config: RigConfig,
) -> None:
    _, data, _ = two_mounts
    gyro = data.gyro_dps.copy()
    gyro[:, 2] = 0.0
    dead = replace(data, gyro_dps=gyro, source="dead.csv")
    for method in ("full", "seed", "ellipsoid"):
        with pytest.raises(FitError, match="gyroscope channel\\(s\\) z never change"):
            fit([dead], method, rig=rig_config)


def test_a_stored_calibration_reads_and_writes_back_unchanged() -> None:
    """The JSON contract stays as it was: a full-method file written before the calibration's
    fields were typed (tests/data) parses into the typed model and is written back the same."""
    from pathlib import Path

    from imulab.calibration.contract import parse_calibration

    text = (Path(__file__).parent / "data" / "calibration_v1_full.json").read_text()
    cal = parse_calibration(text)
    assert json.loads(cal.to_json()) == json.loads(text)  # every field and value, none added
    assert cal.mounts is not None and [m.mount for m in cal.mounts] == [0, 1]
    assert cal.earth_field is not None and cal.report is not None and cal.noise is not None
    assert cal.report.quality is not None and cal.report.quality.accelerometer.pass_
    assert set(cal.mount_rotations()) == {0, 1}
