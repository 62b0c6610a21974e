"""The simulator's physics, written from the datasheet's and the DH table's definitions, agrees
with the fit's model (the calibration contract, the rig's kinematics) on random parameters:
a convention error on either side shows here instead of passing every simulated test."""

from __future__ import annotations

import ast
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import imulab.devices.sim
from imulab.devices.sim.chain import BuiltChain
from imulab.devices.sim.error_model import ImuErrorModel
from imulab.devices.sim.rig import SimRig, mount_transform
from imulab.devices.sim.truth import truth_calibration
from imulab.rig.config import HARMONICS, DHLink, RigConfig, RigGeometry
from imulab.rig.kinematics import RigKinematics, chain_rotations, true_joints_rad
from imulab.rig.kinematics import mount_transform as fit_mount_transform

SIM_DIR = Path(imulab.devices.sim.__file__).parent


def _random_response(rng: np.random.Generator) -> np.ndarray:
    """A well-conditioned matrix far from the identity: any transposition or inversion slip
    moves the result by tens of percent."""
    return np.eye(3) + rng.uniform(-0.3, 0.3, (3, 3))


def _random_part(rng: np.random.Generator) -> ImuErrorModel:
    part = ImuErrorModel.draw(rng)
    return replace(
        part,
        acc_response=_random_response(rng),
        gyro_response=_random_response(rng),
        gyro_g_sensitivity_dps_per_g=rng.uniform(-2.0, 2.0, (3, 3)),
        mag_response=_random_response(rng),
        acc_thermal_g=rng.uniform(-1e-2, 1e-2, (3, 3)),  # three orders: c₁, c₂, c₃
        gyro_thermal_dps=rng.uniform(-0.1, 0.1, (2, 3)),
        thermal_ref_c=float(rng.uniform(15.0, 45.0)),
    )


@pytest.mark.parametrize("seed", range(4))
def test_the_contracts_apply_undoes_the_simulated_part(seed: int) -> None:
    rng = np.random.default_rng(seed)
    part = _random_part(rng)
    n = 40
    acc_true = rng.normal(size=(n, 3))
    omega_true = rng.normal(scale=100.0, size=(n, 3))
    field_true = rng.normal(scale=40.0, size=(n, 3))
    temp_c = rng.uniform(0.0, 70.0, n)
    raw_acc = part.clean_acc(acc_true, temp_c)
    raw_gyro = part.clean_gyro(omega_true, acc_true, temp_c)
    raw_mag = part.clean_mag(field_true)
    assert not np.allclose(raw_acc, acc_true, atol=0.05)  # the part is far from ideal
    acc, gyro, mag = truth_calibration(part).apply(raw_acc, raw_gyro, raw_mag, temp_c)
    np.testing.assert_allclose(acc, acc_true, atol=1e-12)
    np.testing.assert_allclose(gyro, omega_true, atol=1e-10)
    np.testing.assert_allclose(mag, field_true, atol=1e-10)
    # one sample at a time (the hand-held captures'), at the reference without a temperature
    one = part.clean_acc(acc_true[0])
    np.testing.assert_allclose(truth_calibration(part).accelerometer.apply(one), acc_true[0])


def _random_build(rng: np.random.Generator) -> RigGeometry:
    return RigGeometry(
        base_tilt_deg=rng.uniform(-5.0, 5.0, 2).tolist(),
        servo2_axis_deg=rng.uniform(-5.0, 5.0, 2).tolist(),
        joint_zero_deg=rng.uniform(-10.0, 10.0, 2).tolist(),
        pot_gain=rng.uniform(0.9, 1.1, 2).tolist(),
        pot_harmonics_deg=rng.uniform(-2.0, 2.0, (2, 2 * HARMONICS)).tolist(),
        servo2_field_uT=rng.uniform(-5.0, 5.0, 3).tolist(),
        servo1_field_uT=rng.uniform(-5.0, 5.0, 3).tolist(),
        holding_field_uT=rng.uniform(-2.0, 2.0, 3).tolist(),
    )


def _random_links(rng: np.random.Generator) -> list[DHLink]:
    return [
        DHLink(
            d_m=float(rng.uniform(-0.5, 0.5)),
            a_m=float(rng.uniform(-0.2, 0.2)),
            alpha_rad=float(rng.uniform(-np.pi, np.pi)),
            theta_offset_deg=float(rng.uniform(-90.0, 90.0)),
        )
        for _ in range(2)
    ]


