"""What the results page plots for one calibration of one sweep, computed from its static poses.

Per pose (trimmed means over the pose's samples): raw and calibrated acc (g) and mag (µT),
the norm residuals of the calibrated vectors (acc against 1 g in mg, mag against the fitted
field in µT), the gyro reading before and after calibration (the seed's Figure 10: its bias
per pose), and the gravity directions the sweep covered in the accelerometer's frame.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

from imulab.calibration.contract import Calibration
from imulab.calibration.poses import pose_stats
from imulab.calibration.sphere import fibonacci_sphere
from imulab.data.sweep_csv import SweepData

Arr = NDArray[np.float64]
COVERAGE_DIRECTIONS = 200
COVERAGE_RADIUS_DEG = 20.0


def sphere_coverage(directions: Arr, radius_deg: float = COVERAGE_RADIUS_DEG) -> float:
    """Share of the sphere within `radius_deg` of at least one of the unit `directions`."""
    if len(directions) == 0:
        return 0.0
    probes = fibonacci_sphere(COVERAGE_DIRECTIONS)
    nearest = (probes @ directions.T).max(axis=1)
    return float(np.mean(nearest >= np.cos(np.radians(radius_deg))))


class _Figures(BaseModel):
    """Every field in the JSON (None included): the console's generated types need no `?`."""

    model_config = ConfigDict(json_schema_serialization_defaults_required=True)


class Coverage(_Figures):
    share_of_sphere: float = Field(description="within radius_deg of a pose's gravity")
    radius_deg: float
    poses: int


class DiagnosticsSummary(_Figures):
    acc_norm_residual_mg_rms: float
    gyro_raw_mean_dps: list[float] | None = None  # None: no gyroscope
    gyro_cal_rms_dps: float | None = None
    mag_norm_residual_uT_rms: float | None = None  # None: no magnetometer
    mag_raw_roundness: float | None = Field(
        None, description="the raw field magnitude's spread as a share of its mean"
    )
    mag_cal_roundness: float | None = None


class PoseDiagnostics(_Figures):
    """Per pose of one calibration's sweep: raw and calibrated clouds, norm residuals, the
    gyroscope at rest (None without one), the gravity directions covered."""

    poses: list[int]
    mount: list[int]
    q_deg: list[list[float]] | None
    acc_raw_g: list[list[float]]
    acc_cal_g: list[list[float]]
    acc_norm_residual_mg: list[float]
    gyro_raw_dps: list[list[float]] | None
    gyro_cal_dps: list[list[float]] | None
    gravity_direction: list[list[float]]
    coverage: Coverage
    summary: DiagnosticsSummary
    mag_raw_uT: list[list[float]] | None = None
    mag_cal_uT: list[list[float]] | None = None
    field_uT: float | None = None
    mag_norm_residual_uT: list[float] | None = None


def _rounded(a: Arr, digits: int = 5) -> list[list[float]]:
    return np.round(a, digits).tolist()


def diagnostics(data: SweepData, cal: Calibration) -> PoseDiagnostics:
    """Per-pose series and summary figures for plots."""
    stats = pose_stats(data)
    acc_cal, gyro_cal, mag_cal = cal.apply(stats.acc_g, stats.gyro_dps, stats.mag_uT, stats.temp_c)
    mag_norm = np.linalg.norm(mag_cal, axis=1)
    fitted_field = cal.report.field_magnitude_uT if cal.report is not None else None
    # Without a fitted field (seed, ellipsoid), the cloud's own median radius.
    field_uT = float(fitted_field) if fitted_field is not None else float(np.median(mag_norm))
    acc_norm_mg = (np.linalg.norm(acc_cal, axis=1) - 1.0) * 1000.0
    up = acc_cal / np.maximum(np.linalg.norm(acc_cal, axis=1, keepdims=True), 1e-12)
    summary = DiagnosticsSummary(acc_norm_residual_mg_rms=float(np.sqrt(np.mean(acc_norm_mg**2))))
    out = PoseDiagnostics(
        poses=stats.pose.tolist(),
        mount=stats.mount.tolist(),
        q_deg=_rounded(stats.q_deg, 3) if data.has_joint_angles else None,
        acc_raw_g=_rounded(stats.acc_g),
        acc_cal_g=_rounded(acc_cal),
        acc_norm_residual_mg=np.round(acc_norm_mg, 4).tolist(),
        # None for a part without a gyroscope (an e-compass)
        gyro_raw_dps=_rounded(stats.gyro_dps) if data.has_gyroscope else None,
        gyro_cal_dps=_rounded(gyro_cal) if data.has_gyroscope else None,
        gravity_direction=_rounded(up, 4),
        coverage=Coverage(
            share_of_sphere=sphere_coverage(up), radius_deg=COVERAGE_RADIUS_DEG, poses=len(stats)
        ),
        summary=summary,
    )
    if data.has_gyroscope:
        summary.gyro_raw_mean_dps = np.mean(stats.gyro_dps, axis=0).tolist()
        summary.gyro_cal_rms_dps = float(np.sqrt(np.mean(gyro_cal**2)))
    if data.has_magnetometer:
        out.mag_raw_uT = _rounded(stats.mag_uT, 3)
        out.mag_cal_uT = _rounded(mag_cal, 3)
        out.field_uT = field_uT
        residual = mag_norm - field_uT
        out.mag_norm_residual_uT = np.round(residual, 4).tolist()
        summary.mag_norm_residual_uT_rms = float(np.sqrt(np.mean(residual**2)))
        raw_norm = np.linalg.norm(stats.mag_uT, axis=1)
        # How round the cloud is: spread of the magnitude as a share of its mean.
        summary.mag_raw_roundness = float(np.std(raw_norm) / np.mean(raw_norm))
        summary.mag_cal_roundness = float(np.std(mag_norm) / np.mean(mag_norm))
    return out
