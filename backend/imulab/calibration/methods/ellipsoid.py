"""The `ellipsoid` method: calibration without joint angles (hand-held or other tools' data).

Accelerometer (as imu_tk): over the still intervals, bias and an upper-triangular matrix
(scale and misalignment) such that the calibrated norm is 1 g; with fewer than nine
distinct intervals only bias and per-axis scale. Magnetometer: Li & Griffiths' ellipsoid
fit, refined by least squares on the field's norm, then turned into the accelerometer's
frame by keeping the angle between gravity and the field constant over the still poses.
Gyroscope: bias from the still intervals; scale and misalignment from how the rotations
between them turn gravity (see gyro_gravity).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import sqrtm
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from imulab.calibration import priors
from imulab.calibration.contract import (
    NO_GYROSCOPE_NOTE,
    Calibration,
    FitReport,
    GyroCalibration,
    SensorCalibration,
    uncalibrated_gyroscope,
)
from imulab.calibration.gyro_gravity import fit_gyro_from_gravity
from imulab.calibration.poses import FitError, PoseStats
from imulab.data.sweep_csv import SweepData
from imulab.rig.config import RigConfig

Arr = NDArray[np.float64]
TRIU = np.triu_indices(3)
FULL_MODEL_POSES = 9
REFINE_MAX_SAMPLES = 20000
UNDETERMINED_STD = 0.05  # a matrix entry known no better than this is not known


def _std(jac: Arr, residuals: Arr, sigma: float | None = None) -> Arr:
    """Parameter σ from the Jacobian; by the residuals' spread, or a known σ when exact."""
    dof = len(residuals) - jac.shape[1]
    scale = float(residuals @ residuals) / dof if dof > 0 else (sigma or 0.0) ** 2
    # A tiny ridge keeps an undetermined direction's σ huge (and visible) instead of
    # letting a pseudo-inverse report it as known.
    info = jac.T @ jac
    cov = np.linalg.inv(info + 1e-12 * np.trace(info) * np.eye(len(info))) * scale
    return np.sqrt(np.clip(np.diag(cov), 0.0, None))


def fit_accelerometer(
    acc: Arr, noise_g: float, full: bool | None = None
) -> tuple[Arr, Arr, Arr, Arr, bool]:
    """(bias, matrix, bias_std, matrix_std, full model?) from still-interval means.

    full=None picks the misalignment model when there are enough intervals; False fits
    bias and per-axis scale only (the seed's model).
    """
    full = len(acc) >= FULL_MODEL_POSES if full is None else full
    span = acc.max(axis=0) - acc.min(axis=0)

    def unpack(p: Arr) -> tuple[Arr, Arr]:
        T = np.zeros((3, 3))
        if full:
            T[TRIU] = p[3:]
        else:
            T[np.diag_indices(3)] = p[3:]
        return p[:3], T

    def residuals(p: Arr) -> Arr:
        b, T = unpack(p)
        return np.linalg.norm((acc - b) @ T.T, axis=1) - 1.0

    diag0 = 2.0 / np.maximum(span, 1e-6)
    p0 = np.concatenate(
        [(acc.max(axis=0) + acc.min(axis=0)) / 2, np.diag(diag0)[TRIU] if full else diag0]
    )
    result = least_squares(residuals, p0, method="lm")
    std = _std(result.jac, result.fun, noise_g)
    b, T = unpack(result.x)
    T_std = np.zeros((3, 3))
    if full:
        T_std[TRIU] = std[3:]
    else:
        T_std[np.diag_indices(3)] = std[3:]
    return b, T, std[:3], T_std, full


def li_griffiths(m: Arr) -> tuple[Arr, Arr]:
    """Centre and shape A of the ellipsoid (m − c)ᵀ A (m − c) = 1 (Li & Griffiths, 2004)."""
    shift, scale = m.mean(axis=0), m.std() or 1.0
    x, y, z = ((m - shift) / scale).T
    D = np.column_stack(
        [x * x, y * y, z * z, 2 * y * z, 2 * x * z, 2 * x * y, 2 * x, 2 * y, 2 * z, np.ones_like(x)]
    )
    S = D.T @ D
    S11, S12, S22 = S[:6, :6], S[:6, 6:], S[6:, 6:]
    k = 4.0
    C1 = np.zeros((6, 6))
    C1[:3, :3] = k / 2 - 1
    np.fill_diagonal(C1[:3, :3], -1.0)
    C1[3:, 3:] = -k * np.eye(3)
    reduced = np.linalg.solve(C1, S11 - S12 @ np.linalg.solve(S22, S12.T))
    eigval, eigvec = np.linalg.eig(reduced)
    v1 = np.real(eigvec[:, np.argmax(np.real(eigval))])
    v2 = -np.linalg.solve(S22, S12.T @ v1)
    a, b, c, f, g, h = v1
    A = np.array([[a, h, g], [h, b, f], [g, f, c]])
    centre = -np.linalg.solve(A, v2[:3])
    A = A / (centre @ A @ centre - v2[3])
    if np.any(np.linalg.eigvalsh(A) <= 0):
        raise FitError("the magnetometer data do not lie on an ellipsoid (too little rotation?)")
    return centre * scale + shift, A / scale**2


