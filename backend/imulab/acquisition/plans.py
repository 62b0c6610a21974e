"""Sweep plans: a grid over q1 × q2, repeated per mount, checked against the rig's limits."""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from imulab.rig.config import RigConfig

MAX_POSES = 20000
MAX_HOLD_S = 48 * 3600.0
NOMINAL_RATE_HZ = 57600 / 10 / 85  # the seed rig's IMU lines per second
_DURATION_UNITS = {"": 1.0, "s": 1.0, "m": 60.0, "min": 60.0, "h": 3600.0}
MAX_ANGLE_DEG = 3600.0  # no joint turns ten times round: beyond is a typo, not a plan
Angle = Annotated[float, Field(ge=-MAX_ANGLE_DEG, le=MAX_ANGLE_DEG)]


class PlanError(ValueError):
    """A plan that cannot run on this rig; the message names the problem."""


class GridAxis(BaseModel):
    """Angles start, start+step, … up to stop (inclusive), degrees in the DH convention."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    start_deg: Angle
    stop_deg: Angle
    step_deg: Annotated[float, Field(gt=0, le=2 * MAX_ANGLE_DEG)]

    @model_validator(mode="after")
    def _check(self) -> GridAxis:
        if self.stop_deg < self.start_deg:
            raise ValueError("stop_deg must not be below start_deg")
        span = (self.stop_deg - self.start_deg) / self.step_deg  # 1e-320 steps: inf
        if not span < MAX_POSES:
            raise ValueError(
                f"{span:.3g} angles from {self.start_deg:g}° to {self.stop_deg:g}° in "
                f"{self.step_deg:g}° steps: more than the {MAX_POSES} poses a plan may have"
            )
        return self

    @property
    def count(self) -> int:
        """How many angles the axis visits (without listing them)."""
        return int(np.floor((self.stop_deg - self.start_deg) / self.step_deg + 1e-9)) + 1

    def values(self) -> list[float]:
        return [round(self.start_deg + i * self.step_deg, 9) for i in range(self.count)]


class SweepPlan(BaseModel):
    """A static-pose sweep: the grid, samples per pose, settling, speed and mounts."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    name: Annotated[str, Field(max_length=80)] = "custom"
    q1: GridAxis
    q2: GridAxis
    samples_per_pose: Annotated[int, Field(ge=1, le=10000)]
    settle_s: Annotated[float, Field(ge=0.0, le=60.0)] = 0.5
    speed_rpm: Annotated[float, Field(gt=0.0, le=59.0)] = 30.0
    serpentine: bool = True
    mounts: Annotated[int, Field(ge=1, le=16)] = 1
    # At each mount's last pose, record it again with servo 2's torque released: the field
    # its holding current makes at the IMU is the difference (the rig's calibration).
    torque_check: bool = False
    # A static hold (the IMU's noise: imulab noise): the plan's one pose held this long,
    # recorded in chunks of samples_per_pose samples, each stored as it completes.
    hold_s: Annotated[float, Field(gt=0.0, le=MAX_HOLD_S)] | None = None
    # A warm-up (the biases' temperature): each mount's grid visited this many times, every
    # other time backwards, so every orientation is seen at many temperatures while the
    # IMU warms and temperature is not aliased with orientation.
    cycles: Annotated[int, Field(ge=1, le=1000)] = 1

    def cycled_grid(self) -> list[tuple[float, float]]:
        """One mount's poses over all its cycles: the grid, then back, then again…; a move
        between cycles is the one between neighbours, a single joint's."""
        grid = self.grid()
        if len(grid) <= 1:
            return grid * self.cycles
        out = list(grid)
        for cycle in range(1, self.cycles):
            out += (grid[::-1] if cycle % 2 == 1 else grid)[1:]
        return out

    def grid(self) -> list[tuple[float, float]]:
        """(q1, q2) of one mount's poses, in the order they are visited.

        Serpentine order reverses q2 on every other q1 row, so consecutive poses are
        neighbours and servo 2 never swings back across its whole range.
        """
        poses: list[tuple[float, float]] = []
        for row, q1 in enumerate(self.q1.values()):
            q2s = self.q2.values()
            if self.serpentine and row % 2 == 1:
                q2s = q2s[::-1]
            poses.extend((q1, q2) for q2 in q2s)
        return poses

    @model_validator(mode="after")
    def _one_pose_held(self) -> SweepPlan:
        if self.hold_s is not None and (
            self.q1.count != 1
            or self.q2.count != 1
            or self.mounts != 1
            or self.torque_check
            or self.cycles != 1
        ):
            raise ValueError(
                "a static hold (hold_s) holds one pose on one mount: give q1 and q2 a single "
                "angle (start = stop), one mount, one cycle and no torque check"
            )
        return self

    def hold_chunks(self, rate_hz: float = NOMINAL_RATE_HZ) -> int:
        """How many chunks of samples_per_pose a hold records at the IMU's `rate_hz`."""
        assert self.hold_s is not None
        return max(1, math.ceil(self.hold_s * rate_hz / self.samples_per_pose))

    @model_validator(mode="after")
    def _not_too_many(self) -> SweepPlan:
        total = self.poses_per_mount() * self.mounts
        if total > MAX_POSES:
            raise ValueError(f"the plan has {total} poses; the limit is {MAX_POSES}")
        return self

    def poses_per_mount(self) -> int:
        if self.hold_s is not None:
            return self.hold_chunks()
        grid = self.q1.count * self.q2.count
        # every cycle after the first skips the pose it starts at (where the last one ended)
        cycled = grid + (self.cycles - 1) * (grid - 1) if grid > 1 else grid * self.cycles
        return cycled + (1 if self.torque_check else 0)

    def check_against(self, rig: RigConfig) -> None:
        """Raise PlanError if any pose is outside a joint's limits or mounts are undefined."""
        for axis, joint in zip((self.q1, self.q2), rig.joints, strict=True):
            for q in (axis.start_deg, axis.start_deg + (axis.count - 1) * axis.step_deg):
                if not joint.min_deg - 1e-9 <= q <= joint.max_deg + 1e-9:
                    raise PlanError(
                        f"plan {self.name!r}: {joint.name} = {q:g}° is outside the joint's "
                        f"limits {joint.min_deg:g}–{joint.max_deg:g}°"
                    )
        if self.mounts > len(rig.mounts):
            raise PlanError(
                f"plan {self.name!r} asks for {self.mounts} mounts; rig {rig.name!r} "
                f"defines {len(rig.mounts)}"
            )
        total = self.poses_per_mount() * self.mounts
        if total > MAX_POSES:
            raise PlanError(f"plan {self.name!r} has {total} poses; the limit is {MAX_POSES}")


