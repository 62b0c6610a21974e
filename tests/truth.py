"""The simulator's truth expressed in the fit's gauge, for scoring calibrations.

The full method's common frame is the accelerometer's own (upper-triangular matrix): the
QR decomposition M_a = Q R of the true matrix gives that matrix (R) and the rotation Q
from the fit's frame to the IMU box's frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from imulab.devices.sim.rig import SimRig

Arr = NDArray[np.float64]


@dataclass(frozen=True)
class TruthInFitFrame:
    acc_bias: Arr
    acc_matrix: Arr
    gyro_bias: Arr
    gyro_matrix: Arr
    g_sensitivity: Arr
    mag_bias: Arr
    mag_matrix: Arr
    R_tool_imu: list[Arr]
    Q_box_frame: Arr


def truth_in_fit_frame(rig: SimRig) -> TruthInFitFrame:
    m = rig.error_model
    Q, R = np.linalg.qr(m.acc_matrix)
    signs = np.diag(np.sign(np.diag(R)))
    Q, R = Q @ signs, signs @ R
    return TruthInFitFrame(
        acc_bias=m.acc_bias_g,
        acc_matrix=R,
        gyro_bias=m.gyro_bias_dps,
        gyro_matrix=Q.T @ m.gyro_matrix,
        g_sensitivity=Q.T @ m.gyro_g_sensitivity_dps_per_g @ Q,
        mag_bias=m.mag_bias_uT,
        mag_matrix=Q.T @ m.mag_matrix,
        R_tool_imu=[T[:3, :3] @ Q for T in rig.true_T_tool_imu],
        Q_box_frame=Q,
    )
