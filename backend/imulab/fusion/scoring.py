"""How far the fused orientation is from the rig's own: the DH orientation at the measured
joint angles, through the mount the fit found."""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel
from scipy.spatial.transform import Rotation

from imulab.calibration.contract import Calibration
from imulab.calibration.poses import FitError
from imulab.data.sweep_csv import SweepData
from imulab.fusion.filters import (
    FilterKind,
    OrientationFilter,
    configured_kind,
    make_filter,
    robust_params,
    sigma_deg,
)
from imulab.fusion.mahony import MahonyGains
from imulab.fusion.robust import RobustFilter, RobustParams
from imulab.rig.config import FusionConfig, RigConfig
from imulab.rig.kinematics import RigKinematics
from imulab.so3 import matrix_from_wxyz

Arr = NDArray[np.float64]
SETTLING_S = 2.0  # the filter's start is not scored
DEFAULT_GAINS = MahonyGains()


PLAUSIBLE_GRAVITY = 0.05  # calibrated gravity at rest within 5 % of 1 g


def check_same_device(cal: Calibration, data: SweepData) -> None:
    """Refuse a calibration that makes this IMU's gravity implausible: another device's."""
    still = data.pose >= 0
    if not still.any():
        return
    acc = cal.accelerometer.apply(data.acc_g[still], data.temp_c[still])
    norm = float(np.median(np.linalg.norm(acc, axis=1)))
    if abs(norm - 1.0) > PLAUSIBLE_GRAVITY:
        raise FitError(
            f"with this calibration gravity reads {norm:.3f} g at rest: it belongs to "
            "another IMU (or the sweep's units are off)"
        )


def servo_field_imu(data: SweepData, mounts: dict[int, Arr], kinematics: RigKinematics) -> Arr:
    """(n, 3) servo 2's field in the IMU frame at every row (µT), from the rig's calibration;
    zero where the rig has none."""
    g = kinematics.geometry
    if not (any(g.servo2_field_uT) or any(g.holding_field_uT)):
        return np.zeros((len(data), 3))
    field_tool = kinematics.servo_fields_tool(data.q_deg, data.torque_on.astype(bool))
    R_tool_imu = _mount_rotations(mounts, data.mount)
    out: Arr = np.einsum("kji,kj->ki", R_tool_imu, field_tool)
    return out


def _mount_rotations(mounts: dict[int, Arr], mount: NDArray[np.integer[Any]]) -> Arr:
    """(n, 3, 3) R_tool_imu of every row's mount."""
    out = np.empty((len(mount), 3, 3))
    for m in np.unique(mount):
        out[mount == m] = mounts[int(m)]
    return out


def fuse(
    sensors: Calibration,
    data: SweepData,
    field_world: Arr,
    gains: MahonyGains = DEFAULT_GAINS,
    rig_field_imu: Arr | None = None,
    kind: FilterKind = "mahony",
    fusion: FusionConfig | None = None,
    robust: RobustParams | None = None,
) -> Arr:
    """(n, 3, 3) fused R_world_imu for every row (fuse_track's orientation)."""
    return fuse_track(sensors, data, field_world, gains, rig_field_imu, kind, fusion, robust)[0]


