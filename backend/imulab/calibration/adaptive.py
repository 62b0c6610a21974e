"""The adaptive sweep: refit as poses arrive, re-plan the rest on what was learnt, stop when the
predicted orientation error reaches the target or the rig time is spent.

Before a sweep the Earth field's direction relative to the rig is unknown, and the
magnetometer's most informative poses depend on it. The sweep starts with the optimizer's
spread for a share of mount 0's budget (planned in the config's nominal field); every
`replan_every` poses it refits the full model on what it has (warm-started from the last
refit: a few solver steps), and re-plans the current mount's remaining time with the
candidates' information in the fitted field. Each mount gets an equal share of the budget; the
accelerometer needs two mounts, so the target is judged once every mount has poses. Every
re-plan is a Replan document: the refit's predicted held-out orientation error and σ, the
poses next, the time spent and left, and — where it stops — why.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from imulab.calibration.acc_mag_fit import ParameterLayout, fit_acc_mag
from imulab.calibration.contract import NoiseModel
from imulab.calibration.plan_check import predicted_error_deg
from imulab.calibration.plan_greedy import greedy
from imulab.calibration.plan_optimizer import Candidates, candidates
from imulab.calibration.plan_route import route
from imulab.calibration.poses import FitError, pose_stats
from imulab.data.documents import PoseDone, Replan
from imulab.data.plans import PlannedPose, PlanPose, SweepPlan
from imulab.data.sweep_csv import COLUMNS, Row, SweepData, sweep_from_columns
from imulab.rig.config import RigConfig

Arr = NDArray[np.float64]
FIRST_SHARE = 0.35  # of mount 0's budget, spent on the first spread (nominal field)
WATCHED = ("acc bias x", "acc M[z,z]", "mag bias x", "mag M[x,x]")  # σ shown as it shrinks
ROUTE_MARGIN = 0.95


@dataclass
class _State:
    rows: list[Row]
    spent_s: float = 0.0  # rig time: each pose's moves, settle and samples (not remounts)
    start: Arr | None = None  # the last refit's parameters (the next one's start)
    cands: Candidates | None = None  # in the fitted field, once known
    mounts: int = 0  # the last refit's mounts (a new one changes the parameters' layout)


def first_spread(rig: RigConfig, plan_budget_s: float, mounts: int) -> list[PlanPose]:
    """Mount 0's first poses: the optimizer's choice for a share of its budget."""
    cands = candidates(rig, mounts)
    share = FIRST_SHARE * plan_budget_s / mounts
    mount0 = cands.subset(cands.mount == 0)
    # each pose held at its first count (more_samples=False), as the adaptive sweep was
    # measured (bench_time_to_accuracy.py); the budget's plan adds samples at its poses
    chosen = greedy(mount0, rig.imu.sample_rate_hz, share, None, more_samples=False).chosen
    return route(mount0, chosen, (rig.joints[0].min_deg, rig.joints[0].max_deg))


def adaptive_plan(
    rig: RigConfig, budget_s: float, target_deg: float | None, mounts: int = 2
) -> SweepPlan:
    """An adaptive sweep's plan: its first spread and the rule it goes on by."""
    return SweepPlan.model_validate(
        {
            "name": "adaptive",
            "poses": [p.model_dump() for p in first_spread(rig, budget_s, mounts)],
            "samples_per_pose": 20,
            "settle_s": 0.3,
            "mounts": mounts,
            "adaptive": {"budget_s": budget_s, "target_deg": target_deg},
        }
    )


