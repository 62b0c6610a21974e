"""The robust orientation filter: gyroscope strapdown, gravity low-passed in an almost-inertial
frame, rest detection with the gyro bias estimated there, the field's norm and dip learned from
the data with a disturbance rejection that always ends, and a 1σ from the same pieces. The loop
is compiled (_core.c, whose header names the frames and pieces); this module holds its
parameters (`RobustParams`), its state (an opaque buffer) and the unit and frame conversions.

World frames: ENU with y along magnetic north (the core's own, as BROAD and VQF), NED, or a
frame given by its field (the rig's: z up, the field's horizontal part fixes the heading).
"""

from __future__ import annotations

import ctypes
import math
from dataclasses import astuple, dataclass, field, replace
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from imulab.fusion.core import library

Arr = NDArray[np.float64]
G_MPS2 = 9.80665
Frame = Literal["enu", "ned", "rig"]
FRAMES: tuple[Frame, ...] = ("enu", "ned", "rig")

# per-sample flags (the core's)
REST, GRAVITY_USED, FIELD_USED, FIELD_DISTURBED, HEADING_FREE = 1, 2, 4, 8, 16


@dataclass(frozen=True)
class RobustParams:
    """The core's parameters in its units (s, rad, m/s²), in the core's order. The defaults
    serve every recording but the rig's own sweeps (`RIG_PARAMS`): BROAD's 30 trials are
    scored with them."""

    tau_acc_s: float = 3.0
    tau_mag_s: float = 9.0
    acc_reject_mps2: float = 150.0  # beyond ±15 g (a clipped impact) kept out of the low-pass
    acc_turn_rad_s: float = 0.0  # gravity's weight halves at this turn rate (0: off; the rig's)
    acc_turn_max_s: float = 2.0  # ... for this long at most between quiet spells
    rest_gyr_rad_s: float = math.radians(2.0)
    rest_acc_mps2: float = 0.5
    rest_time_s: float = 1.5
    rest_lp_tau_s: float = 0.5
    bias_tau_rest_s: float = 3.0
    bias_tau_motion_s: float = 0.0
    bias_max_rad_s: float = math.radians(2.0)
    mag_lp_tau_s: float = 0.05
    mag_norm_tol: float = 0.05
    mag_dip_tol_rad: float = math.radians(10.0)
    mag_ref_tau_s: float = 20.0
    mag_new_time_s: float = 20.0
    mag_new_min_gyr_rad_s: float = math.radians(20.0)
    mag_max_reject_s: float = 60.0
    mag_init_s: float = 3.0
    sig_floor_rad: float = math.radians(0.7)
    sig_bias0_rad_s: float = math.radians(0.3)
    sig_bias_walk: float = math.radians(0.01)
    sig_acc_corr_s: float = 0.001
    sig_mag_dir_rad: float = math.radians(1.0)
    sig_inc0_rad: float = math.radians(2.0)
    sig_gyr_scale: float = 0.0005

    def as_c(self) -> ctypes.Array[ctypes.c_double]:
        values = astuple(self)
        if len(values) != library().imulab_fusion_n_params():
            raise RuntimeError("RobustParams and _core.c disagree on the parameters")
        return (ctypes.c_double * len(values))(*values)


# The rig's own sweeps: the IMU holds still at each pose between short servo turns about axes
# it sits off. Each turn's centripetal acceleration points at the axis all through the turn,
# so it does not average out in I as a hand's accelerations do: the turn weight keeps it out
# and the strapdown carries the turn (29°/s halves gravity's weight). Gravity at a pose is then
# clean, and what is left to correct is the fitted gyroscope's error over each turn (0.1–0.7 %
# of a 50–270° move): half the hand-held time constant corrects it within a pose or two. By
# hand (BROAD's trials) this set would lose ~5 % to the defaults, which stay BROAD's.
RIG_PARAMS = RobustParams(tau_acc_s=1.5, acc_turn_rad_s=0.5)


def params_for(gyro_bias_std_dps: Arr | None, base: RobustParams | None = None) -> RobustParams:
    """The defaults with the initial bias uncertainty the calibration knows (its gyroscope
    bias's 1σ, RMS over the axes), where it knows one."""
    base = base or RobustParams()
    if gyro_bias_std_dps is None:
        return base
    rms = float(np.sqrt(np.mean(np.square(gyro_bias_std_dps))))
    return replace(base, sig_bias0_rad_s=math.radians(max(rms, 0.02)))


def heading_offset(field_world: Arr) -> Arr:
    """q_world_enu (w, x, y, z) for a z-up world whose field is `field_world`: the turn about z
    that takes ENU's y (magnetic north) to the field's horizontal direction."""
    fx, fy = float(field_world[0]), float(field_world[1])
    psi = math.atan2(-fx, fy)
    return np.array([math.cos(psi / 2), 0.0, 0.0, math.sin(psi / 2)])


Q_NED_ENU = np.array([0.0, math.sqrt(0.5), math.sqrt(0.5), 0.0])


