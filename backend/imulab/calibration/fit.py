"""Fitting entry point: sweeps in, a calibration with its provenance out."""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from functools import partial

import numpy as np

from imulab import __version__
from imulab.calibration.contract import Calibration, FitReport, NoiseModel
from imulab.calibration.gyro_gate import gyro_moves
from imulab.calibration.method_names import DEFAULT_METHOD, METHOD_NAMES
from imulab.calibration.methods.ellipsoid import fit_ellipsoid
from imulab.calibration.methods.full import fit_full
from imulab.calibration.methods.seed import fit_seed
from imulab.calibration.poses import FitError, PoseStats, pose_stats, refuse_dead_channels
from imulab.calibration.quality import gates, residual_figures
from imulab.calibration.static_detection import label_poses
from imulab.data.mountings import MountPolicy, join_sweeps
from imulab.data.sweep_csv import SweepData
from imulab.rig.calibration import RigCalibration
from imulab.rig.config import RigConfig, load_rig_config

Method = Callable[[SweepData, PoseStats, RigConfig], tuple[Calibration, FitReport]]


def _seed(data: SweepData, stats: PoseStats, rig: RigConfig) -> tuple[Calibration, FitReport]:
    return fit_seed(stats)


METHODS: dict[str, Method] = {"full": fit_full, "seed": _seed, "ellipsoid": fit_ellipsoid}
assert tuple(METHODS) == METHOD_NAMES  # the command line's list, kept apart from the code
NEEDS_MAGNETOMETER = ("full", "seed")


def fit(
    sweeps: Sequence[SweepData],
    method: str = DEFAULT_METHOD,
    sources: Sequence[dict[str, str]] = (),
    rig: RigConfig | None = None,
    device: str | None = None,
    rig_prior: RigCalibration | None = None,
    noise_model: NoiseModel | None = None,
    mounts: MountPolicy = "auto",
) -> Calibration:
    """Fit `method` on one or more sweeps (fitted jointly, their mounts joined into
    physical mountings by `mounts`: see data.mountings) and stamp the result; `device`
    names the IMU (its history of calibrations is kept by that name); `rig_prior` is the
    rig's last calibration (the full method's prior for the rig's parameters); `noise_model`
    the IMU's measured noise (the full method's weights; carried by the calibration)."""
    try:
        fitter = METHODS[method]
    except KeyError:
        raise FitError(f"unknown method {method!r}; available: {', '.join(METHODS)}") from None
    if method == "full" and (rig_prior is not None or noise_model is not None):
        fitter = partial(fit_full, rig_prior=rig_prior, noise_model=noise_model)
    rig = rig or load_rig_config()
    joined = join_sweeps(sweeps, mounts, first_extra=len(rig.mounts))
    data = joined.data
    if method != "ellipsoid":  # the ellipsoid takes nothing of the rig's mounts
        rig = with_mountings(rig, joined.nominal)
    if method in NEEDS_MAGNETOMETER and not data.has_magnetometer:
        raise FitError(
            f"{data.source} has no magnetometer data; the {method} method needs it "
            "(use --method ellipsoid for a 6-axis IMU)"
        )
    _refuse_dead_channels(data)
    if method == "ellipsoid" and not (data.pose >= 0).any():  # find the still intervals
        gyro = data.gyro_dps if data.has_gyroscope else None
        data = replace(data, pose=label_poses(data.t, data.acc_g, gyro))
    try:
        cal, report = fitter(data, pose_stats(data), rig)
    except FitError:
        raise
    except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
        # scipy's "residuals are not finite", a singular matrix: data no model can fit
        raise FitError(f"the {method} fit of {data.source} failed numerically: {exc}") from exc
    if report.quality is None:
        report = _with_gates(report, cal, data, rig)
    if joined.notes:
        report = report.model_copy(update={"mountings": joined.notes})
    extra = {
        **({"device": device} if device else {}),
        "method": method,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "software": f"imulab {__version__}",
        "sources": list(sources),
        "report": report.model_dump(mode="json", exclude_none=True),
        **({"noise_model": noise_model.model_dump()} if noise_model is not None else {}),
    }
    return Calibration.model_validate({**cal.model_dump(), **extra})


def with_mountings(rig: RigConfig, nominal: dict[int, int]) -> RigConfig:
    """The rig with a mount for each further physical mounting (numbered after the rig's
    own, at the nominal rotation of the rig mount it repeats): a second mounting of mount 0
    is fitted with a rotation of its own."""
    for m in nominal.values():
        if not 0 <= m < len(rig.mounts):
            raise FitError(
                f"the sweep uses mount {m}, rig {rig.name!r} defines {len(rig.mounts)} "
                f"(0–{len(rig.mounts) - 1})"
            )
    extras = sorted(j for j in nominal if j >= len(rig.mounts))
    if not extras:
        return rig
    mounts, count = list(rig.mounts), dict.fromkeys(range(len(rig.mounts)), 1)
    for j in extras:
        count[nominal[j]] += 1
        base = rig.mounts[nominal[j]]
        name = f"{base.name} (mounting {count[nominal[j]]})"
        mounts.append(base.model_copy(update={"name": name}))
    return rig.model_copy(update={"mounts": mounts})


def _with_gates(report: FitReport, cal: Calibration, data: SweepData, rig: RigConfig) -> FitReport:
    """Residual figures and quality gates over the static poses, for the methods that do
    not compute their own (the gates are the same for every method)."""
    stats = pose_stats(data)
    acc = cal.accelerometer.apply(stats.acc_g, stats.temp_c)
    mag = cal.magnetometer.apply(stats.mag_uT, stats.temp_c) if data.has_magnetometer else None
    field = report.field_magnitude_uT
    if mag is not None and field is None:
        field = float(np.median(np.linalg.norm(mag, axis=1)))
    figures = residual_figures(acc, mag, field)
    gyro = gyro_moves(data, cal, rig.fit.joint_noise_deg, rig)
    return FitReport.model_validate(
        {
            **report.model_dump(exclude_none=True),
            "residuals": figures,
            "quality": gates(figures, rig.gates, gyro),
        }
    )


def _refuse_dead_channels(data: SweepData) -> None:
    refuse_dead_channels(data.acc_g, "accelerometer", data.source)
    if data.has_gyroscope:
        refuse_dead_channels(data.gyro_dps, "gyroscope", data.source)
    if data.has_magnetometer:
        refuse_dead_channels(data.mag_uT, "magnetometer", data.source)


def source_entry(name: str, content: bytes) -> dict[str, str]:
    """Provenance of one input sweep: its name and SHA-256."""
    return {"name": name, "sha256": hashlib.sha256(content).hexdigest()}
