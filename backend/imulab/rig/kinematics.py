"""Forward kinematics of the rig's DH chain, as built, and the IMU pose it implies.

Frames: `level` has gravity along +z; `base` is the DH chain's frame 0 (servo 1's axis along
z; the same as `level` on a level table); `link1` turns with servo 1 and carries servo 2;
`tool` is the last DH frame (z along servo 2's axis); `imu` is the IMU box frame of the
current mount. Transforms are 4×4 matrices named T_to_from, rotations R_to_from
(R_base_tool maps tool-frame vectors into the base frame).

A built rig differs from its config (`RigGeometry`): the base tilted, servo 2's axis not
square to servo 1's, the horns' zeros and the pots' gain and nonlinearity. With a geometry
the chain is R_base_tool = Rz(q1' + θ1) Rx(α1) E Rz(q2' + θ2) Rx(α2), E = Rx(ex) Ry(ey) the
axis error and q' = zero + gain·q + Σₖ aₖ sin(k q) + bₖ cos(k q) the true joint angle.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from imulab.rig.config import DHLink, MountConfig, RigConfig, RigGeometry
from imulab.so3 import rot_x, rot_y, rot_z, wxyz_from_one_matrix

Mat = NDArray[np.float64]
UP_WORLD = np.array([0.0, 0.0, 1.0])
PERFECT = RigGeometry()


def dh_transform(theta_rad: float, link: DHLink) -> Mat:
    """Standard DH link transform Rz(theta) Tz(d) Tx(a) Rx(alpha), 4×4."""
    ct, st = np.cos(theta_rad), np.sin(theta_rad)
    ca, sa = np.cos(link.alpha_rad), np.sin(link.alpha_rad)
    return np.array(
        [
            [ct, -st * ca, st * sa, link.a_m * ct],
            [st, ct * ca, -ct * sa, link.a_m * st],
            [0.0, sa, ca, link.d_m],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def mount_transform(mount: MountConfig) -> Mat:
    """T_tool_imu of a mount, 4×4."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", mount.rpy_deg, degrees=True).as_matrix()
    T[:3, 3] = mount.offset_m
    return T


