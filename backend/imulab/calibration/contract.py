"""Contract 2: the calibration JSON (format "imulab-calibration", version 1).

Applying it to raw vectors in the sweep CSV's units gives all three sensors in one common
orthonormal sensor frame:
    acc  = matrix_a @ (raw_acc − bias_a)
    gyro = matrix_g @ (raw_gyro − bias_g) − g_sensitivity @ acc
    mag  = matrix_m @ (raw_mag − bias_m)
imulab's own additions are typed fields here (uncertainties, the mounts and the Earth field
the rig fit found, the noise, the report, provenance); any other field a file carries is
kept as it is. The JSON is the same either way: fields without a value are left out.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from imulab.calibration.quality_report import QualityReport
from imulab.rig.calibration import RigCalibration
from imulab.rig.config import RigGeometry
from imulab.versioned_json import first_problem, parse_versioned

Arr = NDArray[np.float64]
Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Mat3 = Annotated[list[Vec3], Field(min_length=3, max_length=3)]


class CalibrationError(ValueError):
    """A calibration file that does not follow the contract."""


def _finite(values: list[Any]) -> list[Any]:
    if not np.all(np.isfinite(np.asarray(values, dtype=float))):
        raise ValueError("values must be finite numbers")
    return values


def _none_if_nan(value: float | None) -> float | None:
    return None if value is None or not np.isfinite(value) else float(value)


MAX_THERMAL_ORDER = 3  # as PX4's thermal calibration


def thermal_polynomial(coeffs: Arr, d: Arr | float) -> Arr:
    """Σₖ coeffs[k−1] d^k per axis: a bias's change at d = T − T₀ (coeffs (order, 3); d of
    shape (..., 1) or a scalar)."""
    return np.asarray(sum(c * np.power(d, k + 1) for k, c in enumerate(coeffs)), dtype=float)


class ThermalModel(BaseModel):
    """A bias's temperature polynomial: bias(T) = bias + Σₖ coeffs[k−1] (T − t_ref_c)^k, per
    axis, T the sample's `temp` (°C). imulab adds the span it was fitted over: outside
    [t_min_c, t_max_c] the bias holds at the nearer end (as PX4 clamps), since a polynomial
    extrapolates badly."""

    model_config = ConfigDict(extra="allow")

    t_ref_c: float
    coeffs: Annotated[list[Vec3], Field(min_length=1, max_length=MAX_THERMAL_ORDER)]
    coeffs_std: list[Vec3] | None = None
    t_min_c: float | None = None
    t_max_c: float | None = None

    _check_coeffs = field_validator("coeffs")(_finite)

    @field_validator("t_ref_c", "t_min_c", "t_max_c")
    @classmethod
    def _plausible(cls, value: float | None) -> float | None:
        if value is not None and not -100.0 <= value <= 200.0:
            raise ValueError(f"{value} °C is not a die temperature")
        return value

    @property
    def order(self) -> int:
        return len(self.coeffs)

    def clamped(self, temp_c: Arr) -> Arr:
        lo = -np.inf if self.t_min_c is None else self.t_min_c
        hi = np.inf if self.t_max_c is None else self.t_max_c
        return np.clip(np.asarray(temp_c, dtype=float), lo, hi)

    def offset(self, temp_c: Arr) -> Arr:
        """The bias's change (..., 3) at each temperature (..., ); 0 where it is NaN."""
        d = np.nan_to_num(self.clamped(temp_c) - self.t_ref_c, nan=0.0)[..., None]
        return thermal_polynomial(np.asarray(self.coeffs, dtype=float), d)


class SensorCalibration(BaseModel):
    """Affine model of one sensor: calibrated = matrix @ (raw − bias(T))."""

    model_config = ConfigDict(extra="allow")

    unit: str
    bias: Vec3
    matrix: Mat3
    bias_std: Vec3 | None = None  # 1σ of each parameter, where the method knows it
    matrix_std: Mat3 | None = None
    fitted: bool | None = None  # False: the identity, for a sensor the data did not have
    thermal: ThermalModel | None = None  # the bias's temperature dependence, where fitted

    _check_bias = field_validator("bias")(_finite)
    _check_matrix = field_validator("matrix")(_finite)

    def bias_at(self, temp_c: Arr | None = None) -> Arr:
        """The bias (..., 3) at each temperature (°C, shape (...,)); without a temperature,
        or without a thermal model, the bias at t_ref_c."""
        bias = np.asarray(self.bias, dtype=float)
        if self.thermal is None or temp_c is None:
            return bias
        return bias + self.thermal.offset(np.asarray(temp_c, dtype=float))

    def apply(self, raw: Arr, temp_c: Arr | None = None) -> Arr:
        """Calibrate raw vectors, shape (..., 3), at the samples' temperatures (°C, (...,))."""
        raw = np.asarray(raw, dtype=float)
        return (raw - self.bias_at(temp_c)) @ np.asarray(self.matrix).T


