"""The optimizer's greedy design: steps of the most information per second of rig time.

Each candidate's information is its whitened 6-row Jacobian J (calibration/plan_optimizer.py's
`Candidates`); the figure is trace(A Σ), A the held-out orientation error's sensitivity and
Σ the fit's covariance at a nominal part. Woodbury's identity gives every candidate's gain
from the current Σ at once. A step visits a new pose (its cost: the move from the nearest
chosen pose along one joint, the settle time and its samples) or takes more samples at a pose
already chosen (its cost: those samples alone).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from imulab.calibration.plan_optimizer import Candidates

Arr = NDArray[np.float64]
Q2_STEP_DEG = 30.0  # the coarse candidates' q2 step: a first pose's move
SPEED_RPM = 30.0
SETTLE_S = 0.3
MAX_POSES = 400
MAX_STEPS = 2 * MAX_POSES  # new poses and more samples at them: bounds a long budget's search


@dataclass(frozen=True)
class Design:
    """The chosen candidates (indices into Candidates) and the predicted error."""

    chosen: list[int]
    predicted_deg: float
    figures: tuple[float, ...] = ()  # the predicted figure after each step
    # each step's (candidate taken, candidate it replaced: the same pose at fewer samples,
    # else -1), so that a shorter start of the design can be rebuilt
    steps: tuple[tuple[int, int], ...] = ()

    def until(self, target_deg: float) -> Design:
        """Its shortest start that meets `target_deg` (all of it where none does): the
        greedy's choice for that target, each step taken as it was."""
        n = next((i + 1 for i, f in enumerate(self.figures) if f <= target_deg), None)
        if n is None:
            return self
        chosen: list[int] = []
        for taken, replaced in self.steps[:n]:
            if replaced >= 0:
                chosen[chosen.index(replaced)] = taken
            else:
                chosen.append(taken)
        return Design(chosen, self.figures[n - 1], self.figures[:n], self.steps[:n])


def _figure(cov: Arr, A: Arr) -> float:
    return float(np.sqrt(max(float(np.trace(A @ cov)), 0.0)))


def _gains(J: Arr, cov: Arr, A: _Sensitivity, signs: Arr, definite: bool = False) -> Arr:
    """What each candidate's rows J (c, r, p), added to the information with `signs` (r,:
    +1 adds a row's information, −1 removes it), take off the figure's square: by Woodbury,
    Σ' = Σ − Σ Jᵀ (D + J Σ Jᵀ)⁻¹ J Σ with D = diag(signs), so the drop is
    trace(S⁻¹ B A Bᵀ) with B = J Σ: one r × r solve per candidate. `A` is the figure's
    sensitivity on its non-zero rows and columns alone (`_Sensitivity`); `definite`: every
    sign +1, so S = I + J Σ Jᵀ is positive definite (`_trace_solve`)."""
    c, r, p = J.shape
    B = (J.reshape(c * r, p) @ cov).reshape(c, r, p)  # one product, not c small ones
    S = B @ J.transpose(0, 2, 1)
    S[:, np.arange(r), np.arange(r)] += signs
    Ba = B[:, :, A.index]
    BA = (Ba.reshape(c * r, -1) @ A.block).reshape(c, r, -1)
    G = BA @ Ba.transpose(0, 2, 1)
    if definite:
        return _trace_solve(S, G)
    return np.asarray(np.trace(np.linalg.solve(S, G), axis1=1, axis2=2), dtype=np.float64)


def _trace_solve(S: Arr, G: Arr) -> Arr:
    """trace(S⁻¹ G) for a stack (c, n, n) of positive definite S, by Gaussian elimination run
    on all c at once, the stack last so that each step is a few long vector operations
    (LAPACK's batched solve pays a call per 6 × 6 matrix). A positive definite matrix needs
    no pivoting (its pivots are positive and its elimination is backward stable)."""
    n = S.shape[-1]
    aug = np.concatenate([S, G], axis=2).transpose(1, 2, 0).copy()  # (n, 2n, c): [S | G]
    for j in range(n - 1):  # to [U | L⁻¹ G], U upper triangular
        f = aug[j + 1 :, j] / aug[j, j]
        aug[j + 1 :, j + 1 :] -= f[:, None] * aug[j, None, j + 1 :]
    X = np.empty((n, n, S.shape[0]))  # U X = L⁻¹ G, from the last row up
    for i in range(n - 1, -1, -1):
        rhs = aug[i, n:] - np.einsum("kc,kjc->jc", aug[i, i + 1 : n], X[i + 1 :])
        X[i] = rhs / aug[i, i]
    return np.asarray(np.einsum("iic->c", X), dtype=np.float64)


