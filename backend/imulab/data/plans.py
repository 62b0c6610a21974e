"""Sweep plans: a grid over q1 × q2 repeated per mount, or an explicit list of poses (what the
optimizer writes), checked against the rig's limits pose by pose. `expand()` is the one seam
that turns any plan into the poses the executor visits."""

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


class PlanPose(BaseModel):
    """One pose of an explicit plan: the mount, the joints' angles (DH, degrees) and, where it
    says, its own sample count."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    mount: Annotated[int, Field(ge=0, le=15)] = 0
    q1_deg: Angle
    q2_deg: Angle
    samples: Annotated[int, Field(ge=1, le=10000)] | None = None


class Adaptive(BaseModel):
    """An adaptive sweep: refit as poses arrive, re-plan the rest on what was learnt, stop at
    the target (the predicted held-out orientation error, degrees) or when the budget of rig
    time (s) is spent."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    budget_s: Annotated[float, Field(gt=0.0, le=MAX_HOLD_S)]
    target_deg: Annotated[float, Field(gt=0.0, lt=90.0)] | None = None
    replan_every: Annotated[int, Field(ge=1, le=1000)] = 8  # poses between refits


class SweepPlan(BaseModel):
    """A static-pose sweep: a grid (q1 × q2, per mount) or an explicit pose list, samples per
    pose, settling, speed and mounts."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    name: Annotated[str, Field(max_length=80)] = "custom"
    q1: GridAxis | None = None
    q2: GridAxis | None = None
    # An explicit plan: these poses, visited in file order mount by mount (`mounts` then
    # follows from them); each may give its own sample count.
    poses: Annotated[list[PlanPose], Field(max_length=MAX_POSES)] | None = None
    # Adaptive: `poses` is the first spread; the sweep re-plans the rest as it goes.
    adaptive: Adaptive | None = None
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

    @model_validator(mode="before")
    @classmethod
    def _mounts_of_explicit_poses(cls, data: object) -> object:
        """An explicit plan's mounts are its poses' (a file need not repeat them)."""
        if (
            isinstance(data, dict)
            and data.get("poses")
            and "mounts" not in data
            and not data.get("adaptive")
        ):
            mounts = [p.get("mount", 0) if isinstance(p, dict) else p.mount for p in data["poses"]]
            if all(isinstance(m, int) for m in mounts):
                data = {**data, "mounts": max(mounts) + 1}
        return data

    @model_validator(mode="after")
    def _grid_or_poses(self) -> SweepPlan:
        if self.poses is not None:
            if self.q1 is not None or self.q2 is not None:
                raise ValueError("a plan is a grid (q1, q2) or a list of poses, not both")
            if not self.poses:
                raise ValueError("the plan's pose list is empty: give at least one [[poses]]")
            used = {p.mount for p in self.poses}
            if self.adaptive is not None:  # its first spread: the rest is planned as it goes
                if 0 not in used or max(used) >= self.mounts:
                    raise ValueError("an adaptive plan's first poses are on mount 0")
            elif max(used) + 1 != self.mounts or len(used) != self.mounts:
                raise ValueError(
                    f"the poses use mounts {sorted(used)}; a plan's mounts are 0…{self.mounts - 1},"
                    " each with poses"
                )
            if self.hold_s is not None or self.cycles != 1:
                raise ValueError("an explicit pose list has no hold_s or cycles")
        elif self.adaptive is not None:
            raise ValueError("an adaptive plan starts from a list of poses (its first spread)")
        elif self.q1 is None or self.q2 is None:
            raise ValueError("a plan needs a grid (q1 and q2) or a list of poses ([[poses]])")
        return self

    @property
    def explicit(self) -> bool:
        return self.poses is not None

    @property
    def q1_axis(self) -> GridAxis:
        assert self.q1 is not None, "a grid plan"
        return self.q1

    @property
    def q2_axis(self) -> GridAxis:
        assert self.q2 is not None, "a grid plan"
        return self.q2

    def total_poses(self) -> int:
        """Every pose the run visits, all mounts."""
        if self.poses is not None:
            return len(self.poses) + (self.mounts if self.torque_check else 0)
        return self.poses_per_mount() * self.mounts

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
        if self.poses is not None:
            return [(p.q1_deg, p.q2_deg) for p in self.poses]
        poses: list[tuple[float, float]] = []
        for row, q1 in enumerate(self.q1_axis.values()):
            q2s = self.q2_axis.values()
            if self.serpentine and row % 2 == 1:
                q2s = q2s[::-1]
            poses.extend((q1, q2) for q2 in q2s)
        return poses

    @model_validator(mode="after")
    def _one_pose_held(self) -> SweepPlan:
        if self.hold_s is not None and (
            self.q1 is None
            or self.q2 is None
            or self.q1.count != 1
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
        total = self.total_poses()
        if total > MAX_POSES:
            raise ValueError(f"the plan has {total} poses; the limit is {MAX_POSES}")
        return self

    def poses_per_mount(self) -> int:
        """A grid's poses per mount (an explicit plan's most on any mount)."""
        if self.poses is not None:
            most = max(sum(1 for p in self.poses if p.mount == m) for m in range(self.mounts))
            return most + (1 if self.torque_check else 0)
        if self.hold_s is not None:
            return self.hold_chunks()
        grid = self.q1_axis.count * self.q2_axis.count
        # every cycle after the first skips the pose it starts at (where the last one ended)
        cycled = grid + (self.cycles - 1) * (grid - 1) if grid > 1 else grid * self.cycles
        return cycled + (1 if self.torque_check else 0)

    def check_against(self, rig: RigConfig) -> None:
        """Raise PlanError if any pose is outside a joint's limits or mounts are undefined."""
        if self.poses is not None:
            for k, p in enumerate(self.poses):
                for q, joint in zip((p.q1_deg, p.q2_deg), rig.joints, strict=True):
                    if not joint.min_deg - 1e-9 <= q <= joint.max_deg + 1e-9:
                        raise PlanError(
                            f"plan {self.name!r}: pose {k} (mount {p.mount}, q1 = {p.q1_deg:g}°,"
                            f" q2 = {p.q2_deg:g}°): {joint.name} = {q:g}° is outside the "
                            f"joint's limits {joint.min_deg:g}–{joint.max_deg:g}°"
                        )
        for axis, joint in zip((self.q1, self.q2), rig.joints, strict=True):
            if axis is None:
                continue
            last = axis.start_deg + (axis.count - 1) * axis.step_deg
            for end, typed, q in (
                ("start", axis.start_deg, axis.start_deg),
                ("stop", axis.stop_deg, last),
            ):
                if not joint.min_deg - 1e-9 <= q <= joint.max_deg + 1e-9:
                    # name the value the operator typed, not the grid point it led to
                    reaches = "" if abs(q - typed) < 1e-9 else f" (its grid reaches {q:g}°)"
                    named = "" if self.name == "custom" else f"plan {self.name!r}: "
                    raise PlanError(
                        f"{named}{joint.name} {end} {typed:g}° is outside the joint's limits "
                        f"{joint.min_deg:g}–{joint.max_deg:g}°{reaches}"
                    )
        if self.mounts > len(rig.mounts):
            raise PlanError(
                f"plan {self.name!r} asks for {self.mounts} mounts; rig {rig.name!r} "
                f"defines {len(rig.mounts)}"
            )
        total = self.total_poses()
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
    samples: int = 20  # how many samples the pose records