class GyroCalibration(SensorCalibration):
    """Gyroscope: also subtracts the g-sensitivity times calibrated acceleration."""

    g_sensitivity: Mat3 | None = None
    g_sensitivity_std: Mat3 | None = None

    def apply_with_acc(self, raw: Arr, acc_g: Arr, temp_c: Arr | None = None) -> Arr:
        """Calibrated rate (deg/s) from raw rate and calibrated acceleration (g)."""
        out = self.apply(raw, temp_c)
        if self.g_sensitivity is not None:
            out = out - np.asarray(acc_g, dtype=float) @ np.asarray(self.g_sensitivity).T
        return out


class _Open(BaseModel):
    """Typed where imulab reads it; other fields kept as they are."""

    model_config = ConfigDict(extra="allow")


class MountFit(_Open):
    """Where the rig fit found the IMU on one mount: R_tool_imu (IMU axes in the tool frame)."""

    mount: int
    name: str = ""
    R_tool_imu: Mat3
    rotation_from_nominal_deg: Vec3 | None = None
    rotation_std_deg: Vec3 | None = None


class EarthField(_Open):
    """The field fixed in the rig's base (the Earth's, and the rig's own magnets fixed with
    it), in the level world frame: z up (against gravity), x along the base's x axis turned
    level. On a tilted base this is not the base frame; mounts are relative to the tool."""

    world_uT: Vec3
    world_std_uT: Vec3 | None = None
    magnitude_uT: float | None = None
    dip_deg: float | None = None


class NoiseFigures(_Open):
    """Per-sample noise (1σ) the fit measured and used; None where a sensor is absent."""

    acc_g: float | None = None
    gyro_dps: float | None = None
    mag_uT: float | None = None
    joint_deg: float | None = None

    _finite_or_none = field_validator("acc_g", "gyro_dps", "mag_uT", "joint_deg")(_none_if_nan)


class AxisNoise(_Open):
    """One axis's noise terms from a static capture's Allan deviation (imulab noise)."""

    white_noise_density: float  # units/√Hz
    white_noise_density_std: float | None = None
    random_walk: float = 0.0  # units/√s
    random_walk_std: float | None = None
    random_walk_determined: bool = False
    bias_instability: float | None = None
    bias_instability_tau_s: float | None = None


class SensorNoiseModel(_Open):
    unit: str
    axes: dict[str, AxisNoise]

    @property
    def white_noise_density(self) -> float:
        """The largest axis's (units/√Hz)."""
        return max(a.white_noise_density for a in self.axes.values())

    @property
    def random_walk(self) -> float | None:
        """The largest determined axis's (units/√s); None where no axis determined it."""
        walks = [a.random_walk for a in self.axes.values() if a.random_walk_determined]
        return max(walks) if walks else None


class NoiseModel(_Open):
    """The IMU's measured noise model (`imulab noise` of a static capture), carried by a
    calibration (`imulab fit --noise`) for the fit's weights, the planner and the filter."""

    format: Literal["imulab-noise"] = "imulab-noise"
    version: Literal[1] = 1
    source: str | None = None
    rate_hz: float
    duration_s: float | None = None
    sensors: dict[str, SensorNoiseModel]

    def per_sample_sigma(self, sensor: str, rate_hz: float) -> float | None:
        """The white noise's 1σ per sample of a stream at `rate_hz` (σ = N √rate)."""
        model = self.sensors.get(sensor)
        return None if model is None else model.white_noise_density * float(np.sqrt(rate_hz))


class SensorObservability(_Open):
    parameters: int
    rank: int
    condition: float | None = None
    undetermined: list[str] = Field(default_factory=list)


class ThermalPoints(_Open):
    """One sensor's apparent bias per temperature bin (the poses' readings less what the
    fit explains otherwise), beside the order of its fitted polynomial (0: none)."""

    order: int
    temp_c: list[float]
    bias: list[Vec3]


class ThermalReport(_Open):
    """The temperatures a fit saw and how it modelled the biases in them."""

    t_ref_c: float
    span_c: Annotated[list[float], Field(min_length=2, max_length=2)]
    determined: bool  # the span determines the order fitted (else the priors hold it)
    modelled: bool = True  # False: the die held its temperature, the biases are constants
    accelerometer: ThermalPoints | None = None
    gyroscope: ThermalPoints | None = None


class FitReport(_Open):
    """What a fit says about itself: residuals, gates, what it left undetermined, notes.
    Each method fills what it computes; the rest stays None (left out of the JSON)."""

    poses: int | None = None
    mounts: int | None = None  # mounts the fit saw (full method)
    mountings: list[str] | None = None  # how the sweeps' physical mountings were joined
    chi2_per_dof: float | None = None  # full method
    gyro_moves_used: int | None = None  # full method: the moves its gyroscope fit used
    gyro_transitions_used: int | None = None  # ellipsoid: still-to-still turns used
    gyro_gravity_residual_deg_rms: float | None = None  # ellipsoid: gravity's turn unmatched
    gyro_determined: bool | None = None  # ellipsoid: could the data determine the gyroscope
    acc_norm_residual_mg_rms_per_sample: float | None = None  # ellipsoid
    acc_norm_residual_mg_rms_per_sample_diagonal_model: float | None = None  # ellipsoid
    dip_deg: float | None = None  # ellipsoid: the field's dip below the horizon
    notes: list[str] = Field(default_factory=list)
    quality: QualityReport | None = None  # the gates (calibration/quality_report.py)
    observability: dict[str, SensorObservability] | None = None
    residuals: dict[str, float] | None = None
    accelerometer_norm_residual_mg_rms: float | None = None
    magnetometer_norm_residual_uT_rms: float | None = None
    field_magnitude_uT: float | None = None
    rig: RigCalibration | None = None  # the rig's calibration from the same fit (full method)
    thermal: ThermalReport | None = None  # the temperatures seen (full method, with `temp`)