@dataclass(frozen=True)
class _Sensitivity:
    """The figure's sensitivity A where it is not zero (the IMU's parameters: the rig's and
    the mounts' are nuisances): its rows' and columns' `index` and that `block`."""

    index: NDArray[np.intp]
    block: Arr

    @classmethod
    def of(cls, A: Arr) -> _Sensitivity:
        index = np.flatnonzero(np.any(A != 0, axis=0) | np.any(A != 0, axis=1))
        return cls(index, A[np.ix_(index, index)])


def greedy(
    cands: Candidates,
    rate_hz: float,
    budget_s: float | None,
    target_deg: float | None,
    speed_rpm: float = SPEED_RPM,
    settle_s: float = SETTLE_S,
    more_samples: bool = True,
    memo: GreedyMemo | None = None,
) -> Design:
    """Take steps by gain per second until the budget's time is spent or the target met. A
    step visits a new pose, or (`more_samples`) takes more samples at a pose already chosen
    (its cost only those samples' time): a pose chosen early at few samples, when every pose
    was new, is not held at them. `memo`: earlier runs on these candidates at this pace; this
    one starts after the steps it shares with one of them (the same design as from scratch)."""
    speed_dps = speed_rpm * 6.0
    info = cands.prior_information.copy()
    cov = np.asarray(np.linalg.inv(info), dtype=np.float64)
    A = cands.sensitivity
    A_nz = _Sensitivity.of(A)
    J = cands.jacobian
    taken = np.zeros(len(J), dtype=bool)
    open_ = np.flatnonzero(~taken)  # the candidates whose gain is wanted (as taken changes)
    J_open = J[open_]
    pose_key = _pose_keys(cands)
    at = np.full(int(pose_key.max()) + 1 if len(pose_key) else 0, -1)  # a pose's candidate
    add = np.ones(J.shape[1])
    swap = np.concatenate([add, -add])
    fixed_cost = settle_s + cands.samples / rate_hz
    near = _Nearest(cands)
    chosen: list[int] = []
    key = (rate_hz, speed_rpm, settle_s, more_samples)
    start = memo.longest_shared(cands, key, budget_s, target_deg) if memo else _Trace()
    trace = _Trace(start.figures[:], start.steps[:], start.costs[:], start.needs[:], start.free[:])
    figures, steps = trace.figures, trace.steps
    spent = 0.0

    def take(best: int, before: int) -> None:
        """One step: candidate `best` in, the one it replaces at its pose (`before`, else −1)
        out; a new pose is taken once, at one sample count."""
        nonlocal info
        if before >= 0:
            chosen[chosen.index(before)] = best
            info -= J[before].T @ J[before]
        else:
            chosen.append(best)
            near.visit(best)
            taken[pose_key == pose_key[best]] = True
        at[pose_key[best]] = best
        info += J[best].T @ J[best]

    for (best, before), step_cost in zip(steps, trace.costs, strict=True):
        take(best, before)  # the shared steps again, as they were taken (no gains needed)
        spent += step_cost
    if steps:
        cov = np.asarray(np.linalg.inv(info), dtype=np.float64)
        open_ = np.flatnonzero(~taken)
        J_open = J[open_]
    while len(steps) < MAX_STEPS:
        figure = _figure(cov, A)
        if target_deg is not None and figure <= target_deg:
            break
        # a taken candidate's gain is not looked at: its score is −inf (more samples at its
        # pose, `up` below, are scored on their own)
        gain = np.zeros(len(J))
        if len(open_) and len(chosen) < MAX_POSES:
            gain[open_] = _gains(J_open, cov, A_nz, add, definite=True)
        cost = fixed_cost + near.move_deg() / speed_dps
        score = np.where(taken | (len(chosen) >= MAX_POSES), -np.inf, gain / cost)
        replaced = at[pose_key]  # each candidate's pose's chosen candidate, else -1
        if more_samples:
            up = np.flatnonzero(
                (replaced >= 0) & (cands.samples > cands.samples[np.maximum(replaced, 0)])
            )
            if len(up):
                old = replaced[up]
                rows = np.concatenate([J[up], J[old]], axis=1)  # the new count's in, the old out
                cost[up] = (cands.samples[up] - cands.samples[old]) / rate_hz
                gain[up] = _gains(rows, cov, A_nz, swap)
                score[up] = gain[up] / cost[up]
        best = int(np.argmax(score))
        if not np.isfinite(score[best]) or gain[best] <= 0:
            break
        trace.needs.append(float(spent + cost[best]))
        trace.free.append(budget_s is None or spent + cost[best] <= budget_s)
        if budget_s is not None and spent + cost[best] > budget_s:
            # the best does not fit: try the best that does, else stop
            fits = (spent + cost <= budget_s) & np.isfinite(score) & (gain > 0)
            if not fits.any():
                trace.needs.pop()
                trace.free.pop()
                break
            best = int(np.argmax(np.where(fits, score, -np.inf)))
        before = int(replaced[best])
        take(best, before)
        if before < 0:
            open_ = np.flatnonzero(~taken)
            J_open = J[open_]
        steps.append((best, before))
        trace.costs.append(float(cost[best]))
        spent += float(cost[best])
        cov = np.asarray(np.linalg.inv(info), dtype=np.float64)
        figures.append(_figure(cov, A))
    if memo is not None:
        trace.figure0 = _figure(np.asarray(np.linalg.inv(cands.prior_information)), A)
        memo.keep(cands, key, trace)
    return Design(chosen, _figure(cov, A), tuple(figures), tuple(steps))


