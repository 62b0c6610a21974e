"""What the user sees becomes the measure (issue 24.3): the plan check predicts the fused
orientation's error (the gyroscope and the rig's joints included) beside TRIAD's, and the
optimizer never proposes a plan that leaves a gyroscope parameter worse than the seed grid's
by more than the error budget allows: it adds rows of q1 moves, or refuses."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from imulab.calibration import plan_optimizer, plan_route
from imulab.calibration.plan_check import assess_plan, gyro_beyond_budget
from imulab.calibration.plan_optimizer import optimize
from imulab.calibration.plan_report import PlanReport
from imulab.data.plans import PlanError, PlanPose, SweepPlan, resolve_plan
from imulab.rig.config import RigConfig

BUDGET_S = 40.0  # one mount: a small plan, a quick search


@pytest.fixture(scope="module")
def grid(rig_config: RigConfig) -> PlanReport:
    return assess_plan(resolve_plan("seed", 1), rig_config)


def _diagonal(poses: list[PlanPose]) -> list[PlanPose]:
    """The same poses in an order where each move turns both joints (no single-joint move:
    the gyroscope's fit has none to use), the nearest such pose next."""
    left, out = list(poses[1:]), [poses[0]]
    while left:
        last = out[-1]
        both = [p for p in left if p.q1_deg != last.q1_deg and p.q2_deg != last.q2_deg]
        pick = min(
            both or left, key=lambda p: abs(p.q1_deg - last.q1_deg) + abs(p.q2_deg - last.q2_deg)
        )
        left.remove(pick)
        out.append(pick)
    return out


def test_the_plan_check_predicts_the_fused_error_and_a_q1_only_plan_is_beyond_budget(
    rig_config: RigConfig, grid: PlanReport
) -> None:
    q1_only = SweepPlan(
        name="q1 only",
        poses=[PlanPose(mount=0, q1_deg=q1, q2_deg=60.0, samples=20) for q1 in range(0, 271, 30)],
        samples_per_pose=20,
        mounts=1,
    )
    report = assess_plan(q1_only, rig_config)
    fused = report.fused_error_deg
    assert fused is not None and report.orientation_error_deg is not None
    # at rest the filter is TRIAD's (and the rig's joints'); moving, the gyroscope's adds
    assert fused.static >= report.orientation_error_deg
    assert fused.moving > fused.static
    beyond = gyro_beyond_budget(report, grid)
    # one axis in the IMU's frame: the matrix's columns about the others stay at the prior
    assert {"gyro M[x,x]", "gyro M[y,y]", "gyro M[z,z]"} & set(beyond), beyond
    assert gyro_beyond_budget(grid, grid) == []


def test_the_optimizer_repairs_a_plan_whose_moves_leave_the_gyroscope_out_of_budget(
    rig_config: RigConfig, grid: PlanReport, monkeypatch: pytest.MonkeyPatch
) -> None:
    real = plan_route.route
    tries: list[int] = []

    def first_try_diagonal(*args: Any) -> list[PlanPose]:
        poses = real(*args)
        tries.append(args[-1])
        return _diagonal(poses) if args[-1] == plan_route.MIN_ROWS else poses

    monkeypatch.setattr(plan_optimizer, "route", first_try_diagonal)
    result = optimize(rig_config, budget_s=BUDGET_S, mounts=1)
    assert max(tries) > plan_route.MIN_ROWS  # the first plan was refused, rows were added
    report = assess_plan(result.plan, rig_config)
    assert gyro_beyond_budget(report, grid) == []
    assert result.duration_s <= BUDGET_S
    matrix_std = np.array(report.gyroscope.matrix_std)
    assert np.all(matrix_std < np.array(grid.gyroscope.matrix_std) + 0.01)


def test_the_optimizer_refuses_a_plan_it_cannot_repair_naming_the_gyroscope(
    rig_config: RigConfig, monkeypatch: pytest.MonkeyPatch
) -> None:
    real = plan_route.route
    monkeypatch.setattr(plan_optimizer, "route", lambda *args: _diagonal(real(*args)))
    monkeypatch.setattr(plan_optimizer, "TARGET_TIGHTENINGS", 1)  # more poses do not mend it
    with pytest.raises(PlanError, match=r"gyroscope's gyro M\[.*error budget"):
        optimize(rig_config, target_deg=1.2, mounts=1)  # a target: no search for a budget
