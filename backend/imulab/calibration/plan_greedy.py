"""The optimizer's greedy design: steps of the most information per second of rig time.

Each candidate's information is its whitened 6-row Jacobian J (calibration/plan_optimizer.py's
`Candidates`); the figure is trace(A Σ), A the held-out orientation error's sensitivity and
Σ the fit's covariance at a nominal part. Woodbury's identity gives every candidate's gain
from the current Σ at once. A step visits a new pose (its cost: the move from the nearest
chosen pose along one joint, the settle time and its samples) or takes more samples at a pose
already chosen (its cost: those samples alone).
"""

from __future__ import annotations

from dataclasses import dataclass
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


def _gains(J: Arr, cov: Arr, A: Arr, signs: Arr) -> Arr:
    """What each candidate's rows J (c, r, p), added to the information with `signs` (r,:
    +1 adds a row's information, −1 removes it), take off the figure's square: by Woodbury,
    Σ' = Σ − Σ Jᵀ (D + J Σ Jᵀ)⁻¹ J Σ with D = diag(signs), so the drop is
    trace(S⁻¹ B A Bᵀ) with B = J Σ: one r × r solve per candidate."""
    B = J @ cov  # (c, r, p)
    S = np.diag(signs) + B @ J.transpose(0, 2, 1)
    return np.asarray(
        np.trace(np.linalg.solve(S, B @ A @ B.transpose(0, 2, 1)), axis1=1, axis2=2),
        dtype=np.float64,
    )


def greedy(
    cands: Candidates,
    rate_hz: float,
    budget_s: float | None,
    target_deg: float | None,
    speed_rpm: float = SPEED_RPM,
    settle_s: float = SETTLE_S,
    more_samples: bool = True,
) -> Design:
    """Take steps by gain per second until the budget's time is spent or the target met. A
    step visits a new pose, or (`more_samples`) takes more samples at a pose already chosen
    (its cost only those samples' time): a pose chosen early at few samples, when every pose
    was new, is not held at them."""
    speed_dps = speed_rpm * 6.0
    info = cands.prior_information.copy()
    cov = np.asarray(np.linalg.inv(info), dtype=np.float64)
    A = cands.sensitivity
    J = cands.jacobian
    taken = np.zeros(len(J), dtype=bool)
    pose_key = _pose_keys(cands)
    at = np.full(int(pose_key.max()) + 1 if len(pose_key) else 0, -1)  # a pose's candidate
    add = np.ones(J.shape[1])
    swap = np.concatenate([add, -add])
    chosen: list[int] = []
    figures: list[float] = []
    steps: list[tuple[int, int]] = []
    spent = 0.0
    while len(steps) < MAX_STEPS:
        figure = _figure(cov, A)
        if target_deg is not None and figure <= target_deg:
            break
        gain = _gains(J, cov, A, add)
        cost = settle_s + cands.samples / rate_hz + _move_cost(cands, chosen, speed_dps)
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
                gain[up] = _gains(rows, cov, A, swap)
                score[up] = gain[up] / cost[up]
        best = int(np.argmax(score))
        if not np.isfinite(score[best]) or gain[best] <= 0:
            break
        if budget_s is not None and spent + cost[best] > budget_s:
            # the best does not fit: try the best that does, else stop
            fits = (spent + cost <= budget_s) & np.isfinite(score) & (gain > 0)
            if not fits.any():
                break
            best = int(np.argmax(np.where(fits, score, -np.inf)))
        before = int(replaced[best])
        if before >= 0:
            chosen[chosen.index(before)] = best
            info -= J[before].T @ J[before]
        else:
            chosen.append(best)
            taken |= pose_key == pose_key[best]  # a pose once, at one sample count
        at[pose_key[best]] = best
        steps.append((best, before))
        spent += float(cost[best])
        info += J[best].T @ J[best]
        cov = np.asarray(np.linalg.inv(info), dtype=np.float64)
        figures.append(_figure(cov, A))
    return Design(chosen, _figure(cov, A), tuple(figures), tuple(steps))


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


def _move_cost(cands: Candidates, chosen: list[int], speed_dps: float) -> Arr:
    """Each candidate's move from the nearest chosen pose of its mount along one joint (s)."""
    out = np.full(len(cands.mount), Q2_STEP_DEG / speed_dps)
    if not chosen:
        return out
    picked = np.array(chosen)
    for m in np.unique(cands.mount):
        mine = picked[cands.mount[picked] == m]
        rows = cands.mount == m
        if not len(mine):
            continue
        dq = np.abs(cands.q_deg[rows][:, None, :] - cands.q_deg[mine][None, :, :])
        out[rows] = np.min(np.min(dq, axis=2), axis=1) / speed_dps  # the single joint's turn
    return out
