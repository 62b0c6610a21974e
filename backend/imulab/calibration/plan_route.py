"""The optimizer's route: the chosen poses visited mount by mount in rows of equal q1, so
that every move turns one joint (the gyroscope's matrix is fitted from such moves), with rows
added where the gyroscope needs q1 moves about more axes."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from imulab.data.plans import PlanPose

if TYPE_CHECKING:
    from imulab.calibration.plan_optimizer import Candidates

Arr = NDArray[np.float64]
Q1_STEP_DEG = 45.0  # the candidates' q1 step (and a row added's)
SAMPLE_OPTIONS = (3, 5, 10, 20, 40, 80)  # samples a candidate pose may take
MIN_ROWS = 2  # rows of equal q1 per mount: q1-only moves at several q2 (the gyro's matrix)


def _extra_row(
    rows: dict[float, dict[float, int]], lo: float, hi: float, q2s: Arr
) -> tuple[float, float] | None:
    """Where a row added for the gyroscope goes. A second: a q1 step from the first towards
    the middle of [lo, hi], at its lowest q2 (the q1 move's end). Beyond: the unused q1 a
    step from a row (nearest the middle), at the candidates' q2 farthest from every q2 the
    rows hold, so that its q1 move turns the IMU about another axis in its frame."""
    middle = (lo + hi) / 2
    if len(rows) == 1:
        q1_existing, row = next(iter(rows.items()))
        return q1_existing + Q1_STEP_DEG * (1 if q1_existing < middle else -1), min(row)
    steps = np.arange(-(hi - lo), hi - lo + 1e-9, Q1_STEP_DEG)
    options = {float(r + d) for r in rows for d in steps if lo <= r + d <= hi} - set(rows)
    if not options:
        return None
    q1 = min(options, key=lambda q: (min(abs(q - r) for r in rows), abs(q - middle)))
    held = np.array([q2 for row in rows.values() for q2 in row])
    q2 = float(q2s[np.argmax(np.min(np.abs(q2s[:, None] - held[None, :]), axis=1))])
    return q1, q2


def route(
    cands: Candidates,
    chosen: list[int],
    q1_range: tuple[float, float] | None = None,
    min_rows: int = MIN_ROWS,
) -> list[PlanPose]:
    """The chosen poses visited mount by mount in rows of equal q1 (q1-only moves between
    rows, q2-only moves within), each row entered where the last ended (a pose added there
    where none was chosen, at the fewest samples). A mount with fewer than `min_rows` rows
    gets more (`_extra_row`, within `q1_range`: joint 1's limits; default the candidates')."""
    lo, hi = q1_range or (float(cands.q_deg[:, 0].min()), float(cands.q_deg[:, 0].max()))
    q2_grid = np.unique(cands.q_deg[:, 1])
    out: list[PlanPose] = []
    for m in sorted({int(cands.mount[i]) for i in chosen}):
        mine = [i for i in chosen if cands.mount[i] == m]
        rows: dict[float, dict[float, int]] = {}
        for i in mine:
            q1, q2 = (float(v) for v in cands.q_deg[i])
            rows.setdefault(q1, {})[q2] = int(cands.samples[i])
        while len(rows) < min_rows:
            extra = _extra_row(rows, lo, hi, q2_grid)  # q1 moves for the gyroscope
            if extra is None:
                break
            rows[extra[0]] = {extra[1]: SAMPLE_OPTIONS[0]}
        q2_now: float | None = None
        for q1 in sorted(rows):
            row = rows[q1]
            if q2_now is not None and q2_now not in row:
                row[q2_now] = SAMPLE_OPTIONS[0]  # the q1-only move's end, measured too
            q2s = sorted(row)
            if q2_now is not None:
                # from where the row is entered, to the nearer end, then across to the other
                lower = [q for q in q2s if q <= q2_now][::-1]
                upper = [q for q in q2s if q > q2_now]
                if q2_now - q2s[0] <= q2s[-1] - q2_now:
                    q2s = lower + upper
                else:
                    upper = [q for q in q2s if q >= q2_now]
                    lower = [q for q in q2s if q < q2_now][::-1]
                    q2s = upper + lower
            for q2 in q2s:
                out.append(PlanPose(mount=m, q1_deg=q1, q2_deg=q2, samples=row[q2]))
            q2_now = q2s[-1]
    return out
