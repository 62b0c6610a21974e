"""A device's calibrations over time: the main parameters with their σ, and their drift.

Main parameters: accelerometer bias (g) and scale (the matrix diagonal), gyroscope bias
(deg/s), magnetometer bias (µT). Drift is each parameter's change from the device's first
calibration of the same method, in units and in the σ of the difference (both
calibrations' σ combined), for the parameters both calibrations determined: one that a
sweep left at its datasheet prior (a one-mount run's accelerometer z scale) has no drift to
report, only a prior.

Biases move with the die's temperature, so a device's calibrations are compared at one
temperature, its first calibration's: each bias is taken there through the calibration's own
temperature model; one without a model holds its bias at the temperature it was fitted at,
and the history says so when that differs.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from imulab.calibration.contract import Calibration, SensorCalibration

Arr = NDArray[np.float64]
UNKNOWN_DEVICE = "unnamed device"
SAME_TEMPERATURE_C = 1.0  # biases fitted this far apart without a model are not comparable


def fitted_temperature(cal: Calibration) -> float | None:
    """The temperature a calibration's biases hold at (°C): its thermal model's reference,
    or the die's temperature during its sweep; None where nothing says."""
    for section in (cal.accelerometer, cal.gyroscope):
        if section.thermal is not None:
            return section.thermal.t_ref_c
    thermal = cal.report.thermal if cal.report is not None else None
    return thermal.t_ref_c if thermal is not None else None


def _bias_at(sensor: SensorCalibration, temp_c: float | None) -> tuple[Arr, Arr | None]:
    """(bias, σ) at temp_c through the section's temperature model (σ: the bias's and the
    coefficients' combined, their covariance left out)."""
    std = np.asarray(sensor.bias_std, dtype=float) if sensor.bias_std else None
    thermal = sensor.thermal
    if thermal is None or temp_c is None:
        return np.asarray(sensor.bias, dtype=float), std
    bias = sensor.bias_at(np.array(temp_c))
    if std is not None and thermal.coeffs_std is not None:
        d = float(thermal.clamped(np.array(temp_c))) - thermal.t_ref_c
        c_std = np.asarray(thermal.coeffs_std, dtype=float)
        powers = d ** np.arange(1, len(c_std) + 1)
        std = np.sqrt(std**2 + ((c_std * powers[:, None]) ** 2).sum(axis=0))
    return bias, std


def main_parameters(
    cal: Calibration, temp_c: float | None = None
) -> dict[str, tuple[float, float | None]]:
    """{name: (value, σ or None)} for the parameters a lab watches drift, the biases at
    temp_c (°C) where the calibration models their temperature."""
    out: dict[str, tuple[float, float | None]] = {}

    def add(prefix: str, sensor: SensorCalibration, scale: bool) -> None:
        matrix_std = sensor.matrix_std
        bias, bias_std = _bias_at(sensor, temp_c)
        for i, axis in enumerate("xyz"):
            out[f"{prefix}_bias_{axis}"] = (
                float(bias[i]),
                float(bias_std[i]) if bias_std is not None else None,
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

    Returns {"devices": [{device, method, rigs, compared_at_c, notes, calibrations: [{id,
    run_id, created, rig, temp_c, thermal, parameters}], drift: {name: {change, sigmas,
    determined}}}]}, calibrations oldest first, biases at the first one's temperature.
    """
    grouped: dict[tuple[str, str], list[tuple[dict[str, Any], Calibration]]] = {}
    for row, cal in entries:
        grouped.setdefault((cal.device or UNKNOWN_DEVICE, row["method"]), []).append((row, cal))
    devices = []
    for (device, method), members in sorted(grouped.items()):
        members.sort(key=lambda m: m[0]["created"])
        compared_at = fitted_temperature(members[0][1])
        cals, notes = [], []
        for row, cal in members:
            loose = undetermined(cal)
            own = fitted_temperature(cal)
            modelled = bool(cal.thermal_sensors)
            params = {
                k: {"value": v, "std": s, "determined": k not in loose}
                for k, (v, s) in main_parameters(cal, compared_at).items()
            }
            if (
                not modelled
                and own is not None
                and compared_at is not None
                and abs(own - compared_at) > SAME_TEMPERATURE_C
            ):
                notes.append(
                    f"{row['id']} was fitted at {own:.1f} °C without a temperature model: its "
                    f"biases are its own at {own:.1f} °C, not at {compared_at:.1f} °C, so their "
                    "change includes the biases' temperature drift"
                )
            cals.append(
                {
                    "id": row["id"],
                    "run_id": row["run_id"],
                    "created": row["created"],
                    "rig": row.get("rig"),  # a device may be calibrated on several rigs
                    "temp_c": own,
                    "thermal": modelled,
                    "parameters": params,
                }
            )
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
            {
                "device": device,
                "method": method,
                "rigs": rigs,
                "compared_at_c": compared_at,
                "notes": notes,
                "calibrations": cals,
                "drift": drift,
            }
        )
    return {"devices": devices, "largest_drift_sigmas": _largest(devices)}


def _largest(devices: list[dict[str, Any]]) -> float | None:
    values = [
        d["sigmas"] for dev in devices for d in dev["drift"].values() if d["sigmas"] is not None
    ]
    return float(np.max(values)) if values else None