@pytest.mark.parametrize("seed", range(4))
def test_the_built_chain_is_the_rig_kinematics_and_the_fits_chain(
    rig_config: RigConfig, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    build, links = _random_build(rng), _random_links(rng)
    config = rig_config.model_copy(update={"links": links})
    q_deg = rng.uniform(-180.0, 180.0, (25, 2))
    chain = BuiltChain(links, build)
    T_base_link1, T_base_tool = chain.transforms(q_deg)

    kinematics = RigKinematics(config, build)  # the server's and the scene's chain
    for k, (q1, q2) in enumerate(q_deg):
        T1, T_tool = kinematics.link_transforms(q1, q2)
        np.testing.assert_allclose(T_base_link1[k], T1, atol=1e-12)
        np.testing.assert_allclose(T_base_tool[k], T_tool, atol=1e-12)
    np.testing.assert_allclose(chain.R_level_base, kinematics.R_level_base, atol=1e-15)

    # the fit's (calibration/rig_model.py): the same true angles and rotations
    g = build
    q_true = true_joints_rad(
        q_deg, np.asarray(g.joint_zero_deg), np.asarray(g.pot_gain), np.asarray(g.pot_harmonics_deg)
    )
    np.testing.assert_allclose(chain.joint_angles_rad(q_deg), q_true, atol=1e-13)
    R1, R_tool = chain_rotations(q_true, links, np.asarray(g.servo2_axis_deg))
    np.testing.assert_allclose(T_base_link1[:, :3, :3], R1, atol=1e-12)
    np.testing.assert_allclose(T_base_tool[:, :3, :3], R_tool, atol=1e-12)
    for mount in config.mounts:
        np.testing.assert_allclose(mount_transform(mount), fit_mount_transform(mount), atol=1e-15)


def test_a_still_imu_reads_what_the_fits_rig_model_predicts(rig_config: RigConfig) -> None:
    """Gravity and the field in the box's frame at rest, by the simulator and by the rig's
    kinematics (what rig_model.py's up_tool and field_tool are built from)."""
    rng = np.random.default_rng(9)
    build = _random_build(rng)
    sim = rig_config.simulator.model_copy(update={"build": build})
    config = rig_config.model_copy(update={"simulator": sim})
    rig = SimRig(config, seed=4)
    kinematics = RigKinematics(config, build)
    j1, j2 = config.joints
    for mount, (q1, q2), torque in ((0, (40.0, 200.0), True), (1, (230.0, 35.0), False)):
        rig.remounted(mount)
        rig.servos.set_torque(j1.servo_id, True)
        rig.servos.set_torque(j2.servo_id, True)
        rig.servos.set_goals(
            {j1.servo_id: round(j1.unit_from_deg(q1)), j2.servo_id: round(j2.unit_from_deg(q2))}
        )
        rig.clock.sleep(5.0)
        rig.servos.set_torque(j2.servo_id, torque)
        t = rig.clock.now()
        acc, omega, field = rig.imu.truth_at(t)
        q_link = rig.true_joint_deg(t)
        R_tool_imu = rig.true_T_tool_imu[mount][:3, :3]
        np.testing.assert_allclose(acc, kinematics.up_in_imu(*q_link, R_tool_imu), atol=1e-12)
        np.testing.assert_allclose(omega, 0.0)
        R_level_imu = kinematics.R_level_tool(*q_link) @ R_tool_imu
        base = rig.field_world_uT + kinematics.R_level_base @ np.asarray(build.servo1_field_uT)
        servo2 = kinematics.servo_field_tool(*q_link, holding=torque)
        np.testing.assert_allclose(field, R_level_imu.T @ base + R_tool_imu.T @ servo2, atol=1e-12)


def test_only_the_scoring_module_imports_the_fits_model() -> None:
    """The physics never borrows the fit's code; truth.py builds the contract's types only to
    score fits against and to store a run's ground truth."""
    borrowed = {}
    for path in sorted(SIM_DIR.glob("*.py")):
        tree = ast.parse(path.read_text())
        names = {
            node.module
            for node in ast.walk(tree)
            if isinstance(node, ast.ImportFrom) and node.module is not None
        } | {a.name for node in ast.walk(tree) if isinstance(node, ast.Import) for a in node.names}
        fit_side = {
            n for n in names if n.startswith("imulab.calibration") or n == "imulab.rig.kinematics"
        }
        if fit_side:
            borrowed[path.name] = fit_side
    assert borrowed == {
        "truth.py": {
            "imulab.calibration.contract",
            "imulab.calibration.ground_truth",
            "imulab.rig.kinematics",
        }
    }
