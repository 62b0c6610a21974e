"""The rig calibrated with the IMU (issue 17): its geometry and magnets against the
simulator's build, the IMU's calibration on a bent rig against a perfect one, the reported
σ over a spread of simulator settings, and the faults a rig config can hide."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from imulab.calibration.contract import Calibration
from imulab.calibration.fit import fit
from imulab.calibration.poses import FitError
from imulab.calibration.rig_report import drift
from imulab.data.plans import PRESETS, SweepPlan
from imulab.data.sweep_csv import SweepData
from imulab.devices.sim.rig import SimRig
from imulab.devices.sim.truth import (
    held_out_orientation_errors_deg,
    mag_scale_in_fit_gauge,
    rig_truth_in_fit_gauge,
    truth_in_fit_frame,
)
from imulab.rig.config import RigConfig, load_rig_config

from .conftest import run_sim_sweep
from .test_full_fit import MEDIUM

TWO_MOUNTS = MEDIUM.model_copy(update={"mounts": 2})
CHECKED = TWO_MOUNTS.model_copy(update={"torque_check": True})
# The tests of the `bent` fixture (one sweep and fit) on one worker; the others spread.
ON_THE_BENT_RIG = pytest.mark.xdist_group("rig_calibration_bent")


def simulated(config: RigConfig, **simulator: Any) -> RigConfig:
    """`config` whose simulated rig differs as `simulator` says (backlash, noise, …)."""
    return config.model_copy(update={"simulator": config.simulator.model_copy(update=simulator)})


def fitting(config: RigConfig, **fit_config: Any) -> RigConfig:
    return config.model_copy(update={"fit": config.fit.model_copy(update=fit_config)})


@pytest.fixture(scope="module")
def bracket() -> RigConfig:
    return load_rig_config("bracket-rig")


@pytest.fixture(scope="module")
def bent(bracket: RigConfig) -> tuple[SimRig, SweepData, Calibration]:
    """The bracket rig with the pots' own nonlinearity only (gear play against the motion,
    not the load, which the harmonics would take up too), torque-checked, two mounts."""
    config = simulated(bracket, backlash="motion")
    rig, data = run_sim_sweep(config, CHECKED, seed=61)
    return rig, data, fit([data], "full", rig=config)


def _z(fitted: Any, truth: Any, std: Any) -> np.ndarray:
    f, t, s = (np.ravel(np.asarray(v, dtype=float)) for v in (fitted, truth, std))
    fitted_mask = s > 0
    return (f - t)[fitted_mask] / s[fitted_mask]


@ON_THE_BENT_RIG
def test_the_rigs_geometry_and_magnets_are_recovered_within_three_sigma(
    bent: tuple[SimRig, SweepData, Calibration],
) -> None:
    rig, _, cal = bent
    report = cal.report
    assert report is not None and report.rig is not None
    found, std = report.rig.geometry, report.rig.std
    truth = rig_truth_in_fit_gauge(rig, torque_checked=True)
    for key in (
        "base_tilt_deg",
        "servo2_axis_deg",
        "pot_gain",
        "pot_harmonics_deg",
        "servo2_field_uT",
        "holding_field_uT",
    ):
        z = _z(getattr(found, key), getattr(truth, key), getattr(std, key))
        assert len(z) > 0 and np.abs(z).max() < 3.0, (key, z)
    assert report.rig.undetermined == [] and report.rig.holding_field_measured
    # in words, as a person reads them, with the build's figures
    words = " ".join(report.rig.words)
    assert "servo 2's axis is 0.50" in words and "off square" in words
    assert "the base is 0.50" in words and "off level" in words
    magnets = float(np.hypot(truth.servo2_field_uT[0], truth.servo2_field_uT[2]))
    assert f"servo 2's magnets add {magnets:.1f}" in words
    assert "its holding current" in words
    # the IMU's calibration holds the IMU's parameters only: no rig field in it
    assert "servo2" not in cal.to_json().split('"report"')[0]


def test_the_imu_on_a_bent_rig_is_as_good_as_on_a_perfect_one(bracket: RigConfig) -> None:
    perfect_config = load_rig_config()
    perfect, bent, nominal = [], [], []
    # two parts, each on a perfect rig and on the bracket rig (bench/bench_rig.py: more parts)
    for seed in (71, 72):
        rig, data = run_sim_sweep(perfect_config, TWO_MOUNTS, seed=seed)
        perfect.append(held_out_orientation_errors_deg(rig, fit([data], rig=perfect_config)))
        rig, data = run_sim_sweep(bracket, TWO_MOUNTS, seed=seed)
        bent.append(held_out_orientation_errors_deg(rig, fit([data], rig=bracket)))
        if seed == 71:  # the same sweep, the rig's chain taken as exact
            exact = fit([data], rig=fitting(bracket, rig_model=False))
            nominal.append(held_out_orientation_errors_deg(rig, exact))
            assert any("nominal chain as exact" in n for n in exact.report.notes)  # type: ignore[union-attr]

    def rms(errors: list[np.ndarray]) -> float:
        return float(np.sqrt(np.mean(np.concatenate(errors) ** 2)))

    assert rms(bent) <= 1.5 * rms(perfect), (rms(bent), rms(perfect))
    assert max(rms([e]) for e in bent) < 0.1  # degrees
    assert rms(nominal) > 20 * rms(bent)  # what the rig's magnets and tilt do unmodelled


# Each run: a rig config, what its simulator does differently, samples per pose.
SPREAD: list[tuple[str, dict[str, Any], int]] = [
    ("seed", {}, 20),
    ("seed", {"backlash": "load", "gear_play_deg": 0.3}, 20),
    ("seed", {"backlash": "random", "gear_play_deg": 0.3, "noise_scale": 3.0}, 10),
    ("seed", {"acc_step_g": 0.0005, "noise_scale": 0.5}, 40),
    ("bracket-rig", {"backlash": "random", "gear_play_deg": 0.3, "noise_scale": 2.0}, 20),
]


def _imu_z_scores(rig: SimRig, cal: Calibration, torque_checked: bool) -> dict[str, np.ndarray]:
    truth = truth_in_fit_frame(rig)
    d = cal.model_dump()
    gauge = mag_scale_in_fit_gauge(rig, torque_checked)  # the rig's own base-fixed field
    return {
        "acc bias": _z(cal.accelerometer.bias, truth.acc_bias, d["accelerometer"]["bias_std"]),
        "acc matrix": _z(
            cal.accelerometer.matrix, truth.acc_matrix, d["accelerometer"]["matrix_std"]
        ),
        "mag bias": _z(cal.magnetometer.bias, truth.mag_bias, d["magnetometer"]["bias_std"]),
        "mag matrix": _z(
            cal.magnetometer.matrix, gauge * truth.mag_matrix, d["magnetometer"]["matrix_std"]
        ),
        "gyro bias": _z(cal.gyroscope.bias, truth.gyro_bias, d["gyroscope"]["bias_std"]),
        "gyro matrix": _z(cal.gyroscope.matrix, truth.gyro_matrix, d["gyroscope"]["matrix_std"]),
    }


def test_errors_stay_within_the_reported_sigma_over_a_spread_of_simulator_settings() -> None:
    """Gear play against the motion, on the load's side and anywhere in it; noise from half
    to three times the datasheet's; a coarser accelerometer; 10 to 40 samples a pose."""
    pooled: dict[str, list[np.ndarray]] = {}
    for k, (name, simulator, samples) in enumerate(SPREAD):
        config = simulated(load_rig_config(name), **simulator)
        plan = TWO_MOUNTS.model_copy(update={"samples_per_pose": samples})
        rig, data = run_sim_sweep(config, plan, seed=80 + k)
        cal = fit([data], rig=config)
        for block, z in _imu_z_scores(rig, cal, torque_checked=False).items():
            assert np.abs(z).max() < 4.0, (name, simulator, block, z)
            pooled.setdefault(block, []).append(z)
    for block, runs in pooled.items():
        rms = float(np.sqrt(np.mean(np.concatenate(runs) ** 2)))
        # a consistent bias (issue 17.7: z up to 8.8 with χ² ≈ 1) shows here; so would a σ
        # inflated to be safe
        assert 0.4 < rms < 1.6, (block, rms)


