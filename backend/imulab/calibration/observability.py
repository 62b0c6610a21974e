"""What a sweep determines, in numbers (rank, conditioning) and in plain words, and the
remount that would determine the rest.

Each parameter's information from the data is compared with its datasheet prior: where
the posterior uncertainty is still most of the prior's, the sweep did not determine it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from imulab.calibration.contract import SensorObservability
from imulab.rig.config import RigConfig
from imulab.rig.kinematics import mount_transform

Arr = NDArray[np.float64]
UNDETERMINED_RATIO = 0.7  # posterior σ above this share of the prior σ: the prior decides


def sensor_observability(
    names: Sequence[str], fisher_data: Arr, prior_sigma: Arr, posterior_std: Arr, prefix: str
) -> SensorObservability:
    """Rank, conditioning and the undetermined parameters of one sensor's block."""
    idx = [i for i, n in enumerate(names) if n.startswith(prefix)]
    D = np.diag(prior_sigma[idx])
    info = D @ fisher_data[np.ix_(idx, idx)] @ D  # in units of the prior: 1 = as good as it
    eig = np.clip(np.linalg.eigvalsh(info), 0.0, None)
    rank = int(np.sum(eig > 1.0))
    condition = float(np.sqrt(eig.max() / eig.min())) if eig.min() > 0 else float("inf")
    undetermined = [names[i] for i in idx if posterior_std[i] > UNDETERMINED_RATIO * prior_sigma[i]]
    return SensorObservability(
        parameters=len(idx), rank=rank, condition=condition, undetermined=undetermined
    )


def describe(
    sensor: str, block: SensorObservability, advice: str, prior: str = "the datasheet prior"
) -> str | None:
    """A sentence for the operator, or None when the sweep determined everything."""
    if not block.undetermined:
        return None
    listed = ", ".join(n.split(" ", 1)[1] for n in block.undetermined)
    return (
        f"{sensor}: this sweep does not determine {listed}; those stay at {prior}, "
        f"with its uncertainty. {advice}"
    )


MAG_ADVICE = "Sweep more of both joints' ranges."
RIG_PRIOR = "the rig's prior (its config, or its last calibration)"
RIG_ADVICE = (
    "They are the rig's, not the IMU's: the IMU's σ already carries their uncertainty; more "
    "of both joints' ranges, on both mounts, narrows them."
)


def remount_advice(rig: RigConfig, used: NDArray[np.int64]) -> str:
    """Name the rig's mount whose gravity plane differs most from the ones recorded."""

    def normal(i: int) -> Arr:  # gravity sweeps the plane normal to the tool's z axis
        return mount_transform(rig.mounts[i])[:3, :3].T @ np.array([0.0, 0.0, 1.0])

    candidates = [i for i in range(len(rig.mounts)) if i not in set(used.tolist())]
    if not candidates:
        return "Add a mount whose gravity plane differs from those recorded (rig config)."
    best = max(
        candidates, key=lambda c: min(np.linalg.norm(np.cross(normal(c), normal(u))) for u in used)
    )
    return (
        f"Remount the IMU as mount {best} ({rig.mounts[best].name}), sweep again and fit "
        "both sweeps together."
    )
