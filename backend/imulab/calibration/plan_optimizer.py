"""Choose a sweep's poses, their order and samples per pose for the best calibration a rig time
allows (or the shortest plan that reaches a predicted accuracy).

The figure minimised is the full method's predicted held-out orientation error
(calibration/orientation_error.py): trace(A Σ) with Σ the fit's covariance at a nominal part
(the plan check's Cramér–Rao bound, the rig's parameters and the mounts marginalised). The
candidates are a grid of poses per mount, each at a few sample counts; each candidate's
information is its whitened 6-row Jacobian J (the joints' noise included, so extra samples at
one pose buy less and less). A greedy design (calibration/plan_greedy.py) takes, one step
at a time, the candidate whose information lowers the figure most per second of rig time it
costs, a new pose or more samples at a pose already chosen (Woodbury's identity gives every
candidate's gain from the current Σ at once), then routes the chosen poses so that every
move turns one joint (the gyroscope's matrix is fitted from such moves): rows of equal q1,
each entered by a q1-only move and swept in q2.

What the operator sees is the fused orientation, the gyroscope included: the routed plan's
check predicts it (plan_check's `fused_error_deg`), and no plan is proposed whose gyroscope
parameters are worse than the seed grid's by more than the error budget allows
(`gyro_beyond_budget`): such a plan gets more rows of q1 moves, a target's more poses
(the joints' gains, the gyroscope matrix's diagonal floor, are seen only in more), or it is
refused naming them. The greedy's own figure stays TRIAD's (the gyroscope's σ depends on the
route, not on the poses alone).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from imulab.calibration.contract import NoiseModel
from imulab.calibration.nominal_information import nominal_information
from imulab.calibration.orientation_error import IMU_PARAMETERS
from imulab.calibration.plan_check import (
    assess_plan,
    gyro_beyond_budget,
    nominal_stats,
    planner_field,
    planner_sensitivity,
    pose_end_times_s,
)
from imulab.calibration.plan_greedy import (
    MAX_POSES,
    Q2_STEP_DEG,
    SETTLE_S,
    SPEED_RPM,
    Design,
    GreedyMemo,
    greedy,
    reachable_bound_deg,
)
from imulab.calibration.plan_report import PlanReport
from imulab.calibration.plan_route import MIN_ROWS, Q1_STEP_DEG, SAMPLE_OPTIONS, route
from imulab.data.plans import PlanError, PlannedPose, PlanPose, SweepPlan
from imulab.rig.config import RigConfig

Arr = NDArray[np.float64]
# the candidate grid (Q1_STEP_DEG, from the route, and Q2_STEP_DEG); FINE_* where a budget
# could use up every pose
FINE_Q1_STEP_DEG = 30.0
FINE_Q2_STEP_DEG = 20.0
FINE_ABOVE_S = 200.0
GYRO_REPAIRS = 3  # rows added per mount, one more a try, where the gyroscope is out of budget
TARGET_TIGHTENINGS, TIGHTEN = 6, 0.8  # a target's plan whose gyroscope is out of budget


@dataclass(frozen=True)
class Candidates:
    """Every candidate pose at every sample count, with its whitened Jacobian rows."""

    mount: NDArray[np.int64]
    q_deg: Arr  # (c, 2)
    samples: NDArray[np.int64]
    jacobian: Arr  # (c, 6, params)
    prior_information: Arr
    sensitivity: Arr  # (params, params): A in the fit's first 21, 0 elsewhere

    def subset(self, keep: NDArray[np.bool_], information: Arr | None = None) -> Candidates:
        """The candidates where `keep`, starting from `information` (else the priors')."""
        return Candidates(
            mount=self.mount[keep],
            q_deg=self.q_deg[keep],
            samples=self.samples[keep],
            jacobian=self.jacobian[keep],
            prior_information=self.prior_information if information is None else information,
            sensitivity=self.sensitivity,
        )


def _grid(rig: RigConfig, fine: bool = False) -> list[tuple[float, float]]:
    j1, j2 = rig.joints
    q1s = np.arange(j1.min_deg, j1.max_deg + 1e-9, FINE_Q1_STEP_DEG if fine else Q1_STEP_DEG)
    q2s = np.arange(j2.min_deg, j2.max_deg + 1e-9, FINE_Q2_STEP_DEG if fine else Q2_STEP_DEG)
    return [(float(a), float(b)) for a in q1s for b in q2s]


def candidates(
    rig: RigConfig,
    mounts: int,
    noise_model: NoiseModel | None = None,
    field_world: Arr | None = None,
    fine: bool = False,
) -> Candidates:
    """The candidate poses of `mounts` mounts and their information at a nominal part, in
    `field_world` (the rig's base frame, µT; default the config's nominal field)."""
    poses = [
        PlannedPose(0, m, q1, q2, samples=n)
        for m in range(mounts)
        for q1, q2 in _grid(rig, fine)
        for n in SAMPLE_OPTIONS
    ]
    poses = [replace(p, index=i) for i, p in enumerate(poses)]
    plan = SweepPlan(
        name="candidates",
        poses=[
            PlanPose(mount=p.mount, q1_deg=p.q1_deg, q2_deg=p.q2_deg, samples=p.samples)
            for p in poses
        ],
        samples_per_pose=SAMPLE_OPTIONS[0],
        mounts=mounts,
    )
    field = planner_field(rig) if field_world is None else field_world
    stats = nominal_stats(plan, rig, field, noise_model)
    sol = nominal_information(stats, rig, field)
    size = len(sol.params)
    A = np.zeros((size, size))
    A[:IMU_PARAMETERS, :IMU_PARAMETERS] = planner_sensitivity(rig)
    return Candidates(
        mount=stats.mount,
        q_deg=stats.q_deg,
        samples=stats.n_samples,
        jacobian=sol.pose_jacobians,
        prior_information=sol.prior_information,
        sensitivity=A,
    )


_GRID_CHECKS: dict[tuple[str, int, str], PlanReport] = {}
_GRID_CHECKS_LOCK = threading.Lock()  # the server's optimization jobs run in threads
GRID_CHECKS_KEPT = 8


def seed_grid_check(rig: RigConfig, mounts: int, noise_model: NoiseModel | None) -> PlanReport:
    """The seed grid's check on `mounts` mounts (what an optimized plan is compared with),
    computed once per rig, mounts and noise model in a process (a copy each call)."""
    from imulab.data.plans import resolve_plan

    key = (rig.model_dump_json(), mounts, noise_model.model_dump_json() if noise_model else "")
    with _GRID_CHECKS_LOCK:
        if key not in _GRID_CHECKS:
            if len(_GRID_CHECKS) >= GRID_CHECKS_KEPT:
                del _GRID_CHECKS[next(iter(_GRID_CHECKS))]  # the oldest
            _GRID_CHECKS[key] = assess_plan(resolve_plan("seed", mounts), rig, noise_model)
        return _GRID_CHECKS[key].model_copy(deep=True)


@dataclass(frozen=True)
class Optimized:
    plan: SweepPlan
    predicted_deg: float
    duration_s: float


def optimize(
    rig: RigConfig,
    budget_s: float | None = None,
    target_deg: float | None = None,
    mounts: int = 2,
    noise_model: NoiseModel | None = None,
    speed_rpm: float = SPEED_RPM,
    settle_s: float = SETTLE_S,
    name: str = "optimized",
    progress: Callable[[float, str], None] | None = None,
    more_samples: bool = True,
) -> Optimized:
    """The plan within `budget_s` of rig time with the lowest predicted orientation error, or
    (target_deg) the shortest whose predicted error is at most that. `progress(fraction,
    phrase)` is told how far it is (0..1) a few times along the way, and may raise to stop
    the search. A target below what any plan of the candidates could reach is refused at
    once. `more_samples=False`: the greedy never adds samples at a pose chosen (as before
    2026-12-17; for comparison)."""
    if (budget_s is None) == (target_deg is None):
        raise PlanError("give a rig-time budget or a target orientation error (one of them)")
    if budget_s is not None and not 0 < budget_s <= 48 * 3600:
        raise PlanError(f"a budget of {budget_s:g} s: give a positive rig time up to 48 h")
    if target_deg is not None and not 0 < target_deg < 90:
        raise PlanError(f"a target of {target_deg:g}°: give a positive orientation error")
    if not 1 <= mounts <= len(rig.mounts):
        raise PlanError(f"rig {rig.name!r} defines {len(rig.mounts)} mount(s), not {mounts}")
    report = progress or (lambda _fraction, _phrase: None)
    report(0.0, "computing the candidate poses' information")
    fine = budget_s is None or budget_s > FINE_ABOVE_S  # enough time to visit every coarse pose
    cands = candidates(rig, mounts, noise_model, fine=fine)
    if target_deg is not None:
        best = reachable_bound_deg(cands)
        if target_deg < best:
            raise PlanError(
                f"a target of {target_deg:g}° is out of reach: no plan of up to {MAX_POSES} "
                f"poses (48 h) on {mounts} mount(s) predicts less than about {best:.3g}° "
                "(every candidate pose at the most samples); ask for that or more"
            )
    report(0.25, "checking the seed grid for comparison")
    search = _Search(rig, mounts, noise_model, speed_rpm, settle_s, name, more_samples)
    search.coarse = None if fine else cands  # the shortest budget's search: on these, once
    report(0.4, "choosing poses")
    result, missing = search.run(cands, budget_s, target_deg)
    if result is not None:
        report(1.0, "done")
        return result
    if budget_s is None:
        raise PlanError(f"no plan of up to {MAX_POSES} poses determines {', '.join(missing)}")
    report(0.7, "searching the shortest budget that determines the IMU")
    shortest = search.shortest_budget(budget_s, report)
    raise PlanError(
        f"a budget of {budget_s:g} s is too short to determine every parameter of the IMU "
        f"the grid does (not determined: {', '.join(missing)}); the shortest budget that "
        f"does is about {shortest:.0f} s"
    )


class _Search:
    """One optimization's fixed parts: the rig, the grid's check, the coarse candidates."""

    def __init__(
        self,
        rig: RigConfig,
        mounts: int,
        noise_model: NoiseModel | None,
        speed_rpm: float,
        settle_s: float,
        name: str,
        more_samples: bool = True,
    ) -> None:
        self.rig, self.mounts, self.noise_model = rig, mounts, noise_model
        self.speed_rpm, self.settle_s, self.name = speed_rpm, settle_s, name
        self.more_samples = more_samples
        self.grid = seed_grid_check(rig, mounts, noise_model)
        self.coarse: Candidates | None = None  # the coarse candidates, once computed
        self._memo = GreedyMemo()  # its greedy runs: a budget or target resumes another's

    def run(
        self, cands: Candidates, budget_s: float | None, target_deg: float | None
    ) -> tuple[Optimized | None, list[str]]:
        """The optimized plan, or None and what it leaves undetermined. A design that adds
        samples at its poses visits fewer of them, so it has fewer moves for the gyroscope:
        where that leaves the gyroscope out of budget, the design that holds each pose at
        its first count (more poses, more moves) is tried."""
        result, missing = self._run(cands, budget_s, target_deg, self.more_samples)
        if result is None and self.more_samples:
            held, _ = self._run(cands, budget_s, target_deg, more_samples=False)
            if held is not None:
                return held, []
        return result, missing

    def _run(
        self,
        cands: Candidates,
        budget_s: float | None,
        target_deg: float | None,
        more_samples: bool,
    ) -> tuple[Optimized | None, list[str]]:
        rate = self.rig.imu.sample_rate_hz
        pace = (self.speed_rpm, self.settle_s, more_samples)
        design = greedy(cands, rate, budget_s, target_deg, *pace, memo=self._memo)
        result, missing, beyond = self._routed(cands, design, budget_s)
        if result is None and not missing and target_deg is not None:
            # the target met by the accelerometer and magnetometer alone, the gyroscope's σ
            # out of budget (the joints' gains, seen only in more poses): aim lower, on one
            # greedy sequence (a lower target's choice starts as a higher one's)
            lowest = target_deg * TIGHTEN**TARGET_TIGHTENINGS
            full = greedy(cands, rate, budget_s, lowest, *pace, memo=self._memo)
            tried = len(design.chosen)
            for k in range(1, TARGET_TIGHTENINGS + 1):
                design = full.until(target_deg * TIGHTEN**k)
                if len(design.chosen) == tried:
                    continue  # no more poses than the last try: the same plan
                tried = len(design.chosen)
                result, missing, beyond = self._routed(cands, design, budget_s)
                if result is not None or missing:
                    break
        if result is not None or missing:
            return result, missing
        return None, [
            f"the gyroscope's {', '.join(beyond)} (worse than the seed grid's by more than "
            "the error budget allows)"
        ]

    def _routed(
        self, cands: Candidates, design: Design, budget_s: float | None
    ) -> tuple[Optimized | None, list[str], list[str]]:
        """The design routed within the budget, with more rows of q1 moves where the
        gyroscope is out of budget: the plan, else what it leaves undetermined (the
        accelerometer's, the magnetometer's, a mount's) or the gyroscope's parameters
        beyond the budget."""
        rate = self.rig.imu.sample_rate_hz
        beyond: list[str] = []
        for extra in range(GYRO_REPAIRS + 1):
            chosen = list(design.chosen)
            missing = self._unvisited(cands, chosen)
            if missing:
                return None, missing, []
            plan = self._plan(cands, chosen, MIN_ROWS + extra)
            duration = _duration(plan, rate)
            while budget_s is not None and duration > budget_s:
                chosen.pop()  # the route's extra moves and row entries did not fit: drop the last
                missing = self._unvisited(cands, chosen)
                if missing:
                    return None, missing, []
                plan = self._plan(cands, chosen, MIN_ROWS + extra)
                duration = _duration(plan, rate)
            report = assess_plan(plan, self.rig, self.noise_model)
            missing = self._left_undetermined(report)
            if missing:
                return None, missing, []
            beyond = gyro_beyond_budget(report, self.grid)
            if not beyond:
                assert report.orientation_error_deg is not None  # a grid's check predicts it
                return Optimized(plan, report.orientation_error_deg, duration), [], []
        return None, [], beyond

    def _unvisited(self, cands: Candidates, chosen: list[int]) -> list[str]:
        visited = set(cands.mount[chosen].tolist())
        return [
            f"anything on mount {m} (no pose fits)" for m in range(self.mounts) if m not in visited
        ]

    def _plan(self, cands: Candidates, chosen: list[int], min_rows: int = MIN_ROWS) -> SweepPlan:
        q1_range = (self.rig.joints[0].min_deg, self.rig.joints[0].max_deg)
        return SweepPlan(
            name=self.name,
            poses=route(cands, chosen, q1_range, min_rows),
            samples_per_pose=20,  # the default of poses that do not say (none here)
            speed_rpm=self.speed_rpm,
            settle_s=self.settle_s,
            mounts=self.mounts,
        )

    def _left_undetermined(self, report: PlanReport) -> list[str]:
        """What the seed grid on these mounts determines and this plan does not: the
        accelerometer's and the magnetometer's parameters (the rig's may stay at their
        prior, its last calibration's; the gyroscope's: `gyro_beyond_budget`, which more
        rows mend)."""
        grid = self.grid.observability
        missing = [
            name
            for sensor, obs in report.observability.items()
            if sensor not in ("rig", "gyroscope")
            for name in obs.undetermined
            if sensor not in grid or name not in grid[sensor].undetermined
        ]
        return missing

    def shortest_budget(
        self, too_short_s: float, report: Callable[[float, str], None] | None = None
    ) -> float:
        """The smallest budget (to ~10 %) whose optimized plan determines what the grid does,
        searched on the coarse candidates (computed once); `report` hears of each try. Each
        try holds every pose at its first count: near the shortest budget that is the design
        that passes (more poses, more moves for the gyroscope), and a try costs one greedy."""
        if self.coarse is None:
            self.coarse = candidates(self.rig, self.mounts, self.noise_model)
        cands = self.coarse
        tries = 0

        def tried(budget_s: float) -> None:
            nonlocal tries
            tries += 1
            if report is not None:
                report(0.7 + 0.25 * tries / (tries + 4), f"trying a budget of {budget_s:.0f} s")

        lo, hi = too_short_s, max(too_short_s * 2, 10.0)
        while self._run(cands, hi, None, more_samples=False)[0] is None:
            tried(hi)
            lo, hi = hi, hi * 2
            if hi > 24 * 3600:
                return hi
        while hi - lo > 0.1 * hi:
            tried(hi)
            mid = (lo + hi) / 2
            if self._run(cands, mid, None, more_samples=False)[0] is None:
                lo = mid
            else:
                hi = mid
        return hi


def _duration(plan: SweepPlan, rate_hz: float) -> float:
    from imulab.data.plans import expand

    ends = pose_end_times_s(expand(plan), plan.speed_rpm, plan.settle_s, rate_hz)
    return float(ends[-1])
