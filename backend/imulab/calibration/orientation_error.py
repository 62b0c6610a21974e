"""The orientation error a calibration's uncertainty predicts, the figure a planner minimises.

The held-out score (devices/sim/truth.held_out_orientation_errors_deg) turns random
orientations' noise-free readings through the true part and the fitted calibration into
TRIAD orientations. To first order in the calibration's errors δp (accelerometer bias and
upper-triangular matrix, magnetometer bias and matrix: the fit's first 21 parameters, in its
order) the orientation error of orientation k is G_k δp, so over orientations

    E[RMS²] = mean_k trace(G_k Σ G_kᵀ) = trace(A Σ),   A = mean_k G_kᵀ G_k

with Σ the fit's covariance of those parameters. G is taken at a nominal part (identity
matrices, zero biases) in the field the planner assumes.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

Arr = NDArray[np.float64]
IMU_PARAMETERS = 21  # acc bias 3, acc upper triangle 6, mag bias 3, mag matrix 9
TRIU = np.triu_indices(3)
UP = np.array([0.0, 0.0, 1.0])
STEP = 1e-6


def _triad(a: Arr, m: Arr) -> Arr:
    """(k, 3, 3) R_sensor_level: z along 'up' a, y across m."""
    z = a / np.linalg.norm(a, axis=1, keepdims=True)
    y = np.cross(z, m)
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    return np.stack([np.cross(y, z), y, z], axis=2)


def _calibrated(p: Arr, a: Arr, m: Arr) -> tuple[Arr, Arr]:
    """What a calibration with parameter errors p makes of the true readings a, m (the
    nominal part: raw = true)."""
    T = np.eye(3)
    T[TRIU] += p[3:9]
    M = np.eye(3) + p[12:21].reshape(3, 3)
    return (a - p[0:3]) @ T.T, (m - p[9:12]) @ M.T


def orientation_sensitivity(field_world_uT: Arr, n: int = 400, seed: int = 0) -> Arr:
    """A (21 × 21): mean over n random orientations of G_kᵀ G_k, G_k the TRIAD orientation
    error's (degrees) derivative in the calibration's parameters."""
    R = Rotation.random(n, random_state=np.random.default_rng(seed)).as_matrix()
    a = np.einsum("kji,j->ki", R, UP)
    m = np.einsum("kji,j->ki", R, field_world_uT)
    R0 = _triad(a, m)
    G = np.zeros((n, 3, IMU_PARAMETERS))
    for i in range(IMU_PARAMETERS):
        p = np.zeros(IMU_PARAMETERS)
        scale = np.linalg.norm(field_world_uT) if 9 <= i < 12 else 1.0
        p[i] = STEP * scale
        a1, m1 = _calibrated(p, a, m)
        R1 = _triad(a1, m1)
        rel = np.einsum("kji,kjl->kil", R1, R0)
        G[:, :, i] = np.degrees(Rotation.from_matrix(rel).as_rotvec()) / p[i]
    return np.einsum("kri,krj->ij", G, G) / n


def predicted_orientation_error_deg(cov: Arr, sensitivity: Arr) -> float:
    """RMS orientation error (deg) predicted from the covariance of the fit's first 21
    parameters (cov may be the whole fit's covariance: its leading block is taken)."""
    block = cov[:IMU_PARAMETERS, :IMU_PARAMETERS]
    return float(np.sqrt(max(float(np.trace(sensitivity @ block)), 0.0)))