def qmul(a: Arr, b: Arr) -> Arr:
    """Hamilton products of (…, 4) quaternions (w, x, y, z), broadcast."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


@dataclass
class FusedTrack:
    """A recording's fused orientation: q (n, 4) of R_world_sensor, 1σ (n, 3: total,
    inclination, heading; deg; heading NaN where free) and the flags (n,)."""

    q: Arr
    sigma_deg: Arr
    flags: NDArray[np.int32]


@dataclass
class RobustFilter:
    """Feed calibrated samples in order (`update`, the OrientationFilter protocol), or a whole
    recording (`run`, the compiled loop end to end). `q_world_enu` turns the core's ENU output
    into the world asked for (identity: ENU)."""

    params: RobustParams = field(default_factory=RobustParams)
    q_world_enu: Arr = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    initialised: bool = False
    mag_rejected: int = 0
    flags: int = 0
    sigmas_deg: tuple[float, float, float] = (math.nan, math.nan, math.nan)

    def __post_init__(self) -> None:
        lib = library()
        self._lib = lib
        self._p = self.params.as_c()
        self._state = ctypes.create_string_buffer(lib.imulab_fusion_state_size())
        self._q = (ctypes.c_double * 4)()
        self._sig = (ctypes.c_double * 3)()
        self._gyr, self._acc, self._mag = ((ctypes.c_double * 3)() for _ in range(3))
        self._qw = tuple(float(v) for v in self.q_world_enu)

    @classmethod
    def for_field(cls, field_world: Arr, params: RobustParams | None = None) -> RobustFilter:
        """A filter whose world is the z-up frame in which the Earth field is `field_world`."""
        return cls(params or RobustParams(), heading_offset(np.asarray(field_world, float)))

    @property
    def bias_dps(self) -> Arr:
        """The gyro bias estimate (°/s, sensor frame)."""
        out = (ctypes.c_double * 3)()
        self._lib.imulab_fusion_bias(self._state, out)
        return np.degrees(np.array(out[:]))

    @property
    def sigma_deg(self) -> float:
        return self.sigmas_deg[0]

    def update(self, gyro_dps: Arr, acc_g: Arr, mag_uT: Arr | None, dt_s: float) -> Arr:
        """One sample (°/s, g, µT or None); returns q (w, x, y, z) of R_world_sensor."""
        gyr, acc, mag = self._gyr, self._acc, self._mag
        gx, gy, gz = gyro_dps
        gyr[0], gyr[1], gyr[2] = math.radians(gx), math.radians(gy), math.radians(gz)
        ax, ay, az = acc_g
        acc[0], acc[1], acc[2] = ax * G_MPS2, ay * G_MPS2, az * G_MPS2
        has_mag = False
        if mag_uT is not None:
            mx, my, mz = mag_uT
            has_mag = math.isfinite(mx + my + mz)
            mag[0], mag[1], mag[2] = mx, my, mz
        self.flags = self._lib.imulab_fusion_step(
            self._state, self._p, gyr, acc, mag if has_mag else None, dt_s, self._q, self._sig
        )
        self.initialised = True
        if has_mag and not self.flags & FIELD_USED:
            self.mag_rejected += 1
        s0, s1, s2 = self._sig
        self.sigmas_deg = (math.degrees(s0), math.degrees(s1), math.degrees(s2))
        # q_world_enu ⊗ q_enu_sensor, in floats: this runs per live sample
        aw, ax_, ay_, az_ = self._qw
        bw, bx, by, bz = self._q
        return np.array(
            [
                aw * bw - ax_ * bx - ay_ * by - az_ * bz,
                aw * bx + ax_ * bw + ay_ * bz - az_ * by,
                aw * by - ax_ * bz + ay_ * bw + az_ * bx,
                aw * bz + ax_ * by - ay_ * bx + az_ * bw,
            ]
        )

    def run(self, gyro_dps: Arr, acc_g: Arr, mag_uT: Arr | None, dt_s: Arr) -> FusedTrack:
        """A whole recording (n samples) through the compiled loop, continuing this state."""
        n = len(dt_s)
        gyr = np.ascontiguousarray(np.radians(gyro_dps), dtype=np.float64)
        acc = np.ascontiguousarray(np.asarray(acc_g) * G_MPS2, dtype=np.float64)
        mag = None if mag_uT is None else np.ascontiguousarray(mag_uT, dtype=np.float64)
        dt = np.ascontiguousarray(dt_s, dtype=np.float64)
        q = np.empty((n, 4))
        sig = np.empty((n, 3))
        flags = np.empty(n, dtype=np.int32)
        D = ctypes.POINTER(ctypes.c_double)

        def ptr(a: Arr) -> ctypes._Pointer[ctypes.c_double]:
            return a.ctypes.data_as(D)

        self._lib.imulab_fusion_run(
            self._state,
            self._p,
            n,
            ptr(gyr),
            ptr(acc),
            None if mag is None else ptr(mag),
            ptr(dt),
            ptr(q),
            ptr(sig),
            flags.ctypes.data_as(ctypes.POINTER(ctypes.c_int)),
        )
        if n:
            self.initialised = True
            self.flags = int(flags[-1])
            if mag is not None:
                self.mag_rejected += int(np.count_nonzero(~flags & FIELD_USED))
        q = qmul(self.q_world_enu, q)
        q *= np.where(q[:, :1] < 0, -1.0, 1.0)
        return FusedTrack(q, np.degrees(sig), flags)
