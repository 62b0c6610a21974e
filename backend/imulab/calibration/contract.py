"""Contract 2: the calibration JSON (format "imulab-calibration", version 1).

Applying it to raw vectors in the sweep CSV's units gives all three sensors in one common
orthonormal sensor frame:
    acc  = matrix_a @ (raw_acc − bias_a)
    gyro = matrix_g @ (raw_gyro − bias_g) − g_sensitivity @ acc
    mag  = matrix_m @ (raw_mag − bias_m)
Extra fields (uncertainties, residuals, notes, provenance) are kept as they are.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from imulab.versioned_json import parse_versioned

Arr = NDArray[np.float64]
Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Mat3 = Annotated[list[Vec3], Field(min_length=3, max_length=3)]


class CalibrationError(ValueError):
    """A calibration file that does not follow the contract."""


def _finite(values: list[Any]) -> list[Any]:
    if not np.all(np.isfinite(np.asarray(values, dtype=float))):
        raise ValueError("values must be finite numbers")
    return values


class SensorCalibration(BaseModel):
    """Affine model of one sensor: calibrated = matrix @ (raw − bias)."""

    model_config = ConfigDict(extra="allow")

    unit: str
    bias: Vec3
    matrix: Mat3

    _check_bias = field_validator("bias")(_finite)
    _check_matrix = field_validator("matrix")(_finite)

    def apply(self, raw: Arr) -> Arr:
        """Calibrate raw vectors, shape (..., 3)."""
        return (np.asarray(raw, dtype=float) - np.asarray(self.bias)) @ np.asarray(self.matrix).T


class GyroCalibration(SensorCalibration):
    """Gyroscope: also subtracts the g-sensitivity times calibrated acceleration."""

    g_sensitivity: Mat3 | None = None

    def apply_with_acc(self, raw: Arr, acc_g: Arr) -> Arr:
        """Calibrated rate (deg/s) from raw rate and calibrated acceleration (g)."""
        out = self.apply(raw)
        if self.g_sensitivity is not None:
            out = out - np.asarray(acc_g, dtype=float) @ np.asarray(self.g_sensitivity).T
        return out


class Calibration(BaseModel):
    """The whole calibration file."""

    model_config = ConfigDict(extra="allow")

    format: Literal["imulab-calibration"] = "imulab-calibration"
    version: Literal[1] = 1
    accelerometer: SensorCalibration
    gyroscope: GyroCalibration
    magnetometer: SensorCalibration

    def apply(self, acc: Arr, gyro: Arr, mag: Arr) -> tuple[Arr, Arr, Arr]:
        """Calibrated (acc_g, gyro_dps, mag_uT) from raw arrays of shape (..., 3)."""
        acc_g = self.accelerometer.apply(acc)
        return acc_g, self.gyroscope.apply_with_acc(gyro, acc_g), self.magnetometer.apply(mag)

    def to_json(self) -> str:
        """The file's text, pretty-printed."""
        return json.dumps(self.model_dump(mode="json", exclude_none=True), indent=2) + "\n"


NO_GYROSCOPE_NOTE = (
    "gyroscope: the capture has no gyroscope (an accelerometer + magnetometer part): its "
    "section is the identity, marked fitted: false"
)


def uncalibrated_gyroscope() -> GyroCalibration:
    """The gyroscope section of a part without one: the identity, marked as not fitted."""
    return GyroCalibration(unit="deg/s", bias=[0.0] * 3, matrix=np.eye(3).tolist(), fitted=False)


def identity_calibration() -> Calibration:
    """A calibration that changes nothing."""
    eye = np.eye(3).tolist()
    return Calibration(
        accelerometer=SensorCalibration(unit="g", bias=[0.0] * 3, matrix=eye),
        gyroscope=GyroCalibration(unit="deg/s", bias=[0.0] * 3, matrix=eye),
        magnetometer=SensorCalibration(unit="uT", bias=[0.0] * 3, matrix=eye),
    )


def parse_calibration(text: str, source: str = "calibration") -> Calibration:
    """Parse and validate calibration JSON text."""
    raw = parse_versioned(
        text,
        source,
        format_name="imulab-calibration",
        version=1,
        noun="calibration",
        error=CalibrationError,
    )
    try:
        return Calibration.model_validate(raw)
    except ValidationError as exc:
        raise CalibrationError(f"{source} does not follow the calibration contract: {exc}") from exc


def load_calibration(path: str | Path) -> Calibration:
    """Read a calibration JSON file."""
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise CalibrationError(f"cannot read calibration {path}: {exc.strerror}") from exc
    return parse_calibration(text, str(path))