def expand(plan: SweepPlan, rate_hz: float = NOMINAL_RATE_HZ) -> list[PlannedPose]:
    """Every pose of the run in order, mount by mount (each mount's torque check last); a
    hold's chunks at the IMU's `rate_hz`, all at its one pose."""
    n = plan.samples_per_pose
    if plan.poses is not None:
        ordered = sorted(plan.poses, key=lambda p: p.mount)  # file order within each mount
        out = [
            PlannedPose(i, p.mount, p.q1_deg, p.q2_deg, samples=p.samples or n)
            for i, p in enumerate(ordered)
        ]
        if plan.torque_check:
            out = _with_torque_checks(out, n)
        return out
    grid = plan.cycled_grid()
    if plan.hold_s is not None:
        q1, q2 = grid[0]
        return [PlannedPose(i, 0, q1, q2, samples=n) for i in range(plan.hold_chunks(rate_hz))]
    per_mount = plan.poses_per_mount()
    poses = []
    for mount in range(plan.mounts):
        first = mount * per_mount
        poses += [
            PlannedPose(first + i, mount, q1, q2, samples=n) for i, (q1, q2) in enumerate(grid)
        ]
        if plan.torque_check and grid:
            q1, q2 = grid[-1]
            poses.append(PlannedPose(first + len(grid), mount, q1, q2, torque=False, samples=n))
    return poses


def _with_torque_checks(poses: list[PlannedPose], samples: int) -> list[PlannedPose]:
    """Each mount's last pose again with servo 2 released, the indices renumbered."""
    out: list[PlannedPose] = []
    for k, p in enumerate(poses):
        out.append(p)
        if k + 1 == len(poses) or poses[k + 1].mount != p.mount:
            out.append(PlannedPose(0, p.mount, p.q1_deg, p.q2_deg, torque=False, samples=samples))
    return [
        PlannedPose(i, p.mount, p.q1_deg, p.q2_deg, p.torque, p.samples) for i, p in enumerate(out)
    ]


def plan_toml(plan: SweepPlan) -> str:
    """The plan as a TOML file `resolve_plan` reads back (the name is the file's stem)."""
    lines = [f"# {plan.name}: {plan.total_poses()} poses on {plan.mounts} mount(s)"]
    for key in ("speed_rpm", "settle_s", "samples_per_pose"):
        lines.append(f"{key} = {getattr(plan, key)!r}")
    if plan.torque_check:
        lines.append("torque_check = true")
    if plan.poses is None:
        lines += [f"mounts = {plan.mounts}", f"serpentine = {str(plan.serpentine).lower()}"]
        if plan.cycles != 1:
            lines.append(f"cycles = {plan.cycles}")
        if plan.hold_s is not None:
            lines.append(f"hold_s = {plan.hold_s!r}")
        for name, axis in (("q1", plan.q1), ("q2", plan.q2)):
            assert axis is not None
            lines += ["", f"[{name}]", f"start_deg = {axis.start_deg!r}"]
            lines += [f"stop_deg = {axis.stop_deg!r}", f"step_deg = {axis.step_deg!r}"]
        return "\n".join(lines) + "\n"
    lines.append("# visited in file order, mount by mount")
    for p in plan.poses:
        lines += ["", "[[poses]]", f"mount = {p.mount}"]
        lines += [f"q1_deg = {p.q1_deg!r}", f"q2_deg = {p.q2_deg!r}"]
        if p.samples is not None:
            lines.append(f"samples = {p.samples}")
    return "\n".join(lines) + "\n"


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
