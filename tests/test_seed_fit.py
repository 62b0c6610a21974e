"""The seed method against the simulator's truth, and the fits' refusals of bad data."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from imulab.calibration.contract import CalibrationError, parse_calibration
from imulab.calibration.fit import fit
from imulab.calibration.poses import FitError
from imulab.data.plans import resolve_plan
from imulab.data.sweep_csv import SweepData
from imulab.devices.sim.rig import SimRig
from imulab.rig.config import RigConfig

from .conftest import run_sim_sweep, select_rows


def test_seed_fit_of_one_mount_recovers_the_in_plane_parameters(
    seed_sweep: tuple[SimRig, SweepData],
) -> None:
    rig, data = seed_sweep
    cal = fit([data], "seed")
    truth = rig.error_model
    bias = np.array(cal.accelerometer.bias)
    scale = np.diag(cal.accelerometer.matrix)
    # The diagonal model cannot absorb the ±2 % cross-axis terms, so it is good to a few mg
    # and a fraction of a percent on the two axes gravity sweeps, not to the noise.
    np.testing.assert_allclose(bias[:2], truth.acc_bias_g[:2], atol=0.006)
    np.testing.assert_allclose(scale[:2], np.diag(truth.acc_matrix)[:2], atol=0.006)
    assert scale[2] == 1.0  # not excited: kept at 1, as the thesis reports
    notes = cal.model_dump()["report"]["notes"]
    assert any("accelerometer z axis is not excited" in n for n in notes)
    np.testing.assert_allclose(cal.gyroscope.bias, truth.gyro_bias_dps, atol=0.05)
    np.testing.assert_allclose(cal.magnetometer.bias, truth.mag_bias_uT, atol=1.5)
    # the gravity norm residual is far above the 1.9 mg noise: the cost of the diagonal model
    report = cal.model_dump()["report"]
    assert 2.0 < report["accelerometer_norm_residual_mg_rms"] < 30.0
    std = np.array(cal.accelerometer.model_dump()["bias_std"])
    assert np.all(std[:2] > 0) and std[2] == 0


def test_seed_fit_of_two_mounts_fits_all_three_accelerometer_axes(rig_config: RigConfig) -> None:
    rig, data = run_sim_sweep(rig_config, resolve_plan("quick", mounts=2), seed=21)
    cal = fit([data], "seed")
    scale = np.diag(cal.accelerometer.matrix)
    np.testing.assert_allclose(scale, np.diag(rig.error_model.acc_matrix), atol=0.01)
    np.testing.assert_allclose(cal.accelerometer.bias, rig.error_model.acc_bias_g, atol=0.01)
    assert not cal.model_dump()["report"]["notes"]


def test_fit_output_follows_the_contract(quick_sweep: tuple[SimRig, SweepData]) -> None:
    _, data = quick_sweep
    cal = fit([data], "seed", [{"name": "quick.csv", "sha256": "0" * 64}])
    again = parse_calibration(cal.to_json())
    assert again.format == "imulab-calibration" and again.version == 1
    extra = again.model_dump()
    assert extra["method"] == "seed" and extra["sources"][0]["name"] == "quick.csv"
    assert extra["software"].startswith("imulab ")
    text = cal.to_json()
    for damaged, words in (
        (text[:-20], "cal.json is not JSON"),
        (text.replace('"imulab-calibration"', '"imu_tk"'), "not an imulab calibration"),
        (text.replace('"version": 1', '"version": 2'), "version 2 calibration; this imulab reads"),
        (text.replace('"gyroscope"', '"gyro"'), "does not follow the calibration contract"),
    ):
        with pytest.raises(CalibrationError, match=words):
            parse_calibration(damaged, "cal.json")


def test_a_single_pose_is_refused(quick_sweep: tuple[SimRig, SweepData]) -> None:
    _, data = quick_sweep
    with pytest.raises(FitError, match="1 distinct static pose"):
        fit([select_rows(data, data.pose == 0)], "seed")


def test_identical_poses_are_refused(quick_sweep: tuple[SimRig, SweepData]) -> None:
    _, data = quick_sweep
    # q1 changes nothing for gravity; keep the poses with one q2 value only.
    same_q2 = (data.pose >= 0) & (np.abs(data.q_cmd_deg[:, 1] - 60.0) < 1e-9)
    with pytest.raises(FitError, match="distinct static pose"):
        fit([select_rows(data, same_q2)], "seed")


def test_a_dead_magnetometer_channel_is_named(quick_sweep: tuple[SimRig, SweepData]) -> None:
    _, data = quick_sweep
    mag = data.mag_uT.copy()
    mag[:, 1] = 12.3
    dead = replace(data, mag_uT=mag)
    with pytest.raises(FitError, match="magnetometer channel\\(s\\) y never change"):
        fit([dead], "seed")


def test_only_moving_samples_and_unknown_methods(quick_sweep: tuple[SimRig, SweepData]) -> None:
    _, data = quick_sweep
    with pytest.raises(FitError, match="no static samples"):
        fit([select_rows(data, data.pose == -1)], "seed")
    with pytest.raises(FitError, match="unknown method 'magic'"):
        fit([data], "magic")
