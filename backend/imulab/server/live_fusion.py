"""Fusion on the live stream: the active calibration applied to each sample, the filter's
orientation (the robust filter unless the rig config names another, with its 1σ and the
per-sample flags: at rest, gravity used, field used or disturbed, heading free), and its angle
to the rig's DH orientation when there is a rig.

On a calibrated rig (its geometry: the tilt, servo 2's axis, the pots, servo 2's magnets)
the rig's orientation is the one the rig calibration gives, in the level frame, and servo
2's field (which turns with link 1, so no IMU calibration can remove it) is taken off the
calibrated field before the filter sees it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from imulab.calibration.contract import Calibration
from imulab.devices.interfaces import ImuSample
from imulab.fusion.filters import (
    OrientationFilter,
    configured_kind,
    make_filter,
    robust_params,
    sigma_deg,
)
from imulab.fusion.robust import (
    FIELD_DISTURBED,
    FIELD_USED,
    GRAVITY_USED,
    HEADING_FREE,
    REST,
    RobustFilter,
)
from imulab.fusion.scoring import PLAUSIBLE_GRAVITY
from imulab.fusion.triad import north_frame_field
from imulab.rig.config import RigConfig, RigGeometry
from imulab.rig.kinematics import RigKinematics
from imulab.server.messages import (
    Fused,
    FusedNote,
    FusedOrientation,
    FusionFlags,
    RobustFusedOrientation,
)
from imulab.so3 import angle_deg, matrix_from_unit_wxyz

Arr = NDArray[np.float64]
PLAUSIBILITY_SAMPLES = 200  # about three seconds of the stream


@dataclass(frozen=True)
class FusionStep:
    """One sample fused: what the live stream says of it and, where the filter gave an
    orientation, R_world_imu (world ← IMU) for the 3D view and Foxglove."""

    message: Fused
    R_world_imu: Arr | None = None


class LiveFusion:
    """One filter per active calibration; `note` says what the view cannot show, and why."""

    def __init__(
        self, cal_id: str, cal: Calibration, rig: RigConfig, geometry: RigGeometry | None = None
    ) -> None:
        """`geometry`: the rig as calibrated (its latest rig calibration), else the one the
        calibration's own fit found, else the nominal chain."""
        self.cal_id, self.cal = cal_id, cal
        self.kinematics = RigKinematics(rig, geometry or cal.rig_geometry())
        self.mounts = cal.mount_rotations()
        field = cal.earth_field
        self.field_world: Arr | None = (
            None if field is None else np.asarray(field.world_uT, dtype=float)
        )
        self.fusion = rig.fusion
        self.kind = configured_kind(rig.fusion)
        self.filter: OrientationFilter | None = None
        self._gravity: list[float] = []
        self.note: str | None = (
            None
            if self.mounts
            else (
                "no rig comparison: this calibration has no mount rotations (fit it with the full "
                "method); the fused orientation is shown on its own"
            )
        )
        self._last_t: float | None = None
        self._mount: int | None = None
        self._rig_q: tuple[float, float] | None = None  # the joint angles `_rig` is for
        self._rig: tuple[Arr, Arr] = (np.eye(3), np.zeros(3))

    def _rig_at(self, q_deg: tuple[float, float]) -> tuple[Arr, Arr]:
        """(R_level_tool, servo 2's field at the tool µT) at measured joint angles q_deg, kept
        for the next sample: still joints (a hold, an idle rig) are most of a stream."""
        if q_deg != self._rig_q:
            R_level_tools, fields_tool = self.kinematics.tool_frames(
                np.array([q_deg]), np.array([True])
            )
            self._rig = (R_level_tools[0], fields_tool[0])
            self._rig_q = q_deg
        return self._rig

    def _start(self, acc: Arr, mag: Arr) -> OrientationFilter:
        if self.field_world is None and self.kind == "robust":
            # no rig frame: ENU, y magnetic north, as `imulab fuse`
            return RobustFilter(robust_params(self.cal))
        if self.field_world is None:
            self.field_world = north_frame_field(acc, mag)  # no rig frame: the first sample's
        return make_filter(
            self.kind,
            self.field_world,
            self.fusion,
            self.cal.noise,
            noise_model=self.cal.noise_model,
            # the rig's frame: the IMU turns on the servos (their turns held out of gravity)
            robust=robust_params(self.cal, rig_sweep=True),
        )

    def update(
        self, sample: ImuSample, q_deg: tuple[float, float] | None, mount: int
    ) -> FusionStep:
        raw = np.array([[*sample.acc_g, *sample.gyro_dps, *sample.mag_uT]])
        six_axis = self.kind == "robust" and np.isfinite(raw[:, :6]).all()
        if not np.isfinite(raw).all() and not six_axis:
            return FusionStep(
                FusedNote(
                    note="the stream lacks a gyroscope or a magnetometer: no fused orientation"
                )
            )
        if not np.isfinite(raw[:, 6:]).all():  # the robust filter: inclination only
            self.note = "no magnetometer: inclination only, the heading is free"
        temp = np.array([sample.temp_c], dtype=float)
        acc, gyro, mag = (a[0] for a in self.cal.apply(raw[:, :3], raw[:, 3:6], raw[:, 6:], temp))
        R_tool_imu = self.mounts.get(mount)
        if q_deg is not None and R_tool_imu is not None:
            mag = mag - R_tool_imu.T @ self._rig_at(q_deg)[1]
        if len(self._gravity) < PLAUSIBILITY_SAMPLES:
            self._gravity.append(float(np.linalg.norm(acc)))
            if len(self._gravity) == PLAUSIBILITY_SAMPLES:
                g = float(np.median(self._gravity))
                if abs(g - 1.0) > PLAUSIBLE_GRAVITY:
                    self.note = (
                        f"with this calibration gravity reads {g:.2f} g: it belongs to "
                        "another IMU? The fused orientation is not trustworthy"
                    )
        if self._mount is not None and mount != self._mount:
            self.filter = None  # remounted by hand: a turn the gyro did not see, start again
        self._mount = mount
        if self.filter is None:
            self.filter = self._start(acc, mag)
        dt = 0.0 if self._last_t is None else max(0.0, sample.t_s - self._last_t)
        self._last_t = sample.t_s
        w, x, y, z = self.filter.update(gyro, acc, mag, dt)
        sigma = sigma_deg(self.filter)
        R_fused = matrix_from_unit_wxyz(w, x, y, z)
        note, error_deg = self.note, None
        if q_deg is not None and mount in self.mounts:
            R_rig = self._rig_at(q_deg)[0] @ self.mounts[mount]
            error_deg = angle_deg(R_fused.T @ R_rig)
        elif q_deg is not None and self.mounts:
            note = f"mount {mount} is not in this calibration: no rig comparison"
        common = FusedOrientation(
            wxyz=(float(w), float(x), float(y), float(z)),
            calibration=self.cal_id,
            note=note,
            filter=self.kind,
            sigma_deg=None if np.isnan(sigma) else float(sigma),
            error_deg=error_deg,
        )
        if isinstance(self.filter, RobustFilter):
            return FusionStep(robust_orientation(common, self.filter), R_fused)
        return FusionStep(common, R_fused)


def robust_orientation(common: FusedOrientation, filt: RobustFilter) -> RobustFusedOrientation:
    """`common` with the robust filter's σ parts (deg; heading None where free) and this
    sample's flags."""
    _, inclination, heading = filt.sigmas_deg
    f = filt.flags
    return RobustFusedOrientation(
        **dict(common),
        sigma_inclination_deg=inclination,
        sigma_heading_deg=None if np.isnan(heading) else heading,
        flags=FusionFlags(
            rest=bool(f & REST),
            gravity_used=bool(f & GRAVITY_USED),
            field_used=bool(f & FIELD_USED),
            field_disturbed=bool(f & FIELD_DISTURBED),
            heading_free=bool(f & HEADING_FREE),
        ),
    )
