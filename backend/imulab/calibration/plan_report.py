"""What a plan check says (calibration/plan_check.py's `assess_plan`), as typed models: the
command line, the optimizer and the server (whose response models derive from these) read
it by attribute."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from imulab.calibration.contract import SensorObservability


class ReportModel(BaseModel):
    """Every field is in the JSON (a default is a value, not an absence): the schema says
    so, and the console's generated TypeScript types need no `?` where there is none."""

    model_config = ConfigDict(json_schema_serialization_defaults_required=True)


class NoiseAssumed(ReportModel):
    """The per-sample noise (1σ) the prediction assumes, at the rig's line rate."""

    acc_g: float
    mag_uT: float
    gyro_dps: float
    joint_deg: float


class FusedError(ReportModel):
    """The fused orientation's predicted error (RMS, deg), still and while moving."""

    static: float
    moving: float


class GyroPrediction(ReportModel):
    bias_std_dps: float
    matrix_std: list[list[float]]


class ThermalPrediction(ReportModel):
    warmup_c: float
    warmup_tau_s: float
    span_c: float = Field(description="the poses' predicted temperature span, °C")
    order: int
    determined: bool
    gyro_thermal_std_dps: list[float] = Field(description="σ of each order's coefficient")


class PlanReport(ReportModel):
    """A plan's predicted σ per parameter (the full method's Cramér–Rao bound), what it
    leaves undetermined, and its duration."""

    plan: str
    poses: int
    duration_s: float
    noise_assumed: NoiseAssumed
    noise_source: str = Field(description="datasheet, or the measured noise model's source")
    std: dict[str, float]
    gyroscope: GyroPrediction
    observability: dict[str, SensorObservability]
    notes: list[str]
    orientation_error_deg: float | None = Field(
        None, description="predicted held-out orientation error (RMS, TRIAD), degrees"
    )
    fused_error_deg: FusedError | None = Field(
        None, description="the fused orientation's predicted error (gyroscope, joints included)"
    )
    thermal: ThermalPrediction | None = Field(
        None, description="with an expected warm-up: the temperature model the plan allows"
    )