PRESETS: dict[str, SweepPlan] = {
    # The thesis: 10° steps, servo 1 over 270°, servo 2 over 300°, 20 samples per pose.
    "seed": SweepPlan(
        name="seed",
        q1=GridAxis(start_deg=0, stop_deg=270, step_deg=10),
        q2=GridAxis(start_deg=0, stop_deg=300, step_deg=10),
        samples_per_pose=20,
        settle_s=0.5,
    ),
    # The IMU's noise: one pose held (an hour unless --duration says otherwise), in 10 s
    # chunks at the seed rig's line rate.
    "static": SweepPlan(
        name="static",
        q1=GridAxis(start_deg=135, stop_deg=135, step_deg=1),
        q2=GridAxis(start_deg=150, stop_deg=150, step_deg=1),
        samples_per_pose=678,
        settle_s=2.0,
        hold_s=3600.0,
    ),
    # The biases' temperature: from a cold start, a coarse grid cycled while the IMU warms
    # (about 20 min a mount on the seed rig); the last mount's cycles at the warm end.
    "warmup": SweepPlan(
        name="warmup",
        q1=GridAxis(start_deg=0, stop_deg=270, step_deg=90),
        q2=GridAxis(start_deg=0, stop_deg=300, step_deg=60),
        samples_per_pose=20,
        settle_s=0.5,
        cycles=40,
    ),
    # Small enough for tests and demos; still spreads gravity and the field for a fit.
    "quick": SweepPlan(
        name="quick",
        q1=GridAxis(start_deg=0, stop_deg=270, step_deg=90),
        q2=GridAxis(start_deg=0, stop_deg=300, step_deg=60),
        samples_per_pose=10,
        settle_s=0.3,
    ),
}


@dataclass(frozen=True)
class PlannedPose:
    """One static pose of a sweep; `index` is unique across the whole run. `torque` False:
    the pose recorded with servo 2's torque released (the torque check)."""

    index: int
    mount: int
    q1_deg: float
    q2_deg: float
    torque: bool = True


def expand(plan: SweepPlan, rate_hz: float = NOMINAL_RATE_HZ) -> list[PlannedPose]:
    """Every pose of the run in order, mount by mount (each mount's torque check last); a
    hold's chunks at the IMU's `rate_hz`, all at its one pose."""
    grid = plan.cycled_grid()
    if plan.hold_s is not None:
        q1, q2 = grid[0]
        return [PlannedPose(i, 0, q1, q2) for i in range(plan.hold_chunks(rate_hz))]
    per_mount = plan.poses_per_mount()
    poses = []
    for mount in range(plan.mounts):
        first = mount * per_mount
        poses += [PlannedPose(first + i, mount, q1, q2) for i, (q1, q2) in enumerate(grid)]
        if plan.torque_check and grid:
            q1, q2 = grid[-1]
            poses.append(PlannedPose(first + len(grid), mount, q1, q2, torque=False))
    return poses


def parse_duration(text: str) -> float:
    """'3h', '90m', '600s' or '600' into seconds; PlanError naming the text otherwise."""
    match = re.fullmatch(r"\s*([0-9]*\.?[0-9]+)\s*(s|m|min|h|)\s*", text)
    seconds = float(match.group(1)) * _DURATION_UNITS[match.group(2)] if match else math.nan
    if not 0 < seconds <= MAX_HOLD_S:
        raise PlanError(
            f"--duration {text!r}: give a length like 3h, 90m or 600s, up to "
            f"{MAX_HOLD_S / 3600:.0f} h"
        )
    return seconds


def resolve_plan(spec: str, mounts: int | None = None) -> SweepPlan:
    """A preset name or a TOML file path into a plan; `mounts` overrides the plan's count."""
    if spec in PRESETS:
        plan = PRESETS[spec]
    else:
        path = Path(spec)
        if not path.is_file():
            known = ", ".join(PRESETS)
            raise PlanError(f"plan {spec!r} is neither a preset ({known}) nor a file")
        try:
            raw = tomllib.loads(path.read_text())
            plan = SweepPlan.model_validate({"name": path.stem, **raw})
        except tomllib.TOMLDecodeError as exc:
            raise PlanError(f"plan file {spec} is not valid TOML: {exc}") from exc
        except ValidationError as exc:
            raise PlanError(f"plan file {spec} is invalid: {exc}") from exc
    if mounts is not None:
        try:
            plan = SweepPlan.model_validate({**plan.model_dump(), "mounts": mounts})
        except ValidationError as exc:
            raise PlanError(f"invalid mount count {mounts}: {exc}") from exc
    return plan
