"""Which orientation filter runs: one place that builds it from the rig config's [fusion]
table and the calibration's noise figures. The robust filter (fusion/robust.py) is the default
wherever the config does not name one; the Kalman and Mahony filters stay for comparison."""

from __future__ import annotations

from typing import Literal, Protocol

import numpy as np
from numpy.typing import NDArray

from imulab.calibration.contract import Calibration, NoiseFigures, NoiseModel
from imulab.fusion.eskf import EskfFilter, EskfNoise
from imulab.fusion.mahony import MahonyFilter, MahonyGains
from imulab.fusion.robust import RIG_PARAMS, RobustFilter, RobustParams, params_for
from imulab.rig.config import FusionConfig

Arr = NDArray[np.float64]
FilterKind = Literal["robust", "eskf", "mahony"]
FILTERS: tuple[FilterKind, ...] = ("robust", "eskf", "mahony")


class OrientationFilter(Protocol):
    """Calibrated samples in, R_world_imu out (q: w, x, y, z)."""

    initialised: bool
    mag_rejected: int

    def update(self, gyro_dps: Arr, acc_g: Arr, mag_uT: Arr, dt_s: float) -> Arr: ...


def configured_kind(fusion: FusionConfig) -> FilterKind:
    """The config's filter where its [fusion] table names one, else the robust filter."""
    return fusion.filter if "filter" in fusion.model_fields_set else "robust"


def eskf_noise(
    noise: NoiseFigures | None, fusion: FusionConfig, model: NoiseModel | None = None
) -> EskfNoise:
    """The filter's noise from the calibration's per-sample figures (the defaults, a
    datasheet MPU-9250's, where the calibration has none), the gyro bias's random walk from
    the measured noise model where it determined one (else the config's), and the config's
    tolerances."""
    default = EskfNoise()
    figures = noise or NoiseFigures()
    gyro_model = model.sensors.get("gyroscope") if model is not None else None
    walk = gyro_model.random_walk if gyro_model is not None else None
    return EskfNoise(
        acc_g=figures.acc_g or default.acc_g,
        gyro_dps=figures.gyro_dps or default.gyro_dps,
        mag_uT=figures.mag_uT or default.mag_uT,
        bias_walk_dps=walk or fusion.gyro_bias_walk_dps,
        acc_norm_tolerance=fusion.acc_norm_tolerance,
        mag_norm_tolerance=fusion.mag_norm_tolerance,
    )


def make_filter(
    kind: FilterKind,
    field_world: Arr,
    fusion: FusionConfig,
    noise: NoiseFigures | None = None,
    gains: MahonyGains | None = None,
    noise_model: NoiseModel | None = None,
    robust: RobustParams | None = None,
) -> OrientationFilter:
    """A fresh filter of `kind` in the world frame of `field_world` (µT); `gains` overrides
    the config's Mahony gains, `robust` the robust filter's defaults."""
    if kind == "robust":
        return RobustFilter.for_field(field_world, robust)
    if kind == "eskf":
        return EskfFilter(field_world, eskf_noise(noise, fusion, noise_model))
    return MahonyFilter(field_world, gains or MahonyGains.from_config(fusion))


def sigma_deg(filt: OrientationFilter) -> float:
    """The filter's 1σ orientation uncertainty (deg); NaN for a filter that keeps none."""
    return filt.sigma_deg if isinstance(filt, EskfFilter | RobustFilter) else float("nan")


def robust_params(cal: Calibration, rig_sweep: bool = False) -> RobustParams:
    """The robust filter's parameters for readings calibrated by `cal`; `rig_sweep`: the
    readings are a sweep of the rig (poses between servo moves: `RIG_PARAMS`)."""
    gyro = cal.gyroscope
    std = gyro.bias_std if gyro.fitted is not False else None
    base = RIG_PARAMS if rig_sweep else None
    return params_for(None if std is None else np.asarray(std, dtype=float), base)
