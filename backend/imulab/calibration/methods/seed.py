"""The thesis's geometric calibration, kept as the baseline.

Accelerometer and magnetometer: per-axis bias and diagonal scale (axes assumed orthogonal),
fitted so the calibrated norm is constant over the static poses (1 g; the field's unknown
magnitude with the magnetometer's Z scale fixed at 1, as the thesis reports it). An axis the
sweep does not excite (one mount leaves gravity in a plane) keeps scale 1 with its bias at
the mean reading, and the file says so. Gyroscope: bias only, the median of per-pose means.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from imulab.calibration.contract import (
    NO_GYROSCOPE_NOTE,
    Calibration,
    FitReport,
    GyroCalibration,
    SensorCalibration,
    uncalibrated_gyroscope,
)
from imulab.calibration.poses import FitError, PoseStats, refuse_dead_channels

Arr = NDArray[np.float64]
EXCITED_FRACTION = (
    0.5  # an axis whose reading spans less than this share of the widest is not excited
)


def _excited_axes(values: Arr, sensor: str) -> NDArray[np.bool_]:
    refuse_dead_channels(values, sensor, "the sweep's static poses")
    span = values.max(axis=0) - values.min(axis=0)
    return np.asarray(span >= EXCITED_FRACTION * span.max())


def _std_from_jacobian(jac: Arr, residuals: Arr) -> Arr:
    dof = max(1, len(residuals) - jac.shape[1])
    sigma2 = float(residuals @ residuals) / dof
    try:
        cov = np.linalg.inv(jac.T @ jac) * sigma2
    except np.linalg.LinAlgError:
        return np.full(jac.shape[1], np.inf)
    return np.sqrt(np.clip(np.diag(cov), 0.0, None))


def _diagonal_norm_fit(
    values: Arr, excited: NDArray[np.bool_], norm: float | None
) -> tuple[Arr, Arr, Arr, Arr, float]:
    """Fit bias b and scale s on excited axes so |s ⊙ (v − b)| is constant.

    norm=None fits the constant too, with the last excited axis' scale fixed at 1.
    Returns (bias, scale, bias_std, scale_std, fitted_norm).
    """
    idx = np.flatnonzero(excited)
    bias = values.mean(axis=0)
    scale = np.ones(3)
    free_scale = idx if norm is not None else idx[:-1]
    n_b, n_s = len(idx), len(free_scale)

    def unpack(p: Arr) -> tuple[Arr, Arr, float]:
        b, s = bias.copy(), scale.copy()
        b[idx] = p[:n_b]
        s[free_scale] = p[n_b : n_b + n_s]
        return b, s, (norm if norm is not None else p[-1])

    def residuals(p: Arr) -> Arr:
        b, s, target = unpack(p)
        return np.linalg.norm((values - b) * s, axis=1) - target

    span = values.max(axis=0) - values.min(axis=0)
    p0 = np.concatenate(
        [
            (values.max(axis=0) + values.min(axis=0))[idx] / 2,
            np.ones(n_s) if norm is None else (2 * norm / span[free_scale]),
            [] if norm is not None else [float(span[idx].mean() / 2)],
        ]
    )
    result = least_squares(residuals, p0, method="lm")
    b, s, target = unpack(result.x)
    std = _std_from_jacobian(result.jac, result.fun)
    b_std, s_std = np.zeros(3), np.zeros(3)
    b_std[idx] = std[:n_b]
    s_std[free_scale] = std[n_b : n_b + n_s]
    return b, s, b_std, s_std, float(target)


def fit_seed(stats: PoseStats) -> tuple[Calibration, FitReport]:
    """The seed calibration and a report (residuals, observability notes)."""
    notes: list[str] = []
    acc_excited = _excited_axes(stats.acc_g, "accelerometer")
    mag_excited = _excited_axes(stats.mag_uT, "magnetometer")
    for sensor, excited in (("accelerometer", acc_excited), ("magnetometer", mag_excited)):
        for i in np.flatnonzero(~excited):
            notes.append(
                f"{sensor} {'xyz'[i]} axis is not excited by this sweep: its scale is kept at 1 "
                "and its bias at the mean reading (remount the IMU so this axis sees the full "
                "range, and fit both sweeps together)"
            )
    if acc_excited.sum() < 2:
        raise FitError("the accelerometer moves along fewer than two axes: the sweep is too small")
    a_b, a_s, a_bs, a_ss, _ = _diagonal_norm_fit(stats.acc_g, acc_excited, 1.0)
    m_b, m_s, m_bs, m_ss, field = _diagonal_norm_fit(stats.mag_uT, mag_excited, None)
    if np.isfinite(stats.gyro_dps).all():
        g_b = np.median(stats.gyro_dps, axis=0)
        spread = 1.4826 * np.median(np.abs(stats.gyro_dps - g_b), axis=0)
        gyroscope = GyroCalibration(
            unit="deg/s",
            bias=g_b.tolist(),
            matrix=np.eye(3).tolist(),
            bias_std=(spread * np.sqrt(np.pi / 2 / len(stats))).tolist(),
        )
    else:
        gyroscope = uncalibrated_gyroscope()
        notes.append(NO_GYROSCOPE_NOTE)

    acc_cal = (stats.acc_g - a_b) * a_s
    mag_cal = (stats.mag_uT - m_b) * m_s
    report = FitReport(
        poses=len(stats),
        accelerometer_norm_residual_mg_rms=float(
            1000 * np.sqrt(np.mean((np.linalg.norm(acc_cal, axis=1) - 1.0) ** 2))
        ),
        magnetometer_norm_residual_uT_rms=float(
            np.sqrt(np.mean((np.linalg.norm(mag_cal, axis=1) - field) ** 2))
        ),
        field_magnitude_uT=field,
        notes=notes,
    )
    cal = Calibration(
        accelerometer=SensorCalibration(
            unit="g",
            bias=a_b.tolist(),
            matrix=np.diag(a_s).tolist(),
            bias_std=a_bs.tolist(),
            matrix_std=np.diag(a_ss).tolist(),
        ),
        gyroscope=gyroscope,
        magnetometer=SensorCalibration(
            unit="uT",
            bias=m_b.tolist(),
            matrix=np.diag(m_s).tolist(),
            bias_std=m_bs.tolist(),
            matrix_std=np.diag(m_ss).tolist(),
        ),
    )
    return cal, report
