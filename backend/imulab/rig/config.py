"""Rig configuration: DH links, joints (servo ids, limits, unit mapping), IMU mounts."""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

AX12_UNITS = 1024
AX12_RANGE_DEG = 300.0
AX12_DEG_PER_UNIT = AX12_RANGE_DEG / (AX12_UNITS - 1)

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Vec2 = Annotated[list[float], Field(min_length=2, max_length=2)]
HARMONICS = 2  # Fourier terms per joint in a potentiometer's nonlinearity (sin, cos each)


class RigConfigError(ValueError):
    """A rig config file that is missing, unreadable or inconsistent."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class DHLink(_Strict):
    """One standard-DH link: A = Rz(q + theta_offset) Tz(d) Tx(a) Rx(alpha)."""

    d_m: float
    a_m: float
    alpha_rad: float
    theta_offset_deg: float = 0.0


class JointConfig(_Strict):
    """A servo-driven joint; q_deg = sign * (unit - zero_unit) * AX12_DEG_PER_UNIT."""

    name: str
    servo_id: Annotated[int, Field(ge=0, le=253)]
    min_deg: float
    max_deg: float
    zero_unit: Annotated[int, Field(ge=0, lt=AX12_UNITS)]
    sign: Annotated[int, Field(ge=-1, le=1)] = 1

    @model_validator(mode="after")
    def _check_range(self) -> JointConfig:
        if self.sign == 0:
            raise ValueError(f"joint {self.name}: sign must be +1 or -1")
        if self.min_deg >= self.max_deg:
            raise ValueError(f"joint {self.name}: min_deg must be below max_deg")
        for q in (self.min_deg, self.max_deg):
            unit = self.unit_from_deg(q)
            if not 0 <= round(unit) < AX12_UNITS:
                raise ValueError(
                    f"joint {self.name}: {q}° maps to servo unit {unit:.0f}, outside 0–1023"
                )
        return self

    def unit_from_deg(self, q_deg: float) -> float:
        """Servo position units (unrounded) for the DH angle q_deg."""
        return self.zero_unit + self.sign * q_deg / AX12_DEG_PER_UNIT

    def deg_from_unit(self, unit: float) -> float:
        """DH angle in degrees for a servo position in units."""
        return self.sign * (unit - self.zero_unit) * AX12_DEG_PER_UNIT


class MountConfig(_Strict):
    """One physical mounting of the IMU on the tool: R_tool_imu as intrinsic xyz rpy, degrees."""

    name: str
    rpy_deg: Vec3
    offset_m: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 0.0])


class ImuLinkConfig(_Strict):
    """The IMU's serial link; its line rate caps the sample rate."""

    model: str = "MPU-9250"
    baud: Annotated[int, Field(gt=0)] = 57600
    line_bytes: Annotated[int, Field(gt=0)] = 85

    @property
    def sample_rate_hz(self) -> float:
        """Samples per second the link carries (8N1: 10 bits per byte)."""
        return self.baud / 10.0 / self.line_bytes


class RigGeometry(_Strict):
    """How a built rig differs from its nominal DH chain, and the rig's own magnetic field.

    The simulator's truth (a rig config's [simulator.build]) and a rig calibration's estimate
    have this form. Frames: `level` has gravity along +z; `base` is the DH chain's frame 0
    (servo 1's axis along z); `link1` turns with servo 1 and carries servo 2.
    """

    # R_level_base = Rx(x) Ry(y): the table is not level, so servo 1's axis is not vertical.
    base_tilt_deg: Vec2 = Field(default_factory=lambda: [0.0, 0.0])
    # Servo 2's axis turned by Rx(x) Ry(y) in link 1 (brackets: it is not square to servo 1).
    servo2_axis_deg: Vec2 = Field(default_factory=lambda: [0.0, 0.0])
    # The horns' zeros: q_true = zero + gain · q + Σₖ aₖ sin(k q) + bₖ cos(k q), per joint.
    joint_zero_deg: Vec2 = Field(default_factory=lambda: [0.0, 0.0])
    pot_gain: Vec2 = Field(default_factory=lambda: [1.0, 1.0])
    # [a1, b1, a2, b2] per joint, degrees: the potentiometer's low-order nonlinearity.
    pot_harmonics_deg: Annotated[list[list[float]], Field(min_length=2, max_length=2)] = Field(
        default_factory=lambda: [[0.0] * 2 * HARMONICS, [0.0] * 2 * HARMONICS]
    )
    # Fields at the IMU, µT: servo 2's magnets (fixed in link 1), servo 1's (fixed in the
    # base), servo 2's coils while its torque is on (fixed in link 1).
    servo2_field_uT: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 0.0])
    servo1_field_uT: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 0.0])
    holding_field_uT: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 0.0])

    @model_validator(mode="after")
    def _harmonics(self) -> RigGeometry:
        if any(len(h) != 2 * HARMONICS for h in self.pot_harmonics_deg):
            raise ValueError(f"pot_harmonics_deg: {2 * HARMONICS} terms per joint")
        return self


