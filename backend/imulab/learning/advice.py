"""Before training: does the run have enough poses for the route, and does the route need a
calibration it can fit itself?

Routes that learn the angles from the readings alone (seed, sincos, sklearn) must see the
joint space densely; the hybrid starts from the calibration's geometric answer and learns
only its residual. Held-out errors measured on the simulator (two mounts, 20 samples per
pose, the same part; `bench/bench_train.py` for the full-size figures):

| poses | seed q1 / q2 | sincos | sklearn | hybrid |
|---|---|---|---|---|
| 48 | 86° / 51° | 67° / 5.2° | 102° / 5.3° | 0.62° / 0.17° |
| 98 | 62° / 31° | 39° / 3.0° | 32° / 4.4° | 0.65° / 0.16° |
| 220 | 52° / 14° | 19° / 2.1° | 24° / 2.4° | 0.68° / 0.18° |
| 448 | 26° / 5.0° | 4.4° / 0.35° | 5.3° / 1.3° | 0.65° / 0.15° |
"""

from __future__ import annotations

from dataclasses import dataclass

from imulab.learning.dataset import Inputs

# Poses below which a route's held-out error is tens of degrees (the table above).
RECOMMENDED_POSES = {"seed": 800, "sincos": 400, "sklearn": 400, "hybrid": 40}


@dataclass(frozen=True)
class TrainingAdvice:
    poses: int
    recommended: int
    needs_calibration: bool  # calibrated inputs or the hybrid's geometric start
    warning: str | None

    def as_dict(self) -> dict[str, object]:
        return self.__dict__.copy()


def needs_calibration(arch: str, inputs: Inputs) -> bool:
    return arch == "hybrid" or inputs == "calibrated"


def advise(arch: str, inputs: Inputs, poses: int) -> TrainingAdvice:
    """What to tell the operator before a route trains on a run of `poses` static poses."""
    recommended = RECOMMENDED_POSES.get(arch, 400)
    warning = None
    if poses < recommended:
        warning = (
            f"{poses} poses is too few for the {arch} route: it learns the angles from the "
            f"readings and needs about {recommended} to generalise (on the simulator, 98 poses "
            "left it 30–60° off on held-out poses)"
            if arch != "hybrid"
            else f"{poses} poses is too few even for the hybrid route (about {recommended})"
        )
        if arch != "hybrid":
            warning += f"; the hybrid route needs about {RECOMMENDED_POSES['hybrid']}"
    return TrainingAdvice(poses, recommended, needs_calibration(arch, inputs), warning)
