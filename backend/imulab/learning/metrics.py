"""How well predicted joint angles match the rig's, in the units people quote."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

from imulab.rig.config import RigConfig

Arr = NDArray[np.float64]


def wrap_deg(d: Arr) -> Arr:
    """Angle differences into (−180°, 180°]."""
    return (np.asarray(d) + 180.0) % 360.0 - 180.0


class JointMetrics(BaseModel):
    """How far predicted angles are from the rig's on one joint."""

    rmse_deg: float
    max_error_deg: float
    mse_rad2: float
    percent_of_range: float = Field(description="the RMSE as a share of the joint's range")


class AngleMetrics(BaseModel):
    """The samples compared and, under each joint's name (the rig config's: q1, q2), its
    figures: {"samples": n, "q1": {...}, "q2": {...}} in the model file's JSON."""

    model_config = ConfigDict(extra="allow")
    __pydantic_extra__: dict[str, JointMetrics] = Field(init=False)

    samples: int

    @property
    def joints(self) -> dict[str, JointMetrics]:
        """Each joint's figures by its name, in the rig's order."""
        return dict(self.__pydantic_extra__)


def angle_metrics(predicted_deg: Arr, true_deg: Arr, rig: RigConfig) -> AngleMetrics:
    """Per joint: RMSE and max error (deg), MSE (rad²), and the seed's percentage error
    (RMSE as a share of the joint's range)."""
    err = wrap_deg(predicted_deg - true_deg)
    joints = {}
    for j, joint in enumerate(rig.joints):
        rmse = float(np.sqrt(np.mean(err[:, j] ** 2)))
        joints[joint.name] = JointMetrics(
            rmse_deg=rmse,
            max_error_deg=float(np.max(np.abs(err[:, j]))),
            mse_rad2=float(np.mean(np.radians(err[:, j]) ** 2)),
            percent_of_range=100 * rmse / (joint.max_deg - joint.min_deg),
        )
    return AngleMetrics.model_validate({"samples": len(err), **joints})