class SimulatorConfig(_Strict):
    """What the simulated rig gets wrong (the fit never reads this: it is the truth)."""

    build: RigGeometry = Field(default_factory=RigGeometry)
    # Where gear play leaves the output: against the last motion ("motion"), on the side the
    # load's weight pushes it ("load", as a servo holding a weight does), or anywhere in the
    # play, drawn afresh at every stop ("random").
    backlash: Literal["motion", "load", "random"] = "motion"
    gear_play_deg: Annotated[float, Field(ge=0.0, le=5.0)] = 0.15
    load_com_m: Vec3 = Field(default_factory=lambda: [0.02, 0.0, 0.05])  # in the tool frame
    # The part's noise, as a multiple of the datasheet's; a coarser accelerometer step than
    # the ±2 g range's 0.06 mg (±16 g: 0.49 mg), g.
    noise_scale: Annotated[float, Field(gt=0.0, le=100.0)] = 1.0
    acc_step_g: Annotated[float, Field(ge=0.0, le=0.01)] = 0.0
    # The biases wandering at rest (devices/sim/bias_drift.py), per axis. Off by default: the
    # full fit takes the biases as constant over a sweep. An MPU-9250 is of the order of
    # 2e-5 g/√s and 1e-3 °/s/√s of random walk, 5e-5 g and 3e-3 °/s of bias instability.
    acc_random_walk_g: Annotated[float, Field(ge=0.0, le=0.01)] = 0.0  # g/√s
    gyro_random_walk_dps: Annotated[float, Field(ge=0.0, le=1.0)] = 0.0  # °/s/√s
    acc_bias_instability_g: Annotated[float, Field(ge=0.0, le=0.1)] = 0.0
    gyro_bias_instability_dps: Annotated[float, Field(ge=0.0, le=10.0)] = 0.0
    bias_correlation_s: Annotated[float, Field(gt=0.0, le=1e5)] = 100.0
    # The die's temperature (devices/sim/thermal.py): from `die_start_c` at power-on it
    # rises by `self_heating_c` (the chip's own, time constant `self_heating_tau_s`) and
    # by `servo_heating_c` (the servos a few centimetres away, `servo_heating_tau_s`). No
    # warm-up by default: the die holds at its start.
    die_start_c: Annotated[float, Field(ge=-40.0, le=85.0)] = 30.0
    self_heating_c: Annotated[float, Field(ge=0.0, le=40.0)] = 0.0
    self_heating_tau_s: Annotated[float, Field(gt=0.0, le=1e5)] = 240.0
    servo_heating_c: Annotated[float, Field(ge=0.0, le=40.0)] = 0.0
    servo_heating_tau_s: Annotated[float, Field(gt=0.0, le=1e5)] = 900.0
    # Each bias's temperature coefficients, drawn per part and axis within ±these (the
    # MPU-9250's zero-g level moves up to ~1.5 mg/°C, its zero-rate output by hundredths
    # of a °/s per °C), with a curvature up to ±`thermal_curvature_per_c` of the linear
    # term per °C. The part's biases are its values at `thermal_ref_c`.
    acc_thermal_g_per_c: Annotated[float, Field(ge=0.0, le=0.01)] = 1.5e-3
    gyro_thermal_dps_per_c: Annotated[float, Field(ge=0.0, le=1.0)] = 0.03
    thermal_curvature_per_c: Annotated[float, Field(ge=0.0, le=1.0)] = 0.02
    thermal_ref_c: Annotated[float, Field(ge=-40.0, le=85.0)] = 30.0


class RigPriors(_Strict):
    """How far the fit lets a rig's parameters stray from nominal (1σ), before its data speak."""

    base_tilt_deg: Annotated[float, Field(gt=0.0)] = 1.0
    servo2_axis_deg: Annotated[float, Field(gt=0.0)] = 1.0
    pot_gain: Annotated[float, Field(gt=0.0)] = 0.01
    pot_harmonic_deg: Annotated[float, Field(gt=0.0)] = 0.3
    servo_field_uT: Annotated[float, Field(gt=0.0)] = 30.0
    # What a rig may drift between two sweeps, added to its last calibration's σ when that
    # is the prior (a bracket settles, the table is nudged; more is flagged as drift).
    drift_deg: Annotated[float, Field(gt=0.0)] = 0.05
    drift_gain: Annotated[float, Field(gt=0.0)] = 0.0005
    drift_uT: Annotated[float, Field(gt=0.0)] = 0.5