def fuse_track(
    sensors: Calibration,
    data: SweepData,
    field_world: Arr,
    gains: MahonyGains = DEFAULT_GAINS,
    rig_field_imu: Arr | None = None,
    kind: FilterKind = "mahony",
    fusion: FusionConfig | None = None,
    robust: RobustParams | None = None,
) -> tuple[Arr, Arr]:
    """((n, 3, 3) fused R_world_imu, (n,) its 1σ in degrees, NaN for Mahony) for every row,
    with `sensors` applied to the readings and the rig's own field (`rig_field_imu`, µT per
    row) taken off the magnetometer's; the filter starts again at each remount. The robust
    filter runs with `robust`, else the rig's set on a sweep with joint angles."""
    if not (data.has_magnetometer and data.has_gyroscope):
        missing = "magnetometer" if not data.has_magnetometer else "gyroscope"
        raise FitError(f"{data.source} has no {missing}: fusion needs all three sensors")
    acc, gyro, mag = sensors.apply(data.acc_g, data.gyro_dps, data.mag_uT, data.temp_c)
    if rig_field_imu is not None:
        mag = mag - rig_field_imu
    fusion = fusion or FusionConfig()

    def fresh() -> OrientationFilter:
        return make_filter(kind, field_world, fusion, sensors.noise, gains, sensors.noise_model)

    dt = np.diff(data.t, prepend=data.t[0])
    if kind == "robust":  # the compiled loop over each mount's rows, fresh at each remount
        quats, sigmas = np.empty((len(data), 4)), np.empty(len(data))
        cuts = [0, *(np.flatnonzero(np.diff(data.mount)) + 1), len(data)]
        params = robust or robust_params(sensors, rig_sweep=data.has_joint_angles)
        for a, b in itertools.pairwise(cuts):
            step = dt[a:b].copy()
            step[0] = step[1] if b - a > 1 else 0.01
            mount_filter = RobustFilter.for_field(field_world, params)
            track = mount_filter.run(gyro[a:b], acc[a:b], mag[a:b], step)
            quats[a:b], sigmas[a:b] = track.q, track.sigma_deg[:, 0]
        return matrix_from_wxyz(quats), sigmas
    filt = fresh()
    quats = np.empty((len(data), 4))
    sigmas = np.empty(len(data))
    for i in range(len(data)):
        if i > 0 and data.mount[i] != data.mount[i - 1]:
            filt = fresh()  # remounted: start again
        quats[i] = filt.update(gyro[i], acc[i], mag[i], float(dt[i]))
        sigmas[i] = sigma_deg(filt)
    return matrix_from_wxyz(quats), sigmas


def orientation_errors(
    fused: Arr, data: SweepData, mounts: dict[int, Arr], kinematics: RigKinematics
) -> Arr:
    """Angle (deg) between fused and the rig's orientation (level frame) per row."""
    reference = np.matmul(
        kinematics.R_level_tools(data.q_deg), _mount_rotations(mounts, data.mount)
    )
    relative = np.einsum("kji,kjl->kil", fused, reference)
    return np.degrees(np.linalg.norm(Rotation.from_matrix(relative).as_rotvec(), axis=1))


class ScoredPart(BaseModel):
    """The fused orientation's angle to the rig's over one part of a sweep, degrees (None
    where the part has no scored samples)."""

    rms_deg: float | None
    max_deg: float | None
    samples: int

    @classmethod
    def of(cls, err_deg: Arr) -> ScoredPart:
        if not len(err_deg):
            return cls(rms_deg=None, max_deg=None, samples=0)
        rms = float(np.sqrt(np.mean(err_deg**2)))
        return cls(rms_deg=rms, max_deg=float(err_deg.max()), samples=len(err_deg))


class OrientationScore(BaseModel):
    """One calibration's score: while the rig holds a pose, and while it moves."""

    static: ScoredPart
    moving: ScoredPart


def score(
    calibrations: dict[str, Calibration],
    reference: Calibration,
    data: SweepData,
    rig: RigConfig,
    gains: MahonyGains | None = None,
    kind: FilterKind | None = None,
    robust: RobustParams | None = None,
) -> dict[str, OrientationScore]:
    """RMS and max error, static and moving, for each named calibration of the sensors,
    through the filter `kind` (default: the rig config's; the robust one with `robust`, else
    with each calibration's rig set)."""
    if not data.has_joint_angles:
        raise FitError(f"{data.source} has no joint angles to score against")
    mounts, field = reference.rig_frame("scoring against the rig")
    kinematics = RigKinematics(rig, reference.rig_geometry())  # the rig its mounts belong to
    rig_field = servo_field_imu(data, mounts, kinematics)
    gains = gains or MahonyGains.from_config(rig.fusion)
    check_same_device(reference, data)
    # each mount's first seconds are the filter's start, not scored
    starts = {int(m): float(data.t[data.mount == m][0]) for m in np.unique(data.mount)}
    scored = data.t >= np.array([starts[int(m)] for m in data.mount]) + SETTLING_S
    out: dict[str, OrientationScore] = {}
    for name, cal in calibrations.items():
        fused = fuse(
            cal,
            data,
            field,
            gains,
            rig_field,
            kind or configured_kind(rig.fusion),
            rig.fusion,
            robust,
        )
        err = orientation_errors(fused, data, mounts, kinematics)
        out[name] = OrientationScore(
            static=ScoredPart.of(err[scored & (data.pose >= 0)]),
            moving=ScoredPart.of(err[scored & (data.pose < 0)]),
        )
    return out
