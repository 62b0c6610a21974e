"""DH forward kinematics of the seed rig, and the domain fact that drives the design."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from imulab.rig.config import RigConfig
from imulab.rig.kinematics import RigKinematics, dh_transform, mount_transform
from imulab.so3 import (
    angle_deg,
    compose_in_order,
    matrices_from_rotvecs,
    matrix_from_unit_wxyz,
    matrix_from_wxyz,
    rotvecs_from_matrices,
    wxyz_from_matrix,
    wxyz_from_one_matrix,
)

angles = st.floats(min_value=-360, max_value=360, allow_nan=False)


def test_zero_pose_matches_the_dh_table(rig_config: RigConfig) -> None:
    T = RigKinematics(rig_config).T_world_tool(0.0, 0.0)
    np.testing.assert_allclose(T[:3, 3], [0.0, 0.0, 0.41], atol=1e-12)
    # alpha = −90°: the tool's z axis (servo 2's axis) is horizontal, along world +y.
    np.testing.assert_allclose(T[:3, 2], [0.0, 1.0, 0.0], atol=1e-3)


def test_joint1_turns_about_world_z(rig_config: RigConfig) -> None:
    kin = RigKinematics(rig_config)
    T = kin.T_world_tool(90.0, 0.0)
    np.testing.assert_allclose(T[:3, 2], [-1.0, 0.0, 0.0], atol=1e-3)


@settings(max_examples=60, deadline=None)
@given(q1=angles, q2=angles)
def test_transforms_are_rigid(rig_config: RigConfig, q1: float, q2: float) -> None:
    R = RigKinematics(rig_config).T_world_tool(q1, q2)[:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) > 0


@settings(max_examples=40, deadline=None)
@given(q1=angles, q2=angles, other_q1=angles)
def test_gravity_in_the_imu_frame_ignores_joint1(
    rig_config: RigConfig, q1: float, q2: float, other_q1: float
) -> None:
    """Servo 1's axis is vertical: it never changes gravity's direction in the sensor."""
    kin = RigKinematics(rig_config)
    R_tool_imu = mount_transform(rig_config.mounts[0])[:3, :3]
    np.testing.assert_allclose(
        kin.up_in_imu(q1, q2, R_tool_imu), kin.up_in_imu(other_q1, q2, R_tool_imu), atol=1e-12
    )


def test_one_mount_sweeps_gravity_in_a_plane_two_mounts_do_not(rig_config: RigConfig) -> None:
    kin = RigKinematics(rig_config)
    q2s = np.arange(0, 301, 10.0)

    def ups(mount: int) -> np.ndarray:
        R = mount_transform(rig_config.mounts[mount])[:3, :3]
        return np.array([kin.up_in_imu(0.0, q2, R) for q2 in q2s])

    def thickness(points: np.ndarray) -> float:
        """Smallest singular value of the centred points: 0 when they lie in one plane."""
        return float(np.linalg.svd(points - points.mean(axis=0), compute_uv=False)[-1])

    one = ups(0)
    assert thickness(one) < 1e-9  # one plane (a circle; great up to alpha = −1.571 ≠ −π/2)
    assert thickness(np.vstack([one, ups(1)])) > 1.0  # two planes span the sphere


def test_dh_transform_composes_rotation_and_translation() -> None:
    from imulab.rig.config import DHLink

    T = dh_transform(np.pi / 2, DHLink(d_m=0.1, a_m=0.2, alpha_rad=0.0))
    np.testing.assert_allclose(T[:3, 3], [0.0, 0.2, 0.1], atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-180, 180, allow_nan=False), min_size=3, max_size=3))
def test_quaternion_of_a_rotation_is_unit_and_faithful(rpy: list[float]) -> None:
    from scipy.spatial.transform import Rotation

    R = Rotation.from_euler("xyz", rpy, degrees=True).as_matrix()
    w, x, y, z = wxyz_from_matrix(R)
    assert abs(w * w + x * x + y * y + z * z - 1) < 1e-12
    np.testing.assert_allclose(Rotation.from_quat([x, y, z, w]).as_matrix(), R, atol=1e-12)
    np.testing.assert_allclose(matrix_from_wxyz([w, x, y, z]), R, atol=1e-12)
    np.testing.assert_allclose(matrix_from_unit_wxyz(2 * w, 2 * x, 2 * y, 2 * z), R, atol=1e-12)
    # the closed-form angle is scipy's rotation vector's length, near 0° too
    for turn in (R, R @ Rotation.from_rotvec([1e-7, 0, 0]).as_matrix() @ R.T):
        expected = np.degrees(np.linalg.norm(Rotation.from_matrix(turn).as_rotvec()))
        assert angle_deg(turn) == pytest.approx(expected, rel=1e-9, abs=1e-12)
    stacked = wxyz_from_matrix(np.stack([R, R.T]))  # vectorised, scalar first
    assert stacked.shape == (2, 4) and abs(stacked[1, 0]) == pytest.approx(abs(w))  # R.T: w, -v


def test_the_vectorized_chain_is_the_per_pose_one_on_a_bent_rig(rig_config: RigConfig) -> None:
    """What scoring evaluates for every row at once equals the per-pose chain, with every
    build error and field the geometry can hold."""
    from imulab.rig.config import RigGeometry

    bent = RigGeometry(
        base_tilt_deg=[0.8, -0.5],
        servo2_axis_deg=[1.2, 0.7],
        joint_zero_deg=[2.0, -1.5],
        pot_gain=[1.01, 0.99],
        pot_harmonics_deg=[[0.3, -0.2, 0.1, 0.05], [-0.25, 0.15, 0.0, 0.1]],
        servo2_field_uT=[3.0, -2.0, 5.0],
        holding_field_uT=[0.5, 1.0, -0.7],
    )
    kin = RigKinematics(rig_config, bent)
    rng = np.random.default_rng(3)
    q = np.column_stack([rng.uniform(0, 270, 50), rng.uniform(0, 300, 50)])
    holding = rng.random(50) < 0.5
    R_level_tools = kin.R_level_tools(q)
    fields = kin.servo_fields_tool(q, holding)
    for k, (q1, q2) in enumerate(q):
        np.testing.assert_allclose(R_level_tools[k], kin.R_level_tool(q1, q2), atol=1e-12)
        field = kin.servo_field_tool(q1, q2, bool(holding[k]))
        np.testing.assert_allclose(fields[k], field, atol=1e-12)
    both = kin.tool_frames(q, holding)  # one pass down the chain, the same two answers
    np.testing.assert_array_equal(both[0], R_level_tools)
    np.testing.assert_array_equal(both[1], fields)


@pytest.mark.parametrize("n", [0, 1, 2, 7, 300])
def test_rotations_composed_in_pairs_are_the_ones_composed_one_by_one(n: int) -> None:
    steps_rad = np.random.default_rng(n).normal(scale=0.1, size=(n, 4, 3))  # 4 chains at once
    got = compose_in_order(matrices_from_rotvecs(steps_rad))
    for chain in range(4):
        one_by_one = Rotation.identity()
        for step in steps_rad[:, chain]:
            one_by_one = one_by_one * Rotation.from_rotvec(step)
        np.testing.assert_allclose(got[chain], one_by_one.as_matrix(), atol=1e-13)


def test_one_matrixs_quaternion_is_scipys_sign_and_all() -> None:
    turns = Rotation.random(500, random_state=4).as_matrix()
    half_turns = [np.diag(d) for d in ([1.0, -1, -1], [-1, 1, -1], [-1, -1, 1])]  # each pivot
    for R in [*turns, np.eye(3), *half_turns]:
        np.testing.assert_allclose(wxyz_from_one_matrix(R), wxyz_from_matrix(R), atol=1e-15)


@pytest.mark.parametrize("scale_rad", [0.0, 1e-9, 1e-4, 0.03, 1.0, 3.0])
def test_rotation_vectors_from_matrices_are_scipys(scale_rad: float) -> None:
    """From none and the simulated IMU's one-line turns (~1e-4 to 0.03 rad) to past 90°,
    where the skew part hands over to scipy."""
    phi = np.random.default_rng(3).normal(scale=scale_rad, size=(500, 3))
    R = Rotation.from_rotvec(phi).as_matrix()
    expected = Rotation.from_matrix(R).as_rotvec()
    np.testing.assert_allclose(rotvecs_from_matrices(R), expected, rtol=0, atol=1e-15)
