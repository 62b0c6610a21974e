"""Sweep plans: the presets, serpentine order, and plans the rig cannot run."""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest

from imulab.data.plans import PRESETS, PlanError, expand, resolve_plan
from imulab.rig.config import RigConfig


def test_seed_preset_is_the_thesis_grid() -> None:
    plan = PRESETS["seed"]
    assert len(plan.q1.values()) == 28 and len(plan.q2.values()) == 31
    assert plan.poses_per_mount() == 868
    assert plan.samples_per_pose * plan.poses_per_mount() == 17360


def test_serpentine_order_moves_one_step_at_a_time() -> None:
    grid = PRESETS["seed"].grid()
    steps = [max(abs(a[0] - b[0]), abs(a[1] - b[1])) for a, b in itertools.pairwise(grid)]
    assert max(steps) == pytest.approx(10.0)


def test_pose_indices_are_unique_across_mounts() -> None:
    poses = expand(resolve_plan("quick", mounts=2))
    assert [p.index for p in poses] == list(range(48))
    assert {p.mount for p in poses[24:]} == {1}


def test_plan_outside_the_joint_limits_is_named(rig_config: RigConfig, tmp_path: Path) -> None:
    path = tmp_path / "wide.toml"
    path.write_text(
        "samples_per_pose = 5\n[q1]\nstart_deg = 0\nstop_deg = 280\nstep_deg = 40\n"
        "[q2]\nstart_deg = 0\nstop_deg = 300\nstep_deg = 100\n"
    )
    plan = resolve_plan(str(path))
    assert plan.name == "wide"
    with pytest.raises(
        PlanError, match=r"plan 'wide': q1 stop 280° is outside the joint's limits 0–270°"
    ):
        plan.check_against(rig_config)
    # the value typed is named, not the grid point it led to
    assert plan.q1 is not None
    q1 = plan.q1.model_copy(update={"stop_deg": 400, "step_deg": 90})
    typed = plan.model_copy(update={"name": "custom", "q1": q1})
    with pytest.raises(PlanError, match=r"^q1 stop 400° is outside .* \(its grid reaches 360°\)$"):
        typed.check_against(rig_config)


def test_more_mounts_than_the_rig_defines(rig_config: RigConfig) -> None:
    with pytest.raises(PlanError, match="asks for 3 mounts"):
        resolve_plan("quick", mounts=3).check_against(rig_config)


def test_bad_plan_files(tmp_path: Path) -> None:
    with pytest.raises(PlanError, match="neither a preset"):
        resolve_plan("nonexistent")
    broken = tmp_path / "broken.toml"
    broken.write_text("samples_per_pose = ")
    with pytest.raises(PlanError, match="not valid TOML"):
        resolve_plan(str(broken))
    negative = tmp_path / "neg.toml"
    negative.write_text(
        "samples_per_pose = 0\n[q1]\nstart_deg = 0\nstop_deg = 10\nstep_deg = 5\n"
        "[q2]\nstart_deg = 0\nstop_deg = 10\nstep_deg = 5\n"
    )
    with pytest.raises(PlanError, match="samples_per_pose"):
        resolve_plan(str(negative))
