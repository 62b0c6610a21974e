"""Residual figures and pass/fail quality gates for a calibration.

Magnetometer figures follow MotionCal's: gaps (share of a 100-cell sphere the field
directions never visit), variance (spread of the calibrated magnitude), wobble (how far
the calibrated magnitude swings), fit error (RMS magnitude error); all in percent of the
field. The accelerometer's gate is its norm residual: RMS of |acc| − 1 g.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from imulab.calibration.gyro_gate import GyroMoves, gyro_gate
from imulab.calibration.quality_report import (
    AccelerometerChecks,
    AccelerometerVerdict,
    GateCheck,
    GyroscopeVerdict,
    MagnetometerChecks,
    MagnetometerVerdict,
    QualityReport,
)
from imulab.calibration.sphere import fibonacci_sphere
from imulab.rig.config import QualityGates

Arr = NDArray[np.float64]
SPHERE_CELLS = 100


def coverage_percent(vectors: Arr) -> float:
    """Share of sphere cells that the directions of `vectors` fall into, percent."""
    units = vectors / np.linalg.norm(vectors, axis=1, keepdims=True)
    cells = np.argmax(units @ fibonacci_sphere(SPHERE_CELLS).T, axis=1)
    return 100.0 * len(np.unique(cells)) / SPHERE_CELLS


def residual_figures(
    acc_cal: Arr,
    mag_cal: Arr | None,
    field_uT: float | None,
    acc_expected: Arr | None = None,
    mag_expected: Arr | None = None,
) -> dict[str, float]:
    """Figures over static poses (calibrated means, one row per pose); the magnetometer's
    only where there is one."""
    acc_norm = np.linalg.norm(acc_cal, axis=1)
    figures = {"acc_norm_residual_mg_rms": float(1000 * np.sqrt(np.mean((acc_norm - 1.0) ** 2)))}
    if mag_cal is not None and field_uT is not None:
        mag_norm = np.linalg.norm(mag_cal, axis=1)
        cos_dip = np.sum(acc_cal * mag_cal, axis=1) / (acc_norm * mag_norm)
        dip = np.degrees(np.arcsin(np.clip(cos_dip, -1.0, 1.0)))
        figures |= {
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
    if mag_cal is not None and mag_expected is not None:
        figures["mag_vector_residual_uT_rms"] = float(
            np.sqrt(np.mean(np.sum((mag_cal - mag_expected) ** 2, axis=1)))
        )
    return figures


def gates(
    figures: dict[str, float], thresholds: QualityGates, gyro: GyroMoves | None = None
) -> QualityReport:
    """Pass/fail per sensor, each check with its value and threshold; the gyroscope's where
    `gyro` has its moves (calibration/gyro_gate.py: its limits come from the noise), the
    magnetometer's where `figures` has its."""
    acc = AccelerometerChecks(
        norm_residual_mg=GateCheck.of(
            figures["acc_norm_residual_mg_rms"], thresholds.acc_norm_residual_mg
        )
    )
    quality = QualityReport(
        accelerometer=AccelerometerVerdict(pass_=acc.all_pass(), checks=acc),
        gyroscope=gyro_gate(gyro) if gyro is not None else None,
    )
    if "mag_fit_error_percent" not in figures:
        return quality
    mag = MagnetometerChecks(
        fit_error_percent=GateCheck.of(
            figures["mag_fit_error_percent"], thresholds.mag_fit_error_percent
        ),
        coverage_percent=GateCheck.of(
            figures["mag_coverage_percent"], thresholds.mag_coverage_percent, at_least=True
        ),
        variance_percent=GateCheck.of(
            figures["mag_variance_percent"], thresholds.mag_variance_percent
        ),
        wobble_percent=GateCheck.of(figures["mag_wobble_percent"], thresholds.mag_wobble_percent),
        dip_spread_deg=GateCheck.of(figures["dip_spread_deg"], thresholds.dip_spread_deg),
    )
    quality.magnetometer = MagnetometerVerdict(pass_=mag.all_pass(), checks=mag)
    return quality


GATE_WORDS = {
    "norm_residual_mg": ("norm residual", "mg"),
    "fit_error_percent": ("fit error", "%"),
    "coverage_percent": ("coverage", "%"),
    "variance_percent": ("variance", "%"),
    "wobble_percent": ("wobble", "%"),
    "dip_spread_deg": ("dip spread", "°"),
    "move_error_deg_rms": ("move error RMS", "°"),
    "move_error_deg_worst": ("worst move error", "°"),
}


def describe_gates(quality: QualityReport) -> list[str]:
    """One line per sensor: PASS or FAIL, and each failing check against its limit."""
    lines = []
    for sensor, verdict in quality.verdicts():
        failed = []
        for name, c in verdict.checks.named():
            if not c.pass_:
                words, unit = GATE_WORDS.get(name, (name, ""))
                below = "<" if name == "coverage_percent" else ">"
                failed.append(f"{words} {c.value:.3g} {unit} {below} {c.limit:g} {unit}")
        state = "PASS" if verdict.pass_ else "FAIL: " + "; ".join(failed)
        if isinstance(verdict, GyroscopeVerdict):
            rms, worst = verdict.checks.move_error_deg_rms, verdict.checks.move_error_deg_worst
            state += (
                f" ({verdict.moves} moves against the {verdict.reference}: "
                f"{rms.value:.2f}° RMS, worst {worst.value:.2f}°; limits "
                f"{rms.limit:.2f}°, {worst.limit:.2f}° from the noise)"
            )
        if isinstance(verdict, MagnetometerVerdict) and not verdict.checks.coverage_percent.pass_:
            state += " (the field's directions cover too little of the sphere: sweep more poses)"
        lines.append(f"{sensor}: {state}")
    return lines