def test_gear_play_on_the_loads_side_biased_the_accelerometer_until_the_pots_harmonics() -> None:
    """Issue 17.7's cause: a servo holding a weight rests its gear play on the weight's side,
    which changes sign with q2 — an error in q2 whose first harmonic the accelerometer's bias
    took up (χ²/dof stays near 1, so the σ never knew). The pots' harmonics model it."""
    config = simulated(load_rig_config(), backlash="load", gear_play_deg=0.3)
    rig, data = run_sim_sweep(config, TWO_MOUNTS, seed=41)
    truth = truth_in_fit_frame(rig)
    no_harmonics = config.fit.rig_priors.model_copy(update={"pot_harmonic_deg": 1e-6})
    z = {}
    for label, fit_config in (
        ("harmonics", config),
        ("no harmonics", fitting(config, rig_priors=no_harmonics)),
        ("nominal chain", fitting(config, rig_model=False)),
    ):
        cal = fit([data], rig=fit_config)
        z[label] = _z(cal.accelerometer.bias, truth.acc_bias, cal.accelerometer.bias_std)
        chi2 = cal.report.model_dump()["chi2_per_dof"]  # type: ignore[union-attr]
        assert chi2 < 1.3, (label, chi2)  # every model "fits"
    assert np.abs(z["harmonics"]).max() < 2.0, z
    assert z["no harmonics"][0] > 3.0 and z["nominal chain"][0] > 3.0, z


