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

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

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


class _Answer(BaseModel):
    """Every field in the JSON (None included): the console's generated types need no `?`."""

    model_config = ConfigDict(json_schema_serialization_defaults_required=True)


class ParameterPoint(_Answer):
    value: float
    std: float | None
    determined: bool = True


class Drift(_Answer):
    """A parameter's change from the first calibration to the last, in its units and in the
    σ of the difference (None where either end left it undetermined or has no σ)."""

    change: float
    sigmas: float | None
    determined: bool = True


class HistoryEntry(_Answer):
    id: str
    run_id: str
    created: float
    rig: str | None = None
    temp_c: float | None = Field(None, description="the temperature its biases hold at, °C")
    thermal: bool = Field(False, description="it models the biases' temperature")
    parameters: dict[str, ParameterPoint]


class DeviceHistory(_Answer):
    device: str
    method: str
    rigs: list[str] = Field(default_factory=list, description="the rigs it was calibrated on")
    calibrations: list[HistoryEntry]
    drift: dict[str, Drift]
    compared_at_c: float | None = Field(
        None, description="the temperature (°C) the biases are compared at: the first's"
    )
    notes: list[str] = Field(default_factory=list)


class CalibrationHistory(_Answer):
    devices: list[DeviceHistory]
    largest_drift_sigmas: float | None


def device_history(entries: Iterable[tuple[Mapping[str, Any], Calibration]]) -> CalibrationHistory:
    """Group stored calibrations (their listing row: id, run_id, method, created, rig; the
    calibration) by device and method, calibrations oldest first, biases at the first one's
    temperature."""
    grouped: dict[tuple[str, str], list[tuple[Mapping[str, Any], Calibration]]] = {}
    for row, cal in entries:
        grouped.setdefault((cal.device or UNKNOWN_DEVICE, row["method"]), []).append((row, cal))
    devices = [
        _one_device(device, method, sorted(members, key=lambda m: m[0]["created"]))
        for (device, method), members in sorted(grouped.items())
    ]
    return CalibrationHistory(devices=devices, largest_drift_sigmas=_largest(devices))


def _one_device(
    device: str, method: str, members: list[tuple[Mapping[str, Any], Calibration]]
) -> DeviceHistory:
    compared_at = fitted_temperature(members[0][1])
    cals, notes = [], []
    for row, cal in members:
        loose = undetermined(cal)
        own = fitted_temperature(cal)
        modelled = bool(cal.thermal_sensors)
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
            HistoryEntry(
                id=row["id"],
                run_id=row["run_id"],
                created=row["created"],
                rig=row.get("rig"),  # a device may be calibrated on several rigs
                temp_c=own,
                thermal=modelled,
                parameters={
                    k: ParameterPoint(value=v, std=s, determined=k not in loose)
                    for k, (v, s) in main_parameters(cal, compared_at).items()
                },
            )
        )
    first, last = cals[0].parameters, cals[-1].parameters
    return DeviceHistory(
        device=device,
        method=method,
        rigs=sorted({c.rig for c in cals if c.rig}),
        calibrations=cals,
        drift={name: _drift(p, last[name]) for name, p in first.items()},
        compared_at_c=compared_at,
        notes=notes,
    )


def _drift(first: ParameterPoint, last: ParameterPoint) -> Drift:
    change = last.value - first.value
    s1, s2 = first.std, last.std
    sigma = float(np.hypot(s1, s2)) if s1 is not None and s2 is not None else s1
    both = first.determined and last.determined
    return Drift(
        change=change, sigmas=abs(change) / sigma if sigma and both else None, determined=both
    )


def _largest(devices: list[DeviceHistory]) -> float | None:
    values = [d.sigmas for dev in devices for d in dev.drift.values() if d.sigmas is not None]
    return float(np.max(values)) if values else None
