"""A device's calibrations over time: the main parameters with their σ, and their drift.

Main parameters: accelerometer bias (g) and scale (the matrix diagonal), gyroscope bias
(deg/s), magnetometer bias (µT). Drift is each parameter's change from the device's first
calibration of the same method, in units and in the σ of the difference (both
calibrations' σ combined), for the parameters both calibrations determined: one that a
sweep left at its datasheet prior (a one-mount run's accelerometer z scale) has no drift to
report, only a prior.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from imulab.calibration.contract import Calibration, SensorCalibration

UNKNOWN_DEVICE = "unnamed device"


def main_parameters(cal: Calibration) -> dict[str, tuple[float, float | None]]:
    """{name: (value, σ or None)} for the parameters a lab watches drift."""
    out: dict[str, tuple[float, float | None]] = {}

    def add(prefix: str, sensor: SensorCalibration, scale: bool) -> None:
        bias_std, matrix_std = sensor.bias_std, sensor.matrix_std
        for i, axis in enumerate("xyz"):
            out[f"{prefix}_bias_{axis}"] = (
                float(sensor.bias[i]),
                float(bias_std[i]) if bias_std else None,
            )
            if scale:
                out[f"{prefix}_scale_{axis}"] = (
                    float(sensor.matrix[i][i]),
                    float(matrix_std[i][i]) if matrix_std else None,
                )

    add("acc", cal.accelerometer, scale=True)
    add("gyro", cal.gyroscope, scale=False)
    add("mag", cal.magnetometer, scale=False)
    return out


def fit_name(parameter: str) -> str:
    """The fit's own name of a history parameter: acc_scale_z → 'acc M[z,z]'."""
    sensor, kind, axis = parameter.split("_")
    return f"{sensor} M[{axis},{axis}]" if kind == "scale" else f"{sensor} bias {axis}"


def undetermined(cal: Calibration) -> set[str]:
    """History parameters the calibration's sweep did not determine (its report says)."""
    blocks = (cal.report.observability or {}) if cal.report is not None else {}
    named = {name for block in blocks.values() for name in block.undetermined}
    return {p for p in main_parameters(cal) if fit_name(p) in named}


def device_history(entries: Iterable[tuple[dict[str, Any], Calibration]]) -> dict[str, Any]:
    """Group stored calibrations (their listing row, the calibration) by device and method.

    Returns {"devices": [{device, method, rigs, calibrations: [{id, run_id, created, rig,
    parameters}], drift: {name: {change, sigmas, determined}}}]}, calibrations oldest first.
    """
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for row, cal in entries:
        device = cal.device or UNKNOWN_DEVICE
        loose = undetermined(cal)
        params = {
            k: {"value": v, "std": s, "determined": k not in loose}
            for k, (v, s) in main_parameters(cal).items()
        }
        groups.setdefault((device, row["method"]), []).append(
            {
                "id": row["id"],
                "run_id": row["run_id"],
                "created": row["created"],
                "rig": row.get("rig"),  # a device may be calibrated on several rigs
                "parameters": params,
            }
        )
    devices = []
    for (device, method), cals in sorted(groups.items()):
        cals.sort(key=lambda c: c["created"])
        first, last = cals[0]["parameters"], cals[-1]["parameters"]
        drift = {}
        for name, p in first.items():
            change = last[name]["value"] - p["value"]
            s1, s2 = p["std"], last[name]["std"]
            sigma = float(np.hypot(s1, s2)) if s1 is not None and s2 is not None else s1
            both = p["determined"] and last[name]["determined"]
            drift[name] = {
                "change": change,
                "sigmas": abs(change) / sigma if sigma and both else None,
                "determined": both,
            }
        rigs = sorted({c["rig"] for c in cals if c["rig"]})
        devices.append(
            {"device": device, "method": method, "rigs": rigs, "calibrations": cals, "drift": drift}
        )
    return {"devices": devices, "largest_drift_sigmas": _largest(devices)}


def _largest(devices: list[dict[str, Any]]) -> float | None:
    values = [
        d["sigmas"] for dev in devices for d in dev["drift"].values() if d["sigmas"] is not None
    ]
    return float(np.max(values)) if values else None