class FitConfig(_Strict):
    """What the rig-referenced fit assumes about the rig and the site."""

    # Measured joint angles are noisy: rounding to whole units (0.085° RMS) plus half the
    # gear play, so the reference itself is uncertain.
    joint_noise_deg: Annotated[float, Field(ge=0.0)] = 0.12
    # How far the box may sit from its nominal mount (1σ, per axis).
    mount_uncertainty_deg: Annotated[float, Field(gt=0.0)] = 2.0
    # Local field magnitude (e.g. from the World Magnetic Model). Without it the
    # magnetometer's overall scale is fixed by keeping the soft-iron matrix's determinant 1.
    earth_field_uT: Annotated[float, Field(gt=0.0)] | None = None
    # Only the planner uses this: the field's inclination (down positive), World Magnetic Model.
    earth_field_dip_deg: Annotated[float, Field(ge=-90.0, le=90.0)] = 25.0
    # The rig's own parameters, fitted with the IMU's (False: the nominal chain is taken as
    # exact, as before rigs were calibrated).
    rig_model: bool = True
    rig_priors: RigPriors = Field(default_factory=RigPriors)
    # The biases' polynomial order in the die's temperature (the sweep CSV's `temp`):
    # "auto" lets the span and the data choose (up to 3); 0 ignores the temperature.
    thermal_order: Literal["auto", 0, 1, 2, 3] = "auto"


class QualityGates(_Strict):
    """Pass/fail thresholds per sensor, reported with every calibration."""

    acc_norm_residual_mg: Annotated[float, Field(gt=0.0)] = 3.0
    mag_fit_error_percent: Annotated[float, Field(gt=0.0)] = 3.0  # MotionCal's "fit error"
    mag_coverage_percent: Annotated[float, Field(gt=0.0, le=100.0)] = 50.0
    mag_wobble_percent: Annotated[float, Field(gt=0.0)] = 5.0
    mag_variance_percent: Annotated[float, Field(gt=0.0)] = 5.0
    dip_spread_deg: Annotated[float, Field(gt=0.0)] = 1.5


class FusionConfig(_Strict):
    """The live orientation filter: which (an error-state Kalman filter driven by the
    calibration's noise, or Mahony's with fixed gains), Mahony's gains, and the tolerances."""

    filter: Literal["eskf", "mahony"] = "eskf"
    gyro_bias_walk_dps: Annotated[float, Field(gt=0.0)] = 1e-3  # °/s/√s (eskf; imulab noise)
    kp: Annotated[float, Field(ge=0.0)] = 1.0  # 1/s
    ki: Annotated[float, Field(ge=0.0)] = 0.02  # 1/s²
    mag_norm_tolerance: Annotated[float, Field(gt=0.0)] = 0.1
    mag_dip_tolerance_deg: Annotated[float, Field(gt=0.0)] = 5.0
    acc_norm_tolerance: Annotated[float, Field(gt=0.0)] = 0.1


class PortsConfig(_Strict):
    """Where a real rig's devices are: a path, a /dev/serial/by-id link or serial:<number>."""

    servos: str | None = None
    servo_baud: Annotated[int, Field(gt=0)] = 1_000_000
    # How late a status packet may come beyond its transfer time, halved: an FTDI adapter's
    # latency timer (16 ms by default; 1 ms once set low, more for a slow hub).
    servo_latency_ms: Annotated[float, Field(gt=0, le=1000)] = 16.0
    imu: str | None = None
    # No complete IMU line for this long is a stalled stream (unplugged, or the Teensy stopped).
    imu_stall_s: Annotated[float, Field(gt=0, le=60)] = 1.0


class RigConfig(_Strict):
    """A whole rig: its DH chain, two joints and the IMU mounts it supports."""

    name: str
    description: str = ""
    links: Annotated[list[DHLink], Field(min_length=2, max_length=2)]
    joints: Annotated[list[JointConfig], Field(min_length=2, max_length=2)]
    mounts: Annotated[list[MountConfig], Field(min_length=1)]
    imu: ImuLinkConfig = Field(default_factory=ImuLinkConfig)
    fit: FitConfig = Field(default_factory=FitConfig)
    gates: QualityGates = Field(default_factory=QualityGates)
    ports: PortsConfig = Field(default_factory=PortsConfig)
    fusion: FusionConfig = Field(default_factory=FusionConfig)
    simulator: SimulatorConfig = Field(default_factory=SimulatorConfig)


BUILT_IN = ("seed", "bracket-rig", "warming-rig")  # rig configs shipped with imulab, by name


def load_rig_config(path: str | Path | None = None) -> RigConfig:
    """Read a rig config TOML; None reads the seed rig shipped with imulab, and a built-in's
    name (seed, bracket-rig, warming-rig) that one."""
    try:
        if path is None or str(path) in BUILT_IN:
            name = "seed" if path is None else str(path)
            text = resources.files("imulab.rig").joinpath(f"configs/{name}.toml").read_text()
            source = f"built-in {name} rig"
        else:
            text = Path(path).read_text()
            source = str(path)
        raw = tomllib.loads(text)
    except FileNotFoundError as exc:
        raise RigConfigError(f"rig config not found: {path}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise RigConfigError(f"rig config {source} is not valid TOML: {exc}") from exc
    try:
        return RigConfig.model_validate(raw)
    except ValidationError as exc:
        raise RigConfigError(f"rig config {source} is invalid: {exc}") from exc
