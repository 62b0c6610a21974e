"""The optimizer's greedy design (calibration/plan_greedy.py): more samples at a pose chosen
are a step of their own, so a pose chosen early at few samples is not held at them."""

from __future__ import annotations

import numpy as np
import pytest

from imulab.calibration.plan_greedy import SETTLE_S, SPEED_RPM, GreedyMemo, greedy
from imulab.calibration.plan_optimizer import Candidates, candidates
from imulab.rig.config import RigConfig

FREE = {"settle_s": 0.0, "speed_rpm": 1e6}  # neither settling nor moves cost time
BUDGET_S = 8.0


@pytest.fixture(scope="module")
def few(rig_config: RigConfig) -> Candidates:
    """Two mounts' candidates on a coarse grid (q1 every 90°, q2 every 60°): 48 poses."""
    cands = candidates(rig_config, 2)
    q = cands.q_deg
    return cands.subset((q[:, 0] % 90 == 0) & (q[:, 1] % 60 == 0))


def test_without_settling_the_greedy_spends_its_budget_on_samples(
    few: Candidates, rig_config: RigConfig
) -> None:
    # when a pose costs only its samples, every new pose at 3 samples is the best buy per
    # second; a greedy that holds each pose at its first count runs out of poses with most
    # of the time unspent
    rate = rig_config.imu.sample_rate_hz
    held = greedy(few, rate, BUDGET_S, None, **FREE, more_samples=False)
    more = greedy(few, rate, BUDGET_S, None, **FREE)
    assert len(held.chosen) == 48
    assert few.samples[held.chosen].sum() / rate < 0.5 * BUDGET_S
    assert few.samples[more.chosen].sum() / rate > 0.9 * BUDGET_S
    assert more.predicted_deg < 0.7 * held.predicted_deg
    steps_that_add_samples = [s for s in more.steps if s[1] >= 0]
    assert steps_that_add_samples
    # each pose once in the design, at the count its last step gave it
    poses = {(int(few.mount[i]), *few.q_deg[i]) for i in more.chosen}
    assert len(poses) == len(more.chosen)


def test_a_designs_start_for_a_target_is_the_greedys_choice_for_it(
    few: Candidates, rig_config: RigConfig
) -> None:
    rate = rig_config.imu.sample_rate_hz
    full = greedy(few, rate, BUDGET_S, None, **FREE)
    target = full.figures[len(full.figures) * 2 // 3]  # after some steps that add samples
    direct = greedy(few, rate, BUDGET_S, target, **FREE)
    start = full.until(target)
    assert any(replaced >= 0 for _, replaced in start.steps)
    assert sorted(start.chosen) == sorted(direct.chosen)
    assert start.predicted_deg == pytest.approx(direct.predicted_deg)
    assert np.isclose(start.predicted_deg, target) or start.predicted_deg <= target


def test_a_run_resumed_from_the_memo_is_the_run_from_scratch(
    few: Candidates, rig_config: RigConfig
) -> None:
    # the optimizer's search for the shortest budget and a target's lower targets resume
    # earlier runs where they would start to differ: nothing may change
    rate = rig_config.imu.sample_rate_hz
    key = (rate, SPEED_RPM, SETTLE_S, True)
    memo = GreedyMemo()
    first = greedy(few, rate, BUDGET_S, None, memo=memo)
    assert first == greedy(few, rate, BUDGET_S, None)
    for budget, target in [(0.75 * BUDGET_S, None), (None, first.figures[len(first.steps) // 2])]:
        shared = len(memo.longest_shared(few, key, budget, target).steps)
        scratch = greedy(few, rate, budget, target)
        assert 0 < shared < len(first.steps)  # it resumes the 8 s run's start
        assert greedy(few, rate, budget, target, memo=memo) == scratch, (budget, target)