class AdaptivePlanner:
    """Decides, after each pose, whether to refit, what to visit next, and when to stop."""

    def __init__(self, rig: RigConfig, plan: SweepPlan, noise_model: NoiseModel | None = None):
        assert plan.adaptive is not None
        self.rig, self.plan, self.spec = rig, plan, plan.adaptive
        self.noise_model = noise_model
        self.mounts = plan.mounts
        self.share_s = self.spec.budget_s / self.mounts
        self.state = _State(rows=[])
        self.history: list[Replan] = []

    def after(self, doc: PoseDone, queued: list[PlannedPose], next_index: int) -> Replan | None:
        """Called with every finished pose and what is still queued; a Replan (the new queue
        in its `poses`, or stop) when it decides, else None (go on with the queue)."""
        st = self.state
        st.rows.extend(doc.rows)
        st.spent_s += _pose_time(doc.rows)
        budget_left = self.spec.budget_s - st.spent_s
        if queued and doc.poses_done % self.spec.replan_every and budget_left > 0:
            return None
        t0 = time.perf_counter()
        try:
            predicted, std, field = self._refit()
        except FitError:  # too few poses yet to fit: go on with the spread
            return None
        refit_s = time.perf_counter() - t0
        mount = doc.mount
        every_mount = len({r.mount for r in st.rows}) == self.mounts
        target = self.spec.target_deg
        stop_reason = None
        if target is not None and every_mount and predicted <= target:
            stop_reason = f"target met: predicted {predicted:.4f}° ≤ {target:g}°"
        elif budget_left <= 0:
            stop_reason = f"budget spent: {st.spent_s:.0f} of {self.spec.budget_s:g} s"
        if stop_reason is not None:
            return self._emit(doc, predicted, std, [], budget_left, stop_reason, refit_s, True)
        poses, mount = self._replan(mount, field, next_index)
        if not poses:
            reason = f"budget spent: no pose fits the {budget_left:.1f} s left"
            return self._emit(doc, predicted, std, [], budget_left, reason, refit_s, True)
        reason = (
            f"re-planned the {budget_left:.0f} s left: {len(poses)} poses next on mount {mount}"
        )
        return self._emit(doc, predicted, std, poses, budget_left, reason, refit_s, False)

    def _emit(
        self,
        doc: PoseDone,
        predicted: float,
        std: dict[str, float],
        poses: list[PlannedPose],
        budget_left: float,
        reason: str,
        refit_s: float,
        stop: bool,
    ) -> Replan:
        replan = Replan(
            doc.run_id,
            doc.poses_done,
            predicted,
            std,
            [(p.index, p.mount, p.q1_deg, p.q2_deg, p.samples) for p in poses],
            self.state.spent_s,
            max(budget_left, 0.0),
            reason,
            stop,
            refit_s,
        )
        self.history.append(replan)
        return replan

    def _data(self) -> SweepData:
        table = np.array(
            [[np.nan if v is None else v for v in r] for r in self.state.rows], dtype=float
        )
        columns = {name: table[:, i] for i, name in enumerate(COLUMNS)}
        return sweep_from_columns(columns, "adaptive sweep")

    def _refit(self) -> tuple[float, dict[str, float], Arr]:
        """The full model on the poses so far: predicted error, watched σ, and the field in
        the base frame (µT)."""
        stats = pose_stats(self._data())
        acc = stats.acc_noise_g if np.isfinite(stats.acc_noise_g) else 2e-3
        mag = stats.mag_noise_uT if np.isfinite(stats.mag_noise_uT) else 0.3
        start = self.state.start
        mounts_now = len(np.unique(stats.mount))
        if start is not None and mounts_now == self.state.mounts + 1:
            # a new mount: its rotation joins the layout after the others' (at its nominal)
            at = ParameterLayout(self.state.mounts).mounts.stop
            start = np.concatenate([start[:at], np.zeros(3), start[at:]])
        warm = start is not None and mounts_now >= self.state.mounts
        sol = fit_acc_mag(stats, self.rig, acc, mag, start=start, passes=1 if warm else 2)
        self.state.mounts = mounts_now
        self.state.start = sol.params
        std = sol.std()
        watched = {n: float(s) for n, s in zip(sol.names, std, strict=True) if n in WATCHED}
        return predicted_error_deg(sol.cov, self.rig), watched, sol.field_base

    def _replan(
        self, mount: int, field_base: Arr, next_index: int
    ) -> tuple[list[PlannedPose], int]:
        """The budget left planned over this mount and the ones to come from what the poses
        so far give; the poses next (this mount's, else the next mount's) and their mount."""
        st = self.state
        if st.cands is None:  # once: the candidates in the field the first refit found
            st.cands = candidates(self.rig, self.mounts, self.noise_model, field_world=field_base)
        cands = st.cands
        recorded = [
            (float(r.mount), r.q1_cmd, r.q2_cmd)
            for r in st.rows
            if r.pose >= 0 and r.q1_cmd is not None and r.q2_cmd is not None
        ]
        done = np.unique(np.array(recorded), axis=0)  # (mount, q1_cmd, q2_cmd) of each pose
        info = cands.prior_information.copy()
        here = np.column_stack([cands.mount, cands.q_deg])
        near = np.abs(here[:, None, :] - done[None, :, :]).max(axis=2) < 1.0
        taken = near.any(axis=1)
        # the information the poses done carry (each as its candidate at the plan's default
        # sample count: one per pose)
        J = cands.jacobian[taken & (cands.samples == self.plan.samples_per_pose)]
        info += np.einsum("cri,crj->ij", J, J)
        ahead = (cands.mount >= mount) & ~taken  # no going back to an earlier mount
        sub = cands.subset(ahead, info)
        # the route adds moves and row entries the greedy's estimate leaves out: keep a margin
        left = ROUTE_MARGIN * (self.spec.budget_s - st.spent_s)
        if left <= 0 or not len(sub.mount):
            return [], mount
        design = greedy(sub, self.rig.imu.sample_rate_hz, left, None, self.plan.speed_rpm,
                        self.plan.settle_s, more_samples=False)  # fmt: skip
        for m in range(mount, self.mounts):  # this mount's share of the plan, else the next's
            chosen = [i for i in design.chosen if sub.mount[i] == m]
            if chosen:
                j1 = self.rig.joints[0]
                batch = route(sub, chosen, (j1.min_deg, j1.max_deg))
                poses = [
                    PlannedPose(
                        next_index + k, p.mount, p.q1_deg, p.q2_deg, samples=p.samples or 20
                    )
                    for k, p in enumerate(batch)
                ]
                return poses, m
        return [], mount


def _pose_time(rows: list[Row]) -> float:
    """A pose's rig time: from its first row (the move's) to its last sample, s."""
    times = [r.t for r in rows]
    return (max(times) - min(times)) if len(times) > 1 else 0.0
