"""Joint angles from a calibration alone: calibrated gravity + field → orientation → q1, q2.

TRIAD gives R_world_imu from the calibrated accelerometer (gravity, 'up' in the world) and
magnetometer (the Earth field the full fit found, in the world frame); the mount the fit
found turns it into R_world_tool; the DH chain's inverse kinematics gives the angles. For
this chain R_world_tool = Rz(q1 + θ1) Rx(α1) Rz(q2 + θ2) Rx(α2).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from imulab.calibration.contract import Calibration
from imulab.calibration.poses import FitError
from imulab.data.sweep_csv import SweepData
from imulab.fusion.triad import triad
from imulab.rig.config import RigConfig

Arr = NDArray[np.float64]


def R_world_imu_triad(acc_g: Arr, mag_uT: Arr, field_world_uT: Arr) -> Arr:
    """(k, 3, 3) orientations of the IMU frame from calibrated gravity and field."""
    return triad(acc_g, mag_uT, np.array([0.0, 0.0, 1.0]), field_world_uT)


def inverse_kinematics(R_world_tool: Arr, rig: RigConfig) -> Arr:
    """(k, 2) DH angles in degrees for tool orientations (k, 3, 3)."""
    l1, l2 = rig.links
    ca, sa = np.cos(l2.alpha_rad), np.sin(l2.alpha_rad)
    R_x2 = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
    R = R_world_tool @ R_x2.T  # = Rz(q1 + θ1) Rx(α1) Rz(q2 + θ2)
    s1 = np.sin(l1.alpha_rad)
    if abs(s1) < 1e-6:
        raise FitError("joint 1 and joint 2 are parallel (α1 = 0): the angles are not separable")
    # third column: Rz(q1) Rx(α1) e_z = Rz(q1) (0, −sin α1, cos α1)
    theta1 = np.arctan2(R[:, 0, 2] * s1, -R[:, 1, 2] * s1)
    # third row: e_zᵀ Rx(α1) Rz(q2) = (sin α1 sin q2, sin α1 cos q2, cos α1)
    theta2 = np.arctan2(R[:, 2, 0] / s1, R[:, 2, 1] / s1)
    q = np.degrees(np.column_stack([theta1, theta2])) - [l1.theta_offset_deg, l2.theta_offset_deg]
    # into each joint's range: angles are only known modulo a turn
    lows = np.array([j.min_deg for j in rig.joints])
    return lows + np.mod(q - lows + 30.0, 360.0) - 30.0


def geometric_angles(cal: Calibration, data: SweepData, rig: RigConfig) -> Arr:
    """(n, 2) joint angles (deg) for every row, from the calibration's model of the rig."""
    mounts, field = cal.rig_frame("joint angles from a calibration")
    if not data.has_magnetometer:
        raise FitError(f"{data.source} has no magnetometer data: q1 cannot be found without it")
    missing = sorted(set(np.unique(data.mount).tolist()) - set(mounts))
    if missing:
        raise FitError(f"{data.source} has mount(s) {missing} the calibration never saw")
    acc, _, mag = cal.apply(data.acc_g, data.gyro_dps, data.mag_uT, data.temp_c)
    R_world_imu = R_world_imu_triad(acc, mag, field)
    R_imu_tool = np.array([mounts[int(m)].T for m in data.mount])
    return inverse_kinematics(R_world_imu @ R_imu_tool, rig)