# --- the chain, vectorized over poses: what the fit evaluates at every step ----------------
def true_joints_rad(q_deg: Mat, zero_deg: Mat, gain: Mat, harmonics_deg: Mat) -> Mat:
    """(k, 2) true joint angles (rad) from measured ones (deg): zero + gain·q + harmonics."""
    q = np.radians(q_deg)
    out = np.radians(zero_deg) + gain * q
    h = np.radians(harmonics_deg)  # (2, 2H): a1, b1, a2, b2, …
    for k in range(h.shape[1] // 2):
        out = out + h[:, 2 * k] * np.sin((k + 1) * q) + h[:, 2 * k + 1] * np.cos((k + 1) * q)
    return out


def chain_rotations(q_true_rad: Mat, links: list[DHLink], axis_deg: Mat) -> tuple[Mat, Mat]:
    """(R_base_link1, R_base_tool), each (k, 3, 3), for true joint angles (k, 2) in rad."""
    l1, l2 = links
    theta = np.radians([l1.theta_offset_deg, l2.theta_offset_deg])
    ex, ey = np.radians(axis_deg)
    fixed_1 = rot_x(np.array(l1.alpha_rad)) @ rot_x(np.array(ex)) @ rot_y(np.array(ey))
    R_base_link1 = rot_z(q_true_rad[:, 0] + theta[0]) @ fixed_1
    R_base_tool = R_base_link1 @ rot_z(q_true_rad[:, 1] + theta[1]) @ rot_x(np.array(l2.alpha_rad))
    return R_base_link1, R_base_tool


def level_from_base(tilt_deg: Mat) -> Mat:
    """R_level_base for a base tilted by Rx(x) Ry(y)."""
    tx, ty = np.radians(tilt_deg)
    return rot_x(np.array(tx)) @ rot_y(np.array(ty))


class RigKinematics:
    """Forward kinematics for a rig config as built (`geometry`; the nominal chain by
    default); angles in DH degrees, as the servos measure them."""

    def __init__(self, config: RigConfig, geometry: RigGeometry | None = None) -> None:
        self.config = config
        self.links = config.links
        self.geometry = geometry or PERFECT
        g = self.geometry
        self._zero = np.asarray(g.joint_zero_deg, dtype=float)
        self._gain = np.asarray(g.pot_gain, dtype=float)
        self._harmonics = np.asarray(g.pot_harmonics_deg, dtype=float)
        self._axis = np.asarray(g.servo2_axis_deg, dtype=float)
        self.R_level_base = level_from_base(np.asarray(g.base_tilt_deg, dtype=float))

    def true_joints_deg(self, q1_deg: float, q2_deg: float) -> tuple[float, float]:
        """The links' true angles for measured ones."""
        q = true_joints_rad(np.array([[q1_deg, q2_deg]]), self._zero, self._gain, self._harmonics)
        return float(np.degrees(q[0, 0])), float(np.degrees(q[0, 1]))

    def link_transforms(self, q1_deg: float, q2_deg: float) -> tuple[Mat, Mat]:
        """(T_base_link1, T_base_tool) for measured joint angles."""
        q = true_joints_rad(np.array([[q1_deg, q2_deg]]), self._zero, self._gain, self._harmonics)
        l1, l2 = self.links
        axis_error = np.eye(4)
        axis_error[:3, :3] = rot_x(np.radians(self._axis[0])) @ rot_y(np.radians(self._axis[1]))
        T_base_1 = dh_transform(q[0, 0] + np.radians(l1.theta_offset_deg), l1) @ axis_error
        T_base_tool = T_base_1 @ dh_transform(q[0, 1] + np.radians(l2.theta_offset_deg), l2)
        return T_base_1, T_base_tool

    def T_world_tool(self, q1_deg: float, q2_deg: float) -> Mat:
        """Tool pose in the base frame ('world' of the DH chain)."""
        return self.link_transforms(q1_deg, q2_deg)[1]

    def T_world_imu(self, q1_deg: float, q2_deg: float, T_tool_imu: Mat) -> Mat:
        """IMU box pose in the base frame for a given mount transform."""
        return self.T_world_tool(q1_deg, q2_deg) @ T_tool_imu

    def joint_axes_world(self, q1_deg: float) -> tuple[Mat, Mat]:
        """Unit rotation axes of joint 1 and joint 2 in the base frame."""
        z0 = np.array([0.0, 0.0, 1.0])
        T_world_1 = self.link_transforms(q1_deg, 0.0)[0]
        return z0, T_world_1[:3, 2].copy()

    def R_level_tool(self, q1_deg: float, q2_deg: float) -> Mat:
        """The tool's orientation in the level frame (gravity along +z): what an IMU's fused
        orientation is compared with."""
        return self.R_level_base @ self.T_world_tool(q1_deg, q2_deg)[:3, :3]

    def servo_field_tool(self, q1_deg: float, q2_deg: float, holding: bool = True) -> Mat:
        """Servo 2's field at the IMU in the tool frame, µT: its magnets, and its coils'
        while it holds (`holding`); both are fixed in link 1, so they turn with q2 here."""
        g = self.geometry
        field = np.asarray(g.servo2_field_uT, dtype=float)
        if holding:
            field = field + np.asarray(g.holding_field_uT, dtype=float)
        if not field.any():
            return np.zeros(3)
        T1, T_tool = self.link_transforms(q1_deg, q2_deg)
        return T_tool[:3, :3].T @ T1[:3, :3] @ field

    # --- the same, vectorized over rows of measured joint angles q_deg (k, 2) -------------
    def rotations(self, q_deg: Mat) -> tuple[Mat, Mat]:
        """(R_base_link1, R_base_tool), each (k, 3, 3), for measured angles (k, 2) in deg."""
        q = np.asarray(q_deg, dtype=float).reshape(-1, 2)
        q_true = true_joints_rad(q, self._zero, self._gain, self._harmonics)
        return chain_rotations(q_true, self.links, self._axis)

    def R_level_tools(self, q_deg: Mat) -> Mat:
        """(k, 3, 3) R_level_tool for every row of q_deg."""
        return self.R_level_base @ self.rotations(q_deg)[1]

    def servo_fields_tool(self, q_deg: Mat, holding: NDArray[np.bool_]) -> Mat:
        """(k, 3) servo_field_tool for every row of q_deg, holding or not per row."""
        return self._servo_fields_tool(*self.rotations(q_deg), holding)

    def tool_frames(self, q_deg: Mat, holding: NDArray[np.bool_]) -> tuple[Mat, Mat]:
        """(R_level_tools (k, 3, 3), servo_fields_tool (k, 3) µT) from one pass down the
        chain: for a caller that needs both at the same joint angles."""
        R_base_1, R_base_tool = self.rotations(q_deg)
        fields = self._servo_fields_tool(R_base_1, R_base_tool, holding)
        return self.R_level_base @ R_base_tool, fields

    def _servo_fields_tool(
        self, R_base_1: Mat, R_base_tool: Mat, holding: NDArray[np.bool_]
    ) -> Mat:
        g = self.geometry
        magnets = np.asarray(g.servo2_field_uT, dtype=float)
        coils = np.asarray(g.holding_field_uT, dtype=float)
        field_link1 = magnets + np.asarray(holding, dtype=float)[:, None] * coils
        R_tool_1 = np.einsum("kji,kjl->kil", R_base_tool, R_base_1)
        return np.einsum("kij,kj->ki", R_tool_1, field_link1)

    def up_in_imu(self, q1_deg: float, q2_deg: float, R_tool_imu: Mat) -> Mat:
        """Gravity's 'up' (what a still accelerometer reads, in g) in the IMU frame."""
        R_level_imu = self.R_level_base @ self.T_world_tool(q1_deg, q2_deg)[:3, :3] @ R_tool_imu
        return R_level_imu.T @ UP_WORLD


def wxyz_tuple(R: Mat) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z) of a rotation matrix, as viser wants it."""
    w, x, y, z = wxyz_from_one_matrix(R).tolist()
    return (w, x, y, z)
