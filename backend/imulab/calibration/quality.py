"""Residual figures and pass/fail quality gates for a calibration.

Magnetometer figures follow MotionCal's: gaps (share of a 100-cell sphere the field
directions never visit), variance (spread of the calibrated magnitude), wobble (how far
the calibrated magnitude swings), fit error (RMS magnitude error); all in percent of the
field. The accelerometer's gate is its norm residual: RMS of |acc| − 1 g.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from imulab.rig.config import QualityGates

Arr = NDArray[np.float64]
SPHERE_CELLS = 100


def _sphere_cell_centres(n: int = SPHERE_CELLS) -> Arr:
    """n nearly equal-area cells: the Fibonacci lattice's points are their centres."""
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = np.pi * (1 + 5**0.5) * i
    r = np.sqrt(1 - z**2)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def coverage_percent(vectors: Arr) -> float:
    """Share of sphere cells that the directions of `vectors` fall into, percent."""
    units = vectors / np.linalg.norm(vectors, axis=1, keepdims=True)
    cells = np.argmax(units @ _sphere_cell_centres().T, axis=1)
    return 100.0 * len(np.unique(cells)) / SPHERE_CELLS


def residual_figures(
    acc_cal: Arr,
    mag_cal: Arr,
    field_uT: float,
    acc_expected: Arr | None = None,
    mag_expected: Arr | None = None,
) -> dict[str, float]:
    """Figures over static poses (calibrated means, one row per pose)."""
    acc_norm = np.linalg.norm(acc_cal, axis=1)
    mag_norm = np.linalg.norm(mag_cal, axis=1)
    dip = np.degrees(
        np.arcsin(np.clip(np.sum(acc_cal * mag_cal, axis=1) / (acc_norm * mag_norm), -1.0, 1.0))
    )
    figures = {
        "acc_norm_residual_mg_rms": float(1000 * np.sqrt(np.mean((acc_norm - 1.0) ** 2))),
        "mag_field_uT": float(field_uT),
        "mag_fit_error_percent": float(
            100 * np.sqrt(np.mean((mag_norm - field_uT) ** 2)) / field_uT
        ),
        "mag_variance_percent": float(100 * np.std(mag_norm) / np.mean(mag_norm)),
        "mag_wobble_percent": float(100 * (mag_norm.max() - mag_norm.min()) / (2 * field_uT)),
        "mag_coverage_percent": coverage_percent(mag_cal),
        "dip_angle_deg": float(np.mean(dip)),
        "dip_spread_deg": float(np.std(dip)),
    }
    if acc_expected is not None:
        figures["acc_vector_residual_mg_rms"] = float(
            1000 * np.sqrt(np.mean(np.sum((acc_cal - acc_expected) ** 2, axis=1)))
        )
    if mag_expected is not None:
        figures["mag_vector_residual_uT_rms"] = float(
            np.sqrt(np.mean(np.sum((mag_cal - mag_expected) ** 2, axis=1)))
        )
    return figures


def gates(figures: dict[str, float], thresholds: QualityGates) -> dict[str, Any]:
    """Pass/fail per sensor, each check with its value and threshold."""

    def check(value: float, limit: float, at_least: bool = False) -> dict[str, Any]:
        ok = value >= limit if at_least else value <= limit
        return {"value": round(value, 4), "limit": limit, "pass": bool(ok)}

    acc = {
        "norm_residual_mg": check(
            figures["acc_norm_residual_mg_rms"], thresholds.acc_norm_residual_mg
        )
    }
    mag = {
        "fit_error_percent": check(
            figures["mag_fit_error_percent"], thresholds.mag_fit_error_percent
        ),
        "coverage_percent": check(
            figures["mag_coverage_percent"], thresholds.mag_coverage_percent, at_least=True
        ),
        "variance_percent": check(figures["mag_variance_percent"], thresholds.mag_variance_percent),
        "wobble_percent": check(figures["mag_wobble_percent"], thresholds.mag_wobble_percent),
        "dip_spread_deg": check(figures["dip_spread_deg"], thresholds.dip_spread_deg),
    }
    return {
        "accelerometer": {"pass": all(c["pass"] for c in acc.values()), "checks": acc},
        "magnetometer": {"pass": all(c["pass"] for c in mag.values()), "checks": mag},
    }