def fit_magnetometer(m: Arr, field_uT: float | None) -> tuple[Arr, Arr, Arr, Arr, float]:
    """(bias, symmetric matrix, bias_std, matrix_std, field) mapping the ellipsoid to a sphere."""
    centre, A = li_griffiths(m)
    radius = field_uT if field_uT is not None else float(np.linalg.det(A) ** (-1 / 6))
    M0 = np.real(sqrtm(A)) * radius
    subset = m if len(m) <= REFINE_MAX_SAMPLES else m[:: len(m) // REFINE_MAX_SAMPLES + 1]

    def unpack(p: Arr) -> tuple[Arr, Arr]:
        M = np.zeros((3, 3))
        M[TRIU] = p[3:]
        return p[:3], M + np.triu(M, 1).T

    def residuals(p: Arr) -> Arr:
        b, M = unpack(p)
        return np.linalg.norm((subset - b) @ M.T, axis=1) - radius

    result = least_squares(residuals, np.concatenate([centre, M0[TRIU]]), method="lm")
    b, M = unpack(result.x)
    std = _std(result.jac, result.fun)
    M_std = np.zeros((3, 3))
    M_std[TRIU] = std[3:]
    return b, M, std[:3], M_std + np.triu(M_std, 1).T, radius


def align_to_gravity(acc_cal: Arr, mag_cal: Arr) -> tuple[Arr, float]:
    """Rotation R_acc_mag that keeps the gravity–field angle constant, and that angle."""
    a = acc_cal / np.linalg.norm(acc_cal, axis=1, keepdims=True)
    h = mag_cal / np.linalg.norm(mag_cal, axis=1, keepdims=True)

    def residuals(p: Arr) -> Arr:
        R = Rotation.from_rotvec(p[:3]).as_matrix()
        return np.einsum("ki,ki->k", a, h @ R.T) - p[3]

    p0 = np.array([0.0, 0.0, 0.0, float(np.mean(np.einsum("ki,ki->k", a, h)))])
    result = least_squares(residuals, p0, method="lm")
    return Rotation.from_rotvec(result.x[:3]).as_matrix(), float(
        np.degrees(np.arcsin(np.clip(-result.x[3], -1, 1)))
    )


def fit_ellipsoid(
    data: SweepData, stats: PoseStats, rig: RigConfig
) -> tuple[Calibration, FitReport]:
    notes: list[str] = []
    pose_sigma_g = float(np.mean(stats.mean_sigma(stats.acc_noise_g)))
    b_a, T_a, b_a_std, T_a_std, full = fit_accelerometer(stats.acc_g, pose_sigma_g)
    loose = [
        f"M[{'xyz'[i]},{'xyz'[j]}]"
        for i, j in zip(*TRIU, strict=True)
        if T_a_std[i, j] > UNDETERMINED_STD
    ]
    if loose:
        notes.append(
            f"accelerometer: the still orientations leave {', '.join(loose)} "
            "undetermined (are they all in one or two planes?); hold the IMU in "
            "orientations out of those planes"
        )
    if not full:
        notes.append(
            f"accelerometer: {len(stats)} still intervals; misalignment needs at least "
            f"{FULL_MODEL_POSES}, so only bias and per-axis scale were fitted"
        )
    static = data.pose >= 0
    acc_static = (data.acc_g[static] - b_a) @ T_a.T
    per_sample = 1000 * np.sqrt(np.mean((np.linalg.norm(acc_static, axis=1) - 1.0) ** 2))
    report = FitReport(
        poses=len(stats),
        accelerometer_norm_residual_mg_rms=float(
            1000
            * np.sqrt(np.mean((np.linalg.norm((stats.acc_g - b_a) @ T_a.T, axis=1) - 1.0) ** 2))
        ),
        acc_norm_residual_mg_rms_per_sample=float(per_sample),
    )
    if full:  # what ignoring misalignment would cost, on the same intervals
        b_d, T_d, *_ = fit_accelerometer(stats.acc_g, pose_sigma_g, full=False)
        norm_d = np.linalg.norm((data.acc_g[static] - b_d) @ T_d.T, axis=1)
        report.acc_norm_residual_mg_rms_per_sample_diagonal_model = float(
            1000 * np.sqrt(np.mean((norm_d - 1.0) ** 2))
        )

    gyroscope = (
        _gyroscope(data, stats, (stats.acc_g - b_a) @ T_a.T, notes, report)
        if data.has_gyroscope
        else uncalibrated_gyroscope()
    )
    if not data.has_gyroscope:
        notes.append(NO_GYROSCOPE_NOTE)

    if data.has_magnetometer:
        b_m, M_sym, b_m_std, M_std, field = fit_magnetometer(data.mag_uT, rig.fit.earth_field_uT)
        mag_cal_poses = (stats.mag_uT - b_m) @ M_sym.T
        R_acc_mag, dip = align_to_gravity((stats.acc_g - b_a) @ T_a.T, mag_cal_poses)
        M_m = R_acc_mag @ M_sym
        mag_all = np.linalg.norm((data.mag_uT - b_m) @ M_m.T, axis=1)
        report.magnetometer_norm_residual_uT_rms = float(np.sqrt(np.mean((mag_all - field) ** 2)))
        report.field_magnitude_uT = field
        report.dip_deg = dip
        magnetometer = SensorCalibration(
            unit="uT",
            bias=b_m.tolist(),
            matrix=M_m.tolist(),
            bias_std=b_m_std.tolist(),
            matrix_std=M_std.tolist(),
        )
    else:
        notes.append("magnetometer: no data; identity kept")
        magnetometer = SensorCalibration(
            unit="uT", bias=[0.0] * 3, matrix=np.eye(3).tolist(), fitted=False
        )
    report.notes = notes
    cal = Calibration(
        accelerometer=SensorCalibration(
            unit="g",
            bias=b_a.tolist(),
            matrix=T_a.tolist(),
            bias_std=b_a_std.tolist(),
            matrix_std=T_a_std.tolist(),
        ),
        gyroscope=gyroscope,
        magnetometer=magnetometer,
        frame="the accelerometer's axes: x along its x axis, y in its xy plane",
    )
    return cal, report


DETERMINED_BELOW_PRIOR = 1.0  # a matrix element σ above the datasheet's spread: not determined


def _gyroscope(
    data: SweepData, stats: PoseStats, acc_cal: Arr, notes: list[str], report: FitReport
) -> GyroCalibration:
    """Bias from the still intervals; scale and misalignment from how the moves between
    them turn gravity, when there are enough tilting moves."""
    weights = stats.n_samples / stats.n_samples.sum()
    g_b = weights @ stats.gyro_dps
    g_b_std = np.full(
        3, float(np.sqrt(np.sum(weights**2 * stats.mean_sigma(stats.gyro_noise_dps) ** 2)))
    )
    gyro_fit = fit_gyro_from_gravity(data, stats, acc_cal, g_b)
    if gyro_fit is None:
        g_M, g_M_std = np.eye(3), None
        notes.append(
            "gyroscope not determined: too few tilting moves between still intervals for "
            "its scale and misalignment; bias only (turns about the vertical do not count)"
        )
    else:
        report.gyro_transitions_used = gyro_fit.transitions
        report.gyro_gravity_residual_deg_rms = gyro_fit.residual_deg
        prior = np.where(np.eye(3) == 1, priors.GYRO_SCALE_SIGMA, priors.GYRO_CROSS_SIGMA)
        loose = gyro_fit.matrix_std > DETERMINED_BELOW_PRIOR * prior
        if loose.any():
            # moves that tilt about one or two axes only (a rig's q2, say) leave the rest of
            # the matrix to the solver's whim: say so rather than print it
            g_M, g_M_std = np.eye(3), None
            report.gyro_determined = False
            worst = float(gyro_fit.matrix_std.max())
            notes.append(
                f"gyroscope not determined: its {int(loose.sum())} of 9 matrix elements the "
                f"moves' tilts leave loose (σ up to {worst:.3g}, the datasheet's ±3 %/±2 % "
                "is tighter); bias only, matrix left at identity. Tilt about all three axes "
                "between still intervals, or use the full method on a rig sweep"
            )
        else:
            g_M, g_M_std = gyro_fit.matrix, gyro_fit.matrix_std.tolist()
            report.gyro_determined = True
    return GyroCalibration(
        unit="deg/s",
        bias=g_b.tolist(),
        matrix=g_M.tolist(),
        bias_std=g_b_std.tolist(),
        matrix_std=g_M_std,
    )
