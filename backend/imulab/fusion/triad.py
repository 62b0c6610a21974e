"""TRIAD: the rotation that takes two reference directions to two measured ones (the first
exactly, the second as nearly as the first allows)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Arr = NDArray[np.float64]


def _basis(v1: Arr, v2: Arr) -> Arr:
    """Orthonormal bases (..., 3, 3) with columns t1 ∥ v1, t2 ∥ v1 × v2, t3 = t1 × t2."""
    t1 = v1 / np.linalg.norm(v1, axis=-1, keepdims=True)
    t2 = np.cross(t1, v2)
    t2 = t2 / np.linalg.norm(t2, axis=-1, keepdims=True)
    return np.stack([t1, t2, np.cross(t1, t2)], axis=-1)


def triad(v1_body: Arr, v2_body: Arr, v1_world: Arr, v2_world: Arr) -> Arr:
    """R_world_body (..., 3, 3) from two vectors seen in the body (calibrated gravity and
    field, say) and the same two in the world; broadcasts over leading axes."""
    v1w = np.broadcast_to(v1_world, np.shape(v1_body))
    v2w = np.broadcast_to(v2_world, np.shape(v2_body))
    return _basis(v1w, v2w) @ np.swapaxes(_basis(v1_body, v2_body), -1, -2)


def north_frame_field(acc: Arr, mag: Arr) -> Arr:
    """The field (µT) in a frame with x magnetic north and z up, from one reading of
    gravity `acc` and the field `mag` in the sensor frame: the world frame without a rig."""
    up = acc / np.linalg.norm(acc)
    vertical = float(mag @ up)
    return np.array([float(np.linalg.norm(mag - vertical * up)), 0.0, vertical])
