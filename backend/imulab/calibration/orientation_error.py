"""The orientation error a calibration's uncertainty predicts, the figure a planner minimises.

The held-out score (devices/sim/truth.held_out_orientation_errors_deg) turns random
orientations' noise-free readings through the true part and the fitted calibration into
TRIAD orientations. To first order in the calibration's errors δp (accelerometer bias and
upper-triangular matrix, magnetometer bias and matrix: the fit's first 21 parameters, in its
order) the orientation error of orientation k is G_k δp, so over orientations

    E[RMS²] = mean_k trace(G_k Σ G_kᵀ) = trace(A Σ),   A = mean_k G_kᵀ G_k

with Σ the fit's covariance of those parameters. G is taken at a nominal part (identity
matrices, zero biases) in the field the planner assumes.

That is TRIAD's error, the accelerometer's and the magnetometer's alone; `fused_error_deg`
adds the gyroscope's and the rig reference's, as the operator sees the fused orientation.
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


# What the operator sees is the fused orientation (gyroscope included) against the rig's, on
# held-out motion (bench_time_to_accuracy.py's HELD_OUT: moves of 54–75°, a few seconds).
HELD_OUT_MOVE_DEG = 60.0
HELD_OUT_MOVE_S = 2.0


def gyro_moving_terms_deg(matrix_std: Arr, bias_std_dps: Arr) -> Arr:
    """What each gyroscope parameter's σ adds to the fused orientation's RMS while moving:
    (12,) the matrix's nine elements (row-major), then the bias's three axes, degrees.

    A move of θ about a random axis u leaves δM θ u + δb T at its end, growing from zero
    along it: its RMS over the move is 1/√3 of that, and E|δM u|² = Σ σᵢⱼ² / 3."""
    M = np.asarray(matrix_std, dtype=float).ravel()
    b = np.broadcast_to(np.asarray(bias_std_dps, dtype=float), (3,))
    return np.concatenate([HELD_OUT_MOVE_DEG * M / 3.0, HELD_OUT_MOVE_S * b / np.sqrt(3.0)])


def fused_error_deg(
    triad_deg: float, matrix_std: Arr, bias_std_dps: Arr, joint_noise_deg: float
) -> dict[str, float]:
    """The fused orientation's predicted RMS against the rig's on held-out motion, static and
    moving (degrees): at rest the filter holds what gravity and the field say (TRIAD's
    error), the rig's own reference is off by its joints' noise, and while moving the
    gyroscope's calibration adds `gyro_moving_terms_deg`."""
    static = float(np.hypot(triad_deg, joint_noise_deg))
    gyro = float(np.linalg.norm(gyro_moving_terms_deg(matrix_std, bias_std_dps)))
    return {"static": static, "moving": float(np.hypot(static, gyro))}
