"""The document stream of a run: the one source of truth that storage and the UI subscribe to.

start → (pose | remount | remounted | fault)* → stop. A `pose` document carries the rows
recorded since the previous one: the samples taken while moving and settling (pose = −1) and
the pose's static samples.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, fields
from typing import Any, Literal

from imulab.data.states import ExitStatus
from imulab.data.sweep_csv import Row


@dataclass(frozen=True)
class RunStart:
    """A run's start, its parts as JSON: the plan (a SweepPlan's), the rig's description (a
    back-end's `describe()`, or an import's source), and a simulated run's ground truth
    (calibration/ground_truth.py's `GroundTruth`, which this layer does not know)."""

    run_id: str
    plan: dict[str, Any]
    rig: dict[str, Any]
    poses_total: int
    truth: dict[str, Any] | None = None
    rig_config: dict[str, Any] | None = None  # the config it is recorded with (a snapshot)
    kind: Literal["start"] = "start"
    time: float = field(default_factory=time.time)


@dataclass(frozen=True)
class PoseDone:
    run_id: str
    pose: int
    mount: int
    q_cmd_deg: tuple[float, float]
    q_deg: tuple[float, float]
    poses_done: int
    poses_total: int
    rows: list[Row]
    kind: Literal["pose"] = "pose"
    time: float = field(default_factory=time.time)


@dataclass(frozen=True)
class RemountNeeded:
    run_id: str
    mount: int
    instruction: str
    kind: Literal["remount"] = "remount"
    time: float = field(default_factory=time.time)


@dataclass(frozen=True)
class Remounted:
    """The operator confirmed the IMU is now on `mount` (the installed mount changed)."""

    run_id: str
    mount: int
    kind: Literal["remounted"] = "remounted"
    time: float = field(default_factory=time.time)


@dataclass(frozen=True)
class Fault:
    run_id: str
    message: str
    kind: Literal["fault"] = "fault"
    time: float = field(default_factory=time.time)


@dataclass(frozen=True)
class RunStop:
    """The run's end; the link's transient faults it rode out are counted (servo status
    packets asked for again, IMU lines skipped as corrupt, lines that never came)."""

    run_id: str
    exit_status: ExitStatus
    reason: str
    poses_done: int
    servo_retries: int = 0
    imu_corrupt_lines: int = 0
    imu_dropped_lines: int = 0
    kind: Literal["stop"] = "stop"
    time: float = field(default_factory=time.time)


@dataclass(frozen=True)
class Replan:
    """An adaptive sweep re-planned after `poses_done` poses: what its refit predicts (the
    held-out orientation error, some parameters' σ), the poses it will visit next
    ([index, mount, q1, q2, samples]), the rig time spent and left, and — where it stops —
    why."""

    run_id: str
    poses_done: int
    predicted_deg: float
    std: dict[str, float]
    poses: list[tuple[int, int, float, float, int]]
    spent_s: float
    budget_left_s: float
    reason: str
    stop: bool = False
    refit_s: float = 0.0
    kind: Literal["replan"] = "replan"
    time: float = field(default_factory=time.time)


Document = RunStart | PoseDone | RemountNeeded | Remounted | Fault | RunStop | Replan


def summary(doc: Document) -> dict[str, Any]:
    """The document as JSON-ready data without its bulky rows (for websockets and history)."""
    if isinstance(doc, PoseDone):  # not asdict(): it would deep-copy every row first
        data = {f.name: getattr(doc, f.name) for f in fields(doc) if f.name != "rows"}
        data["samples"] = sum(1 for r in doc.rows if r.pose >= 0)
        return data
    data = asdict(doc)
    if isinstance(doc, RunStart):
        data.pop("truth")
        data.pop("rig_config")
    return data
