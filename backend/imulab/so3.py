"""Rotation helpers every layer shares (SO(3)): axis rotations, the skew matrix and its
exponential, and quaternions scalar first (w, x, y, z), imulab's order everywhere, through
scipy's own `scalar_first` rather than reordering scipy's (x, y, z, w) by hand.

Matrices are `R_a_b`: they take vectors in frame b to frame a. Angles in radians unless a
name says `_deg`."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

Arr = NDArray[np.float64]


def _rot(a: Any, i: int) -> Arr:
    """Rotations (…, 3, 3) by angles `a` (rad, any shape) about axis i."""
    c, s = np.cos(a), np.sin(a)
    R = np.zeros((*np.shape(a), 3, 3))
    j, k = (i + 1) % 3, (i + 2) % 3
    R[..., i, i] = 1.0
    R[..., j, j], R[..., j, k] = c, -s
    R[..., k, j], R[..., k, k] = s, c
    return R


def rot_x(a: Any) -> Arr:
    return _rot(a, 0)


def rot_y(a: Any) -> Arr:
    return _rot(a, 1)


def rot_z(a: Any) -> Arr:
    return _rot(a, 2)


def skew(v: Arr) -> Arr:
    """[v]×: skew(v) @ u == cross(v, u)."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def exp_rotvec(phi: Arr) -> Arr:
    """Rodrigues: the rotation matrix of rotation vector `phi` (rad); first order below 1e-9."""
    angle = float(np.linalg.norm(phi))
    K = skew(phi)
    if angle < 1e-9:
        return np.eye(3) + K
    return np.eye(3) + np.sin(angle) / angle * K + (1 - np.cos(angle)) / angle**2 * (K @ K)


def wxyz_from_matrix(R: Arr) -> Arr:
    """Unit quaternions (…, 4), scalar first, of rotation matrices (…, 3, 3)."""
    return np.asarray(Rotation.from_matrix(R).as_quat(scalar_first=True), dtype=float)


def wxyz_from_one_matrix(R: Arr) -> Arr:
    """The unit quaternion (4,), scalar first, of one rotation matrix (3, 3): scipy's choice
    of pivot (the largest of the diagonal and the trace, so the same sign as
    `wxyz_from_matrix`), in plain Python, for per-sample paths where scipy's per-call
    overhead (~0.1 ms) dominates."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R.tolist()
    trace = r00 + r11 + r22
    pivot = max((r00, 0), (r11, 1), (r22, 2), (trace, 3))[1]
    if pivot == 0:
        x, y, z, w = 1 - trace + 2 * r00, r10 + r01, r20 + r02, r21 - r12
    elif pivot == 1:
        x, y, z, w = r01 + r10, 1 - trace + 2 * r11, r21 + r12, r02 - r20
    elif pivot == 2:
        x, y, z, w = r02 + r20, r12 + r21, 1 - trace + 2 * r22, r10 - r01
    else:
        x, y, z, w = r21 - r12, r02 - r20, r10 - r01, 1 + trace
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return np.array([w / n, x / n, y / n, z / n])


def matrix_from_wxyz(q: Any) -> Arr:
    """Rotation matrices (…, 3, 3) of quaternions (…, 4), scalar first (normalised first)."""
    return np.asarray(Rotation.from_quat(q, scalar_first=True).as_matrix(), dtype=float)


def matrix_from_unit_wxyz(w: float, x: float, y: float, z: float) -> Arr:
    """The rotation matrix (3, 3) of one quaternion, scalar first (normalised first): the
    closed form, for per-sample paths where scipy's per-call overhead (~0.2 ms) dominates."""
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def angle_deg(R: Arr) -> float:
    """The angle (deg, 0–180) of rotation matrix R (3, 3): atan2 of 2 sin θ (its skew part)
    over 2 cos θ (its trace less one), exact near 0° where arccos of the trace is not."""
    two_sin = math.hypot(R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1])
    two_cos = R[0, 0] + R[1, 1] + R[2, 2] - 1.0
    return math.degrees(math.atan2(two_sin, two_cos))


def rotvecs_from_matrices(R: Arr) -> Arr:
    """Rotation vectors (n, 3), rad, of rotation matrices (n, 3, 3), in one call: the skew
    part's axis at angle atan2(sin θ, cos θ) as `angle_deg` takes it (exact near 0); turns
    past 90°, where the skew part loses the axis's precision, go through scipy."""
    R = np.asarray(R, dtype=float)
    two_v = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], 1)
    two_sin = np.linalg.norm(two_v, axis=1)
    two_cos = R[:, 0, 0] + R[:, 1, 1] + R[:, 2, 2] - 1.0
    theta = np.arctan2(two_sin, two_cos)
    # θ / sin θ → 1 at 0; where sin θ is 0 the skew part is 0 too
    scale = np.divide(2.0 * theta, two_sin, out=np.ones_like(theta), where=two_sin > 0)
    out = two_v * (scale / 2.0)[:, None]
    wide = np.flatnonzero(two_cos < 0)
    if len(wide):
        out[wide] = Rotation.from_matrix(R[wide]).as_rotvec()
    return out


def matrices_from_rotvecs(phi: Arr) -> Arr:
    """Rotation matrices (…, 3, 3) of rotation vectors (…, 3), rad, in one call."""
    flat = np.asarray(phi, dtype=float).reshape(-1, 3)
    return np.asarray(Rotation.from_rotvec(flat).as_matrix()).reshape(*np.shape(phi)[:-1], 3, 3)


def compose_in_order(R_steps: Arr) -> Arr:
    """R_0 @ R_1 @ … @ R_{n-1} along the first axis of (n, …, 3, 3), for every trailing
    index at once: pairwise products in log₂ n batched rounds (matrix products associate),
    not n Python-level steps. n = 0 gives the identity."""
    R = np.asarray(R_steps, dtype=float)
    if len(R) == 0:
        return np.broadcast_to(np.eye(3), R.shape[1:]).copy()
    while len(R) > 1:
        if len(R) % 2:
            R = np.concatenate([R, np.broadcast_to(np.eye(3), (1, *R.shape[1:]))])
        R = R[0::2] @ R[1::2]
    return R[0]
