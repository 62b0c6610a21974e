"""Forward kinematics of the rig's DH chain and the IMU pose it implies.

Frames: `world` is the rig base (z up, along servo 1's axis); `tool` is the last DH frame
(z along servo 2's axis); `imu` is the IMU box frame of the current mount. Transforms are
4×4 homogeneous matrices named T_to_from, rotations R_to_from (R_world_tool maps tool-frame
vectors into the world frame).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from imulab.rig.config import DHLink, MountConfig, RigConfig

Mat = NDArray[np.float64]
UP_WORLD = np.array([0.0, 0.0, 1.0])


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


class RigKinematics:
    """Forward kinematics for a rig config; angles in DH degrees."""

    def __init__(self, config: RigConfig) -> None:
        self.config = config
        self.links = config.links

    def link_transforms(self, q1_deg: float, q2_deg: float) -> tuple[Mat, Mat]:
        """(T_world_link1, T_world_tool) for the joint angles."""
        q = np.radians([q1_deg, q2_deg])
        offsets = np.radians([link.theta_offset_deg for link in self.links])
        T_world_1 = dh_transform(q[0] + offsets[0], self.links[0])
        T_world_tool = T_world_1 @ dh_transform(q[1] + offsets[1], self.links[1])
        return T_world_1, T_world_tool

    def T_world_tool(self, q1_deg: float, q2_deg: float) -> Mat:
        """Tool pose in the world frame."""
        return self.link_transforms(q1_deg, q2_deg)[1]

    def T_world_imu(self, q1_deg: float, q2_deg: float, T_tool_imu: Mat) -> Mat:
        """IMU box pose in the world frame for a given mount transform."""
        return self.T_world_tool(q1_deg, q2_deg) @ T_tool_imu

    def joint_axes_world(self, q1_deg: float) -> tuple[Mat, Mat]:
        """Unit rotation axes of joint 1 and joint 2 in the world frame."""
        z0 = np.array([0.0, 0.0, 1.0])
        T_world_1 = self.link_transforms(q1_deg, 0.0)[0]
        return z0, T_world_1[:3, 2].copy()

    def up_in_imu(self, q1_deg: float, q2_deg: float, R_tool_imu: Mat) -> Mat:
        """World 'up' (what a still accelerometer reads, in g) in the IMU frame."""
        R_world_imu = self.T_world_tool(q1_deg, q2_deg)[:3, :3] @ R_tool_imu
        return R_world_imu.T @ UP_WORLD


def wxyz_from_matrix(R: Mat) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z) of a rotation matrix, as viser wants it."""
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return (float(w), float(x), float(y), float(z))