@ON_THE_BENT_RIG
def test_a_second_sweep_on_one_mount_takes_the_rig_from_its_last_calibration(
    bent: tuple[SimRig, SweepData, Calibration], bracket: RigConfig
) -> None:
    """With one mount servo 2's field along its axis is hard iron to the data; held at the
    rig's last (two-mount) calibration, the magnetometer's bias is the part's again."""
    rig, _, first = bent
    config = simulated(bracket, backlash="motion")
    _, again = run_sim_sweep(config, MEDIUM, seed=61, run_seed=5)  # the same part, one mount
    truth = truth_in_fit_frame(rig)
    alone = fit([again], rig=config)
    informed = fit([again], rig=config, rig_prior=first.report.rig)  # type: ignore[union-attr]
    for cal, held in ((alone, "0: the rig has no two-mount calibration yet"), (informed, "last")):
        assert any("servo 2's field along its own axis" in n and held in n
                   for n in cal.report.notes)  # type: ignore[union-attr]  # fmt: skip
    z_alone = _z(alone.magnetometer.bias, truth.mag_bias, alone.magnetometer.bias_std)
    z_informed = _z(informed.magnetometer.bias, truth.mag_bias, informed.magnetometer.bias_std)
    assert np.abs(z_alone).max() > 10  # the 4 µT of servo 2's axial field, in the bias
    assert np.abs(z_informed).max() < 3.0, z_informed
    # the rig's parameters this sweep cannot see stay where the last calibration put them
    report = informed.report.rig  # type: ignore[union-attr]
    assert report is not None and "rig servo 2 field z" in report.undetermined
    assert drift(first.report.rig, report) == []  # type: ignore[arg-type]


@ON_THE_BENT_RIG
def test_a_loosened_bracket_is_flagged_as_drift(
    bent: tuple[SimRig, SweepData, Calibration],
) -> None:
    previous = bent[2].report.rig  # type: ignore[union-attr]
    assert previous is not None
    axis = [previous.geometry.servo2_axis_deg[0] - 0.3, 0.0]
    loosened = previous.model_copy(
        update={"geometry": previous.geometry.model_copy(update={"servo2_axis_deg": axis})}
    )
    (note,) = drift(loosened, previous)
    assert "servo2 axis deg[0]" in note and "loosened bracket" in note


@pytest.mark.parametrize(
    ("fault", "named"),
    [
        ({"pot_gain": [1.0, -1.0]}, "joint q2 turns the other way"),
        ({"pot_gain": [-1.0, 1.0]}, "joint q1 turns the other way"),
        ({"servo2_axis_deg": [90.0, 0.0]}, "gravity barely turned in the IMU"),
    ],
)
def test_a_rig_far_from_its_config_gets_the_likely_fault_named(
    bracket: RigConfig, fault: dict[str, Any], named: str
) -> None:
    built = simulated(bracket, build=bracket.simulator.build.model_copy(update=fault))
    _, data = run_sim_sweep(built, PRESETS["quick"].model_copy(update={"mounts": 2}), seed=5)
    with pytest.raises(FitError, match=named):
        fit([data], rig=bracket)


def test_an_imu_box_mounted_a_quarter_turn_off_is_named(bracket: RigConfig) -> None:
    mounts = list(bracket.mounts)
    mounts[0] = mounts[0].model_copy(update={"rpy_deg": [0.0, 0.0, 90.0]})
    built = bracket.model_copy(update={"mounts": mounts})
    _, data = run_sim_sweep(built, PRESETS["quick"].model_copy(update={"mounts": 2}), seed=5)
    with pytest.raises(FitError, match=r"mount 0 \(flat\) sits a quarter turn"):
        fit([data], rig=bracket)


def test_the_simulators_rig_errors_are_off_unless_a_config_turns_them_on() -> None:
    seed = load_rig_config()
    assert seed.simulator.build == type(seed.simulator.build)()  # a perfect rig
    assert seed.simulator.backlash == "motion" and seed.simulator.noise_scale == 1.0
    plan: SweepPlan = PRESETS["quick"]
    rig, _ = run_sim_sweep(load_rig_config("bracket-rig"), plan, seed=1)
    assert rig.truth().rig.servo2_axis_deg == [0.5, -0.35]