class SourceSweep(_Open):
    name: str
    sha256: str


class Calibration(BaseModel):
    """The whole calibration file."""

    model_config = ConfigDict(extra="allow")

    format: Literal["imulab-calibration"] = "imulab-calibration"
    version: Literal[1] = 1
    accelerometer: SensorCalibration
    gyroscope: GyroCalibration
    magnetometer: SensorCalibration
    device: str | None = None  # the IMU's name: its history is kept by it
    method: str | None = None
    created: str | None = None
    software: str | None = None
    sources: list[SourceSweep] | None = None
    frame: str | None = None  # what the common sensor frame is, in words
    mounts: list[MountFit] | None = None  # the rig fit's mounts (full method)
    earth_field: EarthField | None = None
    noise: NoiseFigures | None = None
    noise_model: NoiseModel | None = None  # measured at rest (imulab noise), where given
    report: FitReport | None = None

    def mount_rotations(self) -> dict[int, Arr]:
        """R_tool_imu per mount number (empty without a rig fit)."""
        return {m.mount: np.asarray(m.R_tool_imu, dtype=float) for m in self.mounts or []}

    def rig_geometry(self) -> RigGeometry | None:
        """The rig as the fit that made this calibration found it (its mounts are relative
        to that rig); None where the fit took the nominal chain."""
        rig = self.report.rig if self.report is not None else None
        return rig.geometry if rig is not None else None

    def rig_frame(self, what: str) -> tuple[dict[int, Arr], Arr]:
        """(R_tool_imu per mount, the Earth field in the world frame) of a full-method
        calibration; CalibrationError naming `what` needs them otherwise."""
        mounts = self.mount_rotations()
        if not mounts or self.earth_field is None:
            raise CalibrationError(
                f"{what} needs a full-method calibration (its mounts and the Earth field the "
                "rig fit found)"
            )
        return mounts, np.asarray(self.earth_field.world_uT, dtype=float)

    def apply(
        self, acc: Arr, gyro: Arr, mag: Arr, temp_c: Arr | None = None
    ) -> tuple[Arr, Arr, Arr]:
        """Calibrated (acc_g, gyro_dps, mag_uT) from raw arrays of shape (..., 3) and, where
        the calibration models the biases' temperature, the samples' temperatures (°C, (...,);
        None or NaN: the biases at their reference temperature, see thermal_note)."""
        acc_g = self.accelerometer.apply(acc, temp_c)
        return (
            acc_g,
            self.gyroscope.apply_with_acc(gyro, acc_g, temp_c),
            self.magnetometer.apply(mag, temp_c),
        )

    @property
    def thermal_sensors(self) -> list[str]:
        """The sensors whose biases this calibration models in temperature."""
        sections = {
            "accelerometer": self.accelerometer,
            "gyroscope": self.gyroscope,
            "magnetometer": self.magnetometer,
        }
        return [name for name, s in sections.items() if s.thermal is not None]

    def thermal_note(self, temp_c: Arr | None) -> str | None:
        """What a reader without (some) temperatures should be told, or None."""
        sensors = self.thermal_sensors
        if not sensors:
            return None
        missing = temp_c is None or not np.isfinite(np.asarray(temp_c, dtype=float)).all()
        if not missing:
            return None
        refs = ", ".join(
            f"{name} at {getattr(self, name).thermal.t_ref_c:.1f} °C" for name in sensors
        )
        return (
            f"the calibration models the biases' temperature, but the data have no temperature "
            f"(a `temp` column) for some or all samples: their biases are taken at the "
            f"calibration's reference ({refs})"
        )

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


def load_noise_model(path: str | Path) -> NoiseModel:
    """A noise report (`imulab noise --json`) as a NoiseModel; CalibrationError naming the
    file and the problem otherwise. The Allan curves it carries are dropped."""
    try:
        raw = json.loads(Path(path).read_text())
    except OSError as exc:
        raise CalibrationError(f"cannot read the noise model {path}: {exc.strerror}") from exc
    except json.JSONDecodeError as exc:
        raise CalibrationError(f"{path} is not JSON: {exc}") from exc
    if isinstance(raw, dict):
        for sensor in (raw.get("sensors") or {}).values():
            if isinstance(sensor, dict):
                sensor.pop("allan", None)
    try:
        return NoiseModel.model_validate(raw)
    except ValidationError as exc:
        raise CalibrationError(
            f"{path} is not an imulab noise model: {first_problem(exc)}"
        ) from exc
