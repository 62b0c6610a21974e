"""How well predicted joint angles match the rig's, in the units people quote."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from imulab.rig.config import RigConfig

Arr = NDArray[np.float64]


def wrap_deg(d: Arr) -> Arr:
    """Angle differences into (−180°, 180°]."""
    return (np.asarray(d) + 180.0) % 360.0 - 180.0


def angle_metrics(predicted_deg: Arr, true_deg: Arr, rig: RigConfig) -> dict[str, Any]:
    """Per joint: RMSE and max error (deg), MSE (rad²), and the seed's percentage error
    (RMSE as a share of the joint's range)."""
    err = wrap_deg(predicted_deg - true_deg)
    out: dict[str, Any] = {"samples": len(err)}
    for j, joint in enumerate(rig.joints):
        rmse = float(np.sqrt(np.mean(err[:, j] ** 2)))
        out[joint.name] = {
            "rmse_deg": rmse,
            "max_error_deg": float(np.max(np.abs(err[:, j]))),
            "mse_rad2": float(np.mean(np.radians(err[:, j]) ** 2)),
            "percent_of_range": 100 * rmse / (joint.max_deg - joint.min_deg),
        }
    return out
