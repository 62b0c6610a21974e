"""The rig as built, from its DH table's definition: where the IMU box truly is, for many
instants at once.

Written here from the definitions (DESIGN.md's DH table, `RigGeometry`'s fields), apart from
`imulab.rig.kinematics`, which the fit evaluates: a convention error in either then shows as
a disagreement between them (tests/test_sim_physics.py) instead of passing every simulated
test. Per link, standard DH with homogeneous 4×4 transforms:
    A_i = Rz(θ_i) Tz(d_i) Tx(a_i) Rx(α_i),   θ_i = q_i' + θ_offset_i
As built:
    q'          = zero + gain · q + Σₖ aₖ sin(k q) + bₖ cos(k q)   (q the link's angle, DH deg)
    T_base_link1 = A_1 · E,  E = Rx(ex) Ry(ey)                    (servo 2's axis error)
    T_base_tool  = T_base_link1 · A_2
    R_level_base = Rx(tx) Ry(ty)                                  (the table's tilt)
`level` has gravity along +z; positions in metres.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from imulab.rig.config import DHLink, RigGeometry

Arr = NDArray[np.float64]


def _homogeneous(n: int) -> Arr:
    return np.broadcast_to(np.eye(4), (n, 4, 4)).copy()


def rotation_about(axis: int, angle_rad: Arr) -> Arr:
    """(n, 4, 4) right-handed turns by `angle_rad` (n,) about x (0), y (1) or z (2)."""
    angle = np.atleast_1d(np.asarray(angle_rad, dtype=float))
    T = _homogeneous(len(angle))
    c, s = np.cos(angle), np.sin(angle)
    i, j = (axis + 1) % 3, (axis + 2) % 3
    T[:, i, i], T[:, i, j] = c, -s
    T[:, j, i], T[:, j, j] = s, c
    return T


def translation_along(axis: int, length_m: float, n: int) -> Arr:
    """(n, 4, 4) shifts by `length_m` along x (0), y (1) or z (2)."""
    T = _homogeneous(n)
    T[:, axis, 3] = length_m
    return T


def dh_link(theta_rad: Arr, link: DHLink) -> Arr:
    """(n, 4, 4) A = Rz(θ) Tz(d) Tx(a) Rx(α), composed as the definition reads; the part
    that does not turn, Tz(d) Tx(a) Rx(α), once (its entries are exact: d, a, cos α, sin α,
    so A is the same to the bit as the four products taken left to right)."""
    return rotation_about(2, theta_rad) @ _fixed_part(link.d_m, link.a_m, link.alpha_rad)


@lru_cache(maxsize=64)
def _fixed_part(d_m: float, a_m: float, alpha_rad: float) -> Arr:
    """Tz(d) Tx(a) Rx(α), 4×4 (read-only: shared by every call for the link)."""
    fixed = (
        translation_along(2, d_m, 1)
        @ translation_along(0, a_m, 1)
        @ rotation_about(0, np.array([alpha_rad]))
    )[0]
    fixed.flags.writeable = False
    return fixed


class BuiltChain:
    """The two-link chain as built: link angles (DH degrees) to the tool's pose."""

    def __init__(self, links: Sequence[DHLink], build: RigGeometry) -> None:
        self.links = tuple(links)
        self.zero_deg = np.asarray(build.joint_zero_deg, dtype=float)
        self.gain = np.asarray(build.pot_gain, dtype=float)
        self.harmonics_deg = np.asarray(build.pot_harmonics_deg, dtype=float)  # (2, 2H)
        ex, ey = np.radians(np.asarray(build.servo2_axis_deg, dtype=float))
        self.axis_error = rotation_about(0, np.array([ex])) @ rotation_about(1, np.array([ey]))
        tx, ty = np.radians(np.asarray(build.base_tilt_deg, dtype=float))
        tilt = rotation_about(0, np.array([tx])) @ rotation_about(1, np.array([ty]))
        self.R_level_base: Arr = tilt[0, :3, :3]

    def joint_angles_rad(self, q_deg: Arr) -> Arr:
        """(n, 2) the joints' true angles q' (rad) for the links' angles q (n, 2), DH deg."""
        q = np.radians(q_deg)
        true_deg = self.zero_deg + self.gain * np.degrees(q)
        for k in range(self.harmonics_deg.shape[1] // 2):
            a, b = self.harmonics_deg[:, 2 * k], self.harmonics_deg[:, 2 * k + 1]
            true_deg = true_deg + a * np.sin((k + 1) * q) + b * np.cos((k + 1) * q)
        return np.asarray(np.radians(true_deg), dtype=np.float64)

    def transforms(self, q_deg: Arr) -> tuple[Arr, Arr]:
        """(T_base_link1, T_base_tool), each (n, 4, 4), for the links' angles (n, 2), DH deg."""
        q = self.joint_angles_rad(q_deg)
        l1, l2 = self.links
        T_base_link1 = dh_link(q[:, 0] + np.radians(l1.theta_offset_deg), l1) @ self.axis_error
        T_base_tool = T_base_link1 @ dh_link(q[:, 1] + np.radians(l2.theta_offset_deg), l2)
        return T_base_link1, T_base_tool
