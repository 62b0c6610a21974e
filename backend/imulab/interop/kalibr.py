"""Kalibr's imu.yaml (and the same figures for VINS, OpenVINS, ORB-SLAM3) from a noise report.

Kalibr wants one continuous-time figure per sensor, in SI units:
    accelerometer_noise_density  m/s²/√Hz     accelerometer_random_walk  m/s³/√Hz
    gyroscope_noise_density      rad/s/√Hz    gyroscope_random_walk      rad/s²/√Hz
The noise density is the Allan deviation's white-noise line at τ = 1 s (N), the random walk
its rising line's K. Each scalar is the largest of the three axes (Kalibr takes the sensor as
isotropic; the largest keeps its weighting honest for the worst axis); the per-axis figures
are in the JSON report.

No figure the capture did not determine is written as if it had: a random walk that a
capture too short (or a part too good) leaves undetermined is written as the largest walk
the capture allows, an upper bound, with a comment saying so. Kalibr then takes the walk as
no smaller than it may be, never as zero.
"""

from __future__ import annotations

import math
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from imulab.noise.allan import capture_needed_s
from imulab.noise.capture import NoiseReport, SensorNoise

G_MPS2 = 9.80665
TO_SI = {"accelerometer": G_MPS2, "gyroscope": math.pi / 180.0, "magnetometer": 1.0}
SI_UNIT = {
    "accelerometer": ("m/s^2/sqrt(Hz)", "m/s^3/sqrt(Hz)"),
    "gyroscope": ("rad/s/sqrt(Hz)", "rad/s^2/sqrt(Hz)"),
    "magnetometer": ("uT/sqrt(Hz)", "uT/s/sqrt(Hz)"),
}


def imu_yaml(report: NoiseReport, rostopic: str = "/imu0") -> str:
    """Kalibr's imu.yaml; NoiseError-free: a sensor the capture lacks is left out, a random
    walk the capture did not determine is written as its upper bound, so commented."""
    lines = [
        f"# imulab noise model of {report.source}: {report.duration_s / 3600:.2f} h static, "
        f"{report.samples} samples",
        "# continuous-time densities (Allan deviation fit); each the largest of its three axes",
        f"rostopic: {rostopic}",
        f"update_rate: {report.rate_hz:.3f}  # Hz, from the capture's timestamps",
    ]
    for sensor, key in (("accelerometer", "accelerometer"), ("gyroscope", "gyroscope")):
        noise = report.sensors.get(sensor)
        if noise is None:
            lines.append(f"# no {sensor} in the capture")
            continue
        density_unit, walk_unit = SI_UNIT[sensor]
        white, walk = _largest(noise)
        undetermined = "".join(
            axis for axis, t in zip("xyz", noise.terms, strict=True) if not t.random_walk_determined
        )
        lines.append(f"{key}_noise_density: {white:.6e}  # {density_unit}")
        note = (
            f" (an upper bound: not determined on {undetermined} by this capture; "
            "`imulab noise` says how long a capture would)"
            if undetermined
            else ""
        )
        lines.append(f"{key}_random_walk: {walk:.6e}  # {walk_unit}{note}")
    return "\n".join(lines) + "\n"


def _largest(noise: SensorNoise) -> tuple[float, float]:
    scale = TO_SI[noise.sensor]
    return (
        max(t.white for t in noise.terms) * scale,
        max(t.random_walk_figure for t in noise.terms) * scale,
    )


def _finite(value: float) -> float | None:
    return value if math.isfinite(value) else None


class _Figures(BaseModel):
    """Every field in the JSON (None included): the console's generated types need no `?`."""

    model_config = ConfigDict(json_schema_serialization_defaults_required=True)


class SIFigures(_Figures):
    white_noise_density: float
    random_walk: float
    units: list[str] = Field(description="the density's and the walk's")


class AxisNoiseReport(_Figures):
    """One axis's terms in the CSV's units (N units/√Hz, B units at its τ, K units/√s, R
    units/s), with their 1σ, and N and K in SI."""

    white_noise_density: float
    white_noise_density_std: float | None = None
    bias_instability: float | None = None
    bias_instability_tau_s: float | None = None
    random_walk: float = 0.0
    random_walk_std: float | None = None
    random_walk_determined: bool = False
    random_walk_upper: float | None = Field(
        None, description="the largest walk the capture allows (None: no bound)"
    )
    capture_needed_s: float | None = Field(
        None, description="the capture that would show the walk, s (None: no walk to show)"
    )
    rate_ramp_per_s: float = 0.0
    si: SIFigures


class AllanCurveReport(_Figures):
    tau_s: list[float]
    adev: list[float]
    lower: list[float]
    upper: list[float]


class SensorNoiseReport(_Figures):
    unit: str
    axes: dict[str, AxisNoiseReport]
    allan: list[AllanCurveReport] = Field(description="x, y, z: the overlapping Allan deviation")


class NoiseReportFile(_Figures):
    """The whole report (`imulab noise --json`; `imulab fit --noise` reads it as the
    calibration's NoiseModel): per axis N, B (with its τ), K and R with σ, in the CSV's units
    and in SI; the Allan deviation curves for plotting."""

    format: Literal["imulab-noise"] = "imulab-noise"
    version: Literal[1] = 1
    source: str
    rate_hz: float
    duration_s: float
    samples: int
    sensors: dict[str, SensorNoiseReport]
    warnings: list[str]


def noise_report_file(report: NoiseReport) -> NoiseReportFile:
    """The report's JSON, typed (NoiseReportFile)."""
    sensors = {}
    for name, noise in report.sensors.items():
        scale = TO_SI[name]
        axes = {
            axis: AxisNoiseReport(
                white_noise_density=term.white,
                white_noise_density_std=term.white_std,
                bias_instability=term.bias_instability,
                bias_instability_tau_s=term.bias_instability_tau_s,
                random_walk=term.random_walk,
                random_walk_std=term.random_walk_std,
                random_walk_determined=term.random_walk_determined,
                random_walk_upper=_finite(term.random_walk_upper),
                capture_needed_s=_finite(capture_needed_s(term.white, term.random_walk_figure)),
                rate_ramp_per_s=term.ramp,
                si=SIFigures(
                    white_noise_density=term.white * scale,
                    random_walk=term.random_walk * scale,
                    units=list(SI_UNIT[name]),
                ),
            )
            for axis, term in zip("xyz", noise.terms, strict=True)
        }
        curves = [
            AllanCurveReport(
                tau_s=curve.tau_s.tolist(),
                adev=curve.adev.tolist(),
                lower=curve.lower.tolist(),
                upper=curve.upper.tolist(),
            )
            for curve in noise.curves
        ]
        sensors[name] = SensorNoiseReport(unit=noise.unit, axes=axes, allan=curves)
    return NoiseReportFile(
        source=report.source,
        rate_hz=report.rate_hz,
        duration_s=report.duration_s,
        samples=report.samples,
        sensors=sensors,
        warnings=report.warnings,
    )


def report_json(report: NoiseReport) -> dict[str, Any]:
    """The report's JSON as data (NoiseReportFile's, every field written)."""
    return noise_report_file(report).model_dump()
