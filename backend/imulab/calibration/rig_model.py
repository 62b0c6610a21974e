"""The rig as the full fit sees it: its nominal chain, and the few parameters a bracket-built
rig gets wrong, estimated with the IMU's.

Per static pose k (measured angles q, mount m, servo 2's torque τ ∈ {0, 1}), in the frames
of `imulab.rig.kinematics`:

    up_tool(k)    = R_tool_base(q') R_base_level e_z           gravity, tilted base
    field_tool(k) = R_tool_base(q') B + R_tool_link1(q') (S + τ H)

with q' = gain·q + Σₖ aₖ sin(k q) + bₖ cos(k q), R_base_tool = Rz(q1') Rx(α1) E Rz(q2') Rx(α2),
E = Rx(ex) Ry(ey) servo 2's axis error, R_level_base = Rx(tx) Ry(ty) the base's tilt, B the
field in the base frame (the Earth's, and servo 1's magnets: fixed in the base, so they add
to it), S servo 2's magnets and H its coils' field while holding (both fixed in link 1).

What the IMU's own parameters and the rest of the chain absorb, and so is not estimated
(docs/calibration-model.md has the algebra):
- the joints' zero offsets: q1's turns the base about servo 1's axis, which the field's and
  the tilt's azimuths absorb; q2's turns the tool about servo 2's axis, which each mount's
  rotation absorbs;
- servo 2's axis error about link 1's y axis: link 1's y is servo 1's axis (α1 = −90°), so
  that turn is q1's zero offset; only the error about x (out of square) is the rig's;
- servo 1's field: constant in the base, part of B; so is servo 2's along link 1's y (servo
  1's axis, about which link 1 turns);
- the component of S (and H) along servo 2's axis with one mount: constant in the sensor,
  part of the hard iron (a second mount turns it differently and separates them);
- H without torque-check poses: only S + H is seen.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import pairwise

import numpy as np
from numpy.typing import NDArray

from imulab.calibration.poses import FitError, PoseStats
from imulab.rig.calibration import RigCalibration
from imulab.rig.config import HARMONICS, RigConfig, RigGeometry
from imulab.rig.kinematics import (
    UP_WORLD,
    chain_rotations,
    level_from_base,
    mount_transform,
    true_joints_rad,
)
from imulab.so3 import rot_x, rot_y, skew

Arr = NDArray[np.float64]
Frames = tuple[Arr, Arr, Arr]  # (R_base_tool, up_tool, servo field_tool µT)
DIFF_RAD = np.radians(0.01)


@dataclass(frozen=True)
class RigLayout:
    """Slices of the rig's block (its own vector, at the end of the fit's; all empty: the
    nominal chain)."""

    tilt: slice
    axis: slice
    gain: slice
    harmonics: slice
    servo2_field: slice
    holding_field: slice
    size: int

    @classmethod
    def of(cls, start: int, fitted: bool, holding: bool, axial: bool) -> RigLayout:
        servo2 = 2 if axial else 1
        sizes = [2, 1, 2, 4 * HARMONICS, servo2, 3 if holding else 0] if fitted else [0] * 6
        edges = np.cumsum([start, *sizes])
        cuts = [slice(int(a), int(b)) for a, b in pairwise(edges)]
        c_tilt, c_axis, c_gain, c_harm, c_servo2, c_hold = cuts
        return cls(c_tilt, c_axis, c_gain, c_harm, c_servo2, c_hold, size=int(sum(sizes)))

    def names(self) -> list[str]:
        if self.size == 0:
            return []
        harmonics = [
            f"rig q{j + 1} {kind}{k + 1}"
            for j in range(2)
            for k in range(HARMONICS)
            for kind in ("sin", "cos")
        ]
        return [
            "rig base tilt x",
            "rig base tilt y",
            "rig servo 2 axis x",
            "rig q1 gain",
            "rig q2 gain",
            *harmonics,
            "rig servo 2 field x",
            *(["rig servo 2 field z"] if self.servo2_field.stop - self.servo2_field.start > 1
              else []),
            *(["rig holding field x", "rig holding field y", "rig holding field z"]
              if self.holding_field.stop > self.holding_field.start else []),
        ]  # fmt: skip


class RigModel:
    """The rig's kinematics for a sweep's static poses, as a function of the fit's rig
    parameters (degrees, gains and µT, as RigGeometry holds them)."""

    def __init__(
        self,
        stats: PoseStats,
        rig: RigConfig,
        fitted: bool,
        previous: RigCalibration | None = None,
    ) -> None:
        """`previous`: the rig's last calibration, the prior (else the config's)."""
        if not np.isfinite(stats.q_deg).all():
            raise FitError("this sweep has no joint angles (q1, q2): use --method ellipsoid")
        self.rig = rig
        self.q_deg = stats.q_deg
        self.torque = stats.torque
        mount_ids, mount_index = np.unique(stats.mount, return_inverse=True)
        if mount_ids.max() >= len(rig.mounts):
            raise FitError(
                f"the sweep uses mount {mount_ids.max()}, rig {rig.name!r} defines "
                f"{len(rig.mounts)} (0–{len(rig.mounts) - 1})"
            )
        self.mount_ids, self.mount_index = mount_ids, mount_index
        self.R_tool_imu_nominal = np.array(
            [mount_transform(rig.mounts[m])[:3, :3] for m in mount_ids]
        )
        holding = fitted and bool((stats.torque < 0.5).any()) and bool((stats.torque > 0.5).any())
        # Servo 2's field along its own axis is constant in the tool frame: with one mount it
        # is constant in the sensor as well, hard iron to the data. It is then held at the
        # rig's last calibration's value (none: 0) and the hard iron takes the rest.
        self.axial_fitted = len(mount_ids) > 1
        self.axial_uT = 0.0
        if previous is not None and "rig servo 2 field z" not in previous.undetermined:
            self.axial_uT = float(previous.geometry.servo2_field_uT[2])
        # Without torque-off poses the coils' field is held where the rig's last torque
        # check put it (none: 0, and servo 2's field is its magnets' and coils' together).
        self.holding_held = previous is not None and previous.holding_field_measured
        self.holding_uT = (
            np.asarray(previous.geometry.holding_field_uT, dtype=float)
            if previous is not None and self.holding_held
            else np.zeros(3)
        )
        self.previous = previous
        self.layout = RigLayout.of(0, fitted, holding, self.axial_fitted)

    @property
    def size(self) -> int:
        return self.layout.size

    @property
    def has_holding_field(self) -> bool:
        """Torque-check poses let the fit tell servo 2's coils from its magnets."""
        return self.layout.holding_field.stop > self.layout.holding_field.start

    # --- priors ---------------------------------------------------------------------------
    def prior(self) -> tuple[Arr, Arr]:
        """(mean, σ) of the rig's block: the config's priors around the nominal chain, or
        the rig's last calibration, its σ widened by what a rig may drift between sweeps
        (never wider than the config's). What the last sweep did not determine stays at the
        config's σ."""
        lay, p, previous = self.layout, self.rig.fit.rig_priors, self.previous
        if lay.size == 0:
            return np.zeros(0), np.zeros(0)
        config_sigma = np.zeros(lay.size)
        drift = np.zeros(lay.size)
        for sl, config, allowance in (
            (lay.tilt, p.base_tilt_deg, p.drift_deg),
            (lay.axis, p.servo2_axis_deg, p.drift_deg),
            (lay.gain, p.pot_gain, p.drift_gain),
            (lay.harmonics, p.pot_harmonic_deg, p.drift_deg),
            (lay.servo2_field, p.servo_field_uT, p.drift_uT),
            (lay.holding_field, p.servo_field_uT, p.drift_uT),
        ):
            config_sigma[sl], drift[sl] = config, allowance
        if previous is None:
            return self._vector(RigGeometry()), config_sigma
        known = np.array([n not in set(previous.undetermined) for n in lay.names()])
        if not previous.holding_field_measured:
            known[lay.holding_field] = False
        last_sigma = np.hypot(self._vector(previous.std), drift)
        sigma = np.where(known, np.minimum(last_sigma, config_sigma), config_sigma)
        return self._vector(previous.geometry), sigma

    def _vector(self, g: RigGeometry) -> Arr:
        """A geometry as the rig's block (the fitted components only)."""
        lay = self.layout
        out = np.zeros(lay.size)
        out[lay.tilt] = g.base_tilt_deg
        out[lay.axis] = g.servo2_axis_deg[:1]
        out[lay.gain] = g.pot_gain
        out[lay.harmonics] = np.ravel(g.pot_harmonics_deg)
        field = [g.servo2_field_uT[0], g.servo2_field_uT[2]]
        out[lay.servo2_field] = field[: 2 if self.axial_fitted else 1]
        if self.has_holding_field:
            out[lay.holding_field] = g.holding_field_uT
        return out

    # --- the chain ------------------------------------------------------------------------
    def _unpack(self, params: Arr) -> tuple[Arr, Arr, Arr, Arr, Arr, Arr]:
        lay = self.layout
        if lay.size == 0:
            z2, z3 = np.zeros(2), np.zeros(3)
            return z2, z2, np.ones(2), np.zeros((2, 2 * HARMONICS)), z3, z3
        tilt = params[lay.tilt]
        axis = np.array([params[lay.axis][0], 0.0])  # about y: q1's zero (module docstring)
        gain = params[lay.gain]
        harmonics = params[lay.harmonics].reshape(2, 2 * HARMONICS)
        field = params[lay.servo2_field]
        sz = field[1] if self.axial_fitted else self.axial_uT
        servo2 = np.array([field[0], 0.0, sz])  # along y (servo 1's axis): part of B
        holding = params[lay.holding_field] if self.has_holding_field else self.holding_uT.copy()
        return tilt, axis, gain, harmonics, servo2, holding

    def frames(
        self, params: Arr, q_deg: Arr | None = None, dq_true_rad: Arr | None = None
    ) -> tuple[Arr, Arr, Arr]:
        """(R_base_tool (k, 3, 3), up_tool (k, 3), servo field in the tool frame (k, 3)) at
        the measured angles (or `q_deg`), the true angles moved by `dq_true_rad` (k, 2)."""
        return self._frames(params, q_deg, dq_true_rad)[0]

    def _frames(
        self, params: Arr, q_deg: Arr | None = None, dq_true_rad: Arr | None = None
    ) -> tuple[tuple[Arr, Arr, Arr], Arr, Arr]:
        """(`frames`, R_base_link1 (k, 3, 3), R_tool_link1 (k, 3, 3))."""
        tilt, axis, gain, harmonics, servo2, holding = self._unpack(params)
        q = self.q_deg if q_deg is None else q_deg
        q_true = true_joints_rad(q, np.zeros(2), gain, harmonics)  # zeros: absorbed
        if dq_true_rad is not None:
            q_true = q_true + dq_true_rad
        R_base_link1, R_base_tool = chain_rotations(q_true, list(self.rig.links), axis)
        up_base = level_from_base(tilt).T @ UP_WORLD
        up_tool = np.einsum("kji,j->ki", R_base_tool, up_base)
        R_tool_link1 = np.einsum("kji,kjl->kil", R_base_tool, R_base_link1)
        servo = servo2 + self.torque[:, None] * holding
        servo_tool = np.einsum("kij,kj->ki", R_tool_link1, servo)
        return (R_base_tool, up_tool, servo_tool), R_base_link1, R_tool_link1

    def frames_and_derivatives(self, params: Arr, field_base: Arr) -> tuple[Frames, Arr, Arr]:
        """`frames` at the measured angles, and by each of the rig block's parameters (per
        deg, gain or µT) the derivatives of up_tool and of the field in the tool frame,
        R_tool_base B + servo field_tool for the base-fixed field B (µT), analytic: (frames,
        d up_tool (k, 3, size), d field_tool (k, 3, size)).

        Turning a frame by a small angle δ about an axis a turns what it sees by −δ a×:
        q1' turns the chain about the base's z, servo 2's axis error about link 1's
        Ry(ey)ᵀ x, q2' about the tool's Rx(α2)ᵀ z (the servo's field, fixed in link 1,
        turning with the rest); the tilt turns gravity alone; servo 2's fields are linear."""
        lay = self.layout
        frames, R_base_link1, R_tool_link1 = self._frames(params)
        R_base_tool, up_tool, servo_tool = frames
        k = len(R_base_tool)
        d_up, d_field = np.zeros((k, 3, lay.size)), np.zeros((k, 3, lay.size))
        if lay.size == 0:
            return frames, d_up, d_field
        tilt, axis, *_ = self._unpack(params)
        l2 = self.rig.links[1]
        up_base = level_from_base(tilt).T @ UP_WORLD
        # per radian of the true joint angles
        z = np.array([0.0, 0.0, 1.0])
        field_tool = np.einsum("kji,j->ki", R_base_tool, field_base) + servo_tool
        # a × v as v [a]×ᵀ: np.cross's setup costs more than the product at these sizes
        d_up_q1 = -np.einsum("kji,j->ki", R_base_tool, skew(z) @ up_base)
        d_field_q1 = -np.einsum("kji,j->ki", R_base_tool, skew(z) @ field_base)
        a2 = rot_x(np.array(l2.alpha_rad)).T @ z
        d_up_q2, d_field_q2 = -up_tool @ skew(a2).T, -field_tool @ skew(a2).T
        for j, (cols, dq_dcol) in enumerate(self.joint_columns()):
            du, df = (d_up_q1, d_field_q1) if j == 0 else (d_up_q2, d_field_q2)
            d_up[:, :, cols] = du[:, :, None] * dq_dcol[:, None, :]
            d_field[:, :, cols] = df[:, :, None] * dq_dcol[:, None, :]
        # servo 2's axis error ex, in link 1: turns the tool's view of the base-fixed vectors
        per_deg = np.radians(1.0)
        b = rot_y(np.radians(np.array(axis[1]))).T @ np.array([1.0, 0.0, 0.0])
        for vector, out in ((up_base, d_up), (field_base, d_field)):
            in_link1 = np.einsum("kji,j->ki", R_base_link1, vector)
            out[:, :, lay.axis.start] = (
                -np.einsum("kij,kj->ki", R_tool_link1, in_link1 @ skew(b).T) * per_deg
            )
        # the base's tilt: up_base = (Rx(tx) Ry(ty))ᵀ e_z, d Rx(a)/da = Rx(a) [e_x]×, …
        tx, ty = np.radians(tilt)
        Rx, Ry = rot_x(np.array(tx)), rot_y(np.array(ty))
        for c, dR in (
            (lay.tilt.start, Rx @ skew(np.array([1.0, 0.0, 0.0])) @ Ry),
            (lay.tilt.start + 1, Rx @ Ry @ skew(np.array([0.0, 1.0, 0.0]))),
        ):
            d_up[:, :, c] = np.einsum("kji,j->ki", R_base_tool, dR.T @ UP_WORLD) * per_deg
        # servo2 = (f_x, 0, f_z) + τ·holding, fixed in link 1
        axes = [0, 2][: lay.servo2_field.stop - lay.servo2_field.start]
        for c, i in zip(range(lay.servo2_field.start, lay.servo2_field.stop), axes, strict=True):
            d_field[:, :, c] = R_tool_link1[:, :, i]
        for i, c in enumerate(range(lay.holding_field.start, lay.holding_field.stop)):
            d_field[:, :, c] = R_tool_link1[:, :, i] * self.torque[:, None]
        return frames, d_up, d_field

    def joint_columns(self) -> list[tuple[Arr, Arr]]:
        """Per joint j, the rig block's columns that act through its true angle q'_j alone
        (its pot's gain and harmonics) and d q'_j / d column (rad per unit) at each pose,
        (k, n): the fit's Jacobian gets them by the chain rule, one evaluation per joint."""
        lay = self.layout
        if lay.size == 0:
            return []
        q = np.radians(self.q_deg)
        per_joint = 2 * HARMONICS
        out = []
        for j in range(2):
            cols = [lay.gain.start + j]
            cols += [lay.harmonics.start + j * per_joint + i for i in range(per_joint)]
            d = [q[:, j]]
            for k in range(HARMONICS):
                d += [np.sin((k + 1) * q[:, j]), np.cos((k + 1) * q[:, j])]
            scale = np.array([1.0] + [np.radians(1.0)] * per_joint)  # harmonics are in deg
            out.append((np.array(cols), np.column_stack(d) * scale))
        return out

    def dq_frames(self, params: Arr) -> tuple[Arr, Arr, Arr]:
        """Derivatives per radian of q1 and q2 of frames()'s three outputs: (k, 2, …)."""
        outs = []
        for j in range(2):
            step = np.zeros(2)
            step[j] = np.degrees(DIFF_RAD)
            plus = self.frames(params, self.q_deg + step)
            minus = self.frames(params, self.q_deg - step)
            outs.append([(a - b) / (2 * DIFF_RAD) for a, b in zip(plus, minus, strict=True)])
        return tuple(np.stack([outs[0][i], outs[1][i]], axis=1) for i in range(3))  # type: ignore[return-value]

    def geometry(self, params: Arr, as_std: bool = False) -> RigGeometry:
        """The rig's parameters as a RigGeometry (the nominal where they were not fitted);
        `as_std`: `params` holds their σ (0 where not fitted)."""
        tilt, axis, gain, harmonics, servo2, holding = self._unpack(params)
        if as_std and not self.axial_fitted:
            servo2[2] = 0.0  # held, not fitted
        if as_std and not self.has_holding_field:
            holding = np.zeros(3)
        return RigGeometry(
            base_tilt_deg=tilt.tolist(),
            servo2_axis_deg=axis.tolist(),
            pot_gain=gain.tolist(),
            pot_harmonics_deg=harmonics.tolist(),
            servo2_field_uT=servo2.tolist(),
            holding_field_uT=holding.tolist(),
        )
