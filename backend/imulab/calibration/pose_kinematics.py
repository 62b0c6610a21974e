"""What the rig says each static pose should read, before the unknowns are applied.

For every pose: R_world_tool from the measured joint angles, gravity ('up') in the tool
frame, and their derivatives with respect to the two joint angles (for the effect of
joint-angle noise). The per-mount rotation R_tool_imu and the Earth field are the fit's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from imulab.calibration.poses import FitError, PoseStats
from imulab.rig.config import RigConfig
from imulab.rig.kinematics import UP_WORLD, RigKinematics, mount_transform

Arr = NDArray[np.float64]
DIFF_DEG = 0.01


@dataclass(frozen=True)
class PoseKinematics:
    R_world_tool: Arr  # (k, 3, 3)
    dR_world_tool: Arr  # (k, 2, 3, 3): derivative per radian of q1, q2
    up_tool: Arr  # (k, 3)
    dup_tool: Arr  # (k, 2, 3)
    R_tool_imu_nominal: Arr  # (mounts, 3, 3)
    mount_index: NDArray[np.int64]  # (k,) index into the mounts present
    mount_ids: NDArray[np.int64]  # the sweep's mount numbers, in index order


def pose_kinematics(stats: PoseStats, rig: RigConfig) -> PoseKinematics:
    """Kinematic quantities for every static pose of a sweep with joint angles."""
    if not np.isfinite(stats.q_deg).all():
        raise FitError("this sweep has no joint angles (q1, q2): use --method ellipsoid")
    kin = RigKinematics(rig)
    k = len(stats)
    R = np.empty((k, 3, 3))
    dR = np.empty((k, 2, 3, 3))
    h = DIFF_DEG
    for i, (q1, q2) in enumerate(stats.q_deg):
        R[i] = kin.T_world_tool(q1, q2)[:3, :3]
        dR[i, 0] = kin.T_world_tool(q1 + h, q2)[:3, :3] - kin.T_world_tool(q1 - h, q2)[:3, :3]
        dR[i, 1] = kin.T_world_tool(q1, q2 + h)[:3, :3] - kin.T_world_tool(q1, q2 - h)[:3, :3]
    dR /= 2 * np.radians(h)
    mount_ids, mount_index = np.unique(stats.mount, return_inverse=True)
    if mount_ids.max() >= len(rig.mounts):
        raise FitError(
            f"the sweep uses mount {mount_ids.max()}, rig {rig.name!r} defines "
            f"{len(rig.mounts)} (0–{len(rig.mounts) - 1})"
        )
    nominal = np.array([mount_transform(rig.mounts[m])[:3, :3] for m in mount_ids])
    return PoseKinematics(
        R_world_tool=R,
        dR_world_tool=dR,
        up_tool=np.einsum("kji,j->ki", R, UP_WORLD),
        dup_tool=np.einsum("kqji,j->kqi", dR, UP_WORLD),
        R_tool_imu_nominal=nominal,
        mount_index=mount_index,
        mount_ids=mount_ids,
    )