@dataclass
class _Trace:
    """One greedy run's steps and, per step, its cost (s), the time spent had it taken the
    best candidate regardless of its budget (`needs`), and whether it did (`free`)."""

    figures: list[float] = field(default_factory=list)
    steps: list[tuple[int, int]] = field(default_factory=list)
    costs: list[float] = field(default_factory=list)
    needs: list[float] = field(default_factory=list)
    free: list[bool] = field(default_factory=list)
    figure0: float = np.inf  # the figure before its first step

    def shared(self, budget_s: float | None, target_deg: float | None) -> int:
        """How many of its first steps a run for `budget_s` or `target_deg` takes as well:
        up to the first step it took where the other stops (its target met) or takes
        another candidate (the best does not fit its budget), or this one did."""
        for k, (need, free) in enumerate(zip(self.needs, self.free, strict=False)):
            before = self.figure0 if k == 0 else self.figures[k - 1]
            met = target_deg is not None and before <= target_deg
            if met or not free or (budget_s is not None and need > budget_s):
                return min(k, len(self.steps))
        return len(self.steps)


class GreedyMemo:
    """Greedy runs on a set of candidates (one optimization's: many budgets in the search for
    the shortest, a target's lower targets), each run's steps kept so that the next starts
    where it would start to differ. The steps a run shares are the same computation from the
    same state, so its design is bit for bit the one from scratch."""

    KEEP = 4  # runs kept per candidate set and pace

    def __init__(self) -> None:
        self._runs: list[tuple[Candidates, tuple[float, float, float, bool], _Trace]] = []

    def longest_shared(
        self,
        cands: Candidates,
        key: tuple[float, float, float, bool],
        budget_s: float | None,
        target_deg: float | None,
    ) -> _Trace:
        """The kept run's start that a run for `budget_s` or `target_deg` shares, longest."""
        best, length = _Trace(), 0
        for c, k, trace in self._runs:
            if c is cands and k == key:
                n = trace.shared(budget_s, target_deg)
                if n > length:
                    best, length = trace, n
        return _Trace(
            best.figures[:length],
            best.steps[:length],
            best.costs[:length],
            best.needs[:length],
            best.free[:length],
        )

    def keep(self, cands: Candidates, key: tuple[float, float, float, bool], trace: _Trace) -> None:
        mine = [i for i, r in enumerate(self._runs) if r[0] is cands and r[1] == key]
        if len(mine) >= self.KEEP:
            del self._runs[mine[0]]  # by place: Candidates' == compares arrays
        self._runs.append((cands, key, trace))


def _pose_keys(cands: Candidates) -> NDArray[np.int64]:
    """One integer per distinct (mount, q1, q2) of the candidates (their sample counts
    aside), whatever the rig's joint ranges."""
    poses = np.column_stack([cands.mount, np.round(cands.q_deg, 6)])
    _, keys = np.unique(poses, axis=0, return_inverse=True)
    return np.asarray(keys.ravel(), dtype=np.int64)


def reachable_bound_deg(cands: Candidates) -> float:
    """A floor under any plan's predicted figure: every candidate pose at its most samples
    at once (a plan visits each pose once, at one count, so its information is less)."""
    keys = _pose_keys(cands)
    most = np.zeros(len(keys), dtype=bool)
    for key in np.unique(keys):
        mine = np.flatnonzero(keys == key)
        most[mine[np.argmax(cands.samples[mine])]] = True
    J = cands.jacobian[most]
    info = cands.prior_information + np.einsum("cki,ckj->ij", J, J)
    return _figure(np.asarray(np.linalg.inv(info), dtype=np.float64), cands.sensitivity)


class _Nearest:
    """Each candidate's move from the nearest chosen pose of its mount along one joint (deg),
    kept as poses are chosen (a first pose's, where its mount has none: Q2_STEP_DEG)."""

    def __init__(self, cands: Candidates) -> None:
        self.mount, self.q_deg = cands.mount, cands.q_deg
        self.deg = np.full(len(cands.mount), np.inf)

    def visit(self, i: int) -> None:
        mine = self.mount == self.mount[i]
        turn = np.min(np.abs(self.q_deg[mine] - self.q_deg[i]), axis=1)  # the single joint's
        self.deg[mine] = np.minimum(self.deg[mine], turn)

    def move_deg(self) -> Arr:
        return np.where(np.isinf(self.deg), Q2_STEP_DEG, self.deg)
