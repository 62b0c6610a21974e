"""The simulator's truth expressed in the fit's gauge, for scoring calibrations (tests and
benchmarks).

The full method's common frame is the accelerometer's own (upper-triangular matrix): the
QR decomposition M_a = Q R of the true matrix gives that matrix (R) and the rotation Q
from the fit's frame to the IMU box's frame. The rig's build is seen through what the fit
can tell apart (calibration/rig_model.py).

This is the one module of the simulator that imports the calibration package: scoring
needs the contract's type, and so does the ground truth a simulated run is stored with
(`ground_truth`, which `SimRig.truth` answers). The simulator's physics never does
(tests/test_sim_physics.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from imulab.calibration.contract import Calibration
from imulab.calibration.ground_truth import GroundTruth as GroundTruth
from imulab.data.plans import GridAxis, SweepPlan
from imulab.devices.sim.error_model import ImuErrorModel
from imulab.rig.config import RigGeometry
from imulab.rig.kinematics import UP_WORLD, level_from_base
from imulab.so3 import rot_x, rot_y, rot_z

if TYPE_CHECKING:  # the rig answers its truth from here: its module imports this one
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


def truth_calibration(model: ImuErrorModel) -> Calibration:
    """The exact calibration of a simulated part (what a perfect fit would find)."""
    return Calibration.model_validate(model.calibration_json())


def ground_truth(rig: SimRig) -> GroundTruth:
    """What a fit of the rig's sweep should recover: the part's exact calibration, its true
    mounts (R_tool_imu per mount), the Earth field (world frame, µT), the rig as built and
    the seeds that drew the part and the sweep."""
    return GroundTruth(
        calibration=truth_calibration(rig.error_model),
        R_tool_imu=[T[:3, :3].tolist() for T in rig.true_T_tool_imu],
        field_world_uT=rig.field_world_uT.tolist(),
        rig=rig.build,
        seed=rig.seed,
        run_seed=rig.run_seed,
    )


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


# Held-out motion for scoring the fused orientation against the rig: a grid between the quick
# grid's poses (other q1, q2 and moves), 24 poses a mount, each mount starting in the servos'
# first fast move from home. 10 samples a pose: at 5 the filter's heading lags (8°).
HELD_OUT_PLAN = SweepPlan(
    name="held-out",
    q1=GridAxis(start_deg=20, stop_deg=250, step_deg=75),
    q2=GridAxis(start_deg=15, stop_deg=285, step_deg=54),
    samples_per_pose=10,
    settle_s=0.5,
    mounts=2,
)


def held_out_orientation_errors_deg(
    rig: SimRig,
    cal: Calibration,
    n: int = 500,
    seed: int = 0,
    temp_range_c: tuple[float, float] | None = None,
) -> Arr:
    """What the IMU's calibration alone gives: for n random orientations over the sphere, the
    angle (deg) between the orientation TRIAD finds from the calibrated readings (noise-free,
    through the true error model, the Earth's field only) and the true one. No rig enters,
    so it scores the IMU's calibration, whatever rig it was fitted on.

    `temp_range_c`: each orientation at a die temperature drawn uniformly in this range (°C),
    which the calibration is told (its thermal model applies); None: the part's reference
    temperature, where its biases are what they are at rest."""
    truth = truth_in_fit_frame(rig)
    model = rig.error_model
    rng = np.random.default_rng(seed)
    R_held_out = Rotation.random(n, random_state=rng).as_matrix()
    lo, hi = temp_range_c or (model.thermal_ref_c, model.thermal_ref_c)
    temp = rng.uniform(lo, hi, n)
    a_frame = np.einsum("kji,j->ki", R_held_out, UP_WORLD)
    m_frame = np.einsum("kji,j->ki", R_held_out, rig.field_world_uT)
    a_box, m_box = a_frame @ truth.Q_box_frame.T, m_frame @ truth.Q_box_frame.T
    acc_bias = np.array([model.acc_bias_at(float(t)) for t in temp])
    raw_a = np.linalg.solve(model.acc_matrix, a_box.T).T + acc_bias
    raw_m = np.linalg.solve(model.mag_matrix, m_box.T).T + model.mag_bias_uT
    acc, _, mag = cal.apply(raw_a, np.zeros_like(raw_a), raw_m, temp)
    R_est, R_true = triad_frames(acc, mag), triad_frames(a_frame, m_frame)
    relative = np.einsum("kji,kjl->kil", R_est, R_true)
    return np.degrees(np.linalg.norm(Rotation.from_matrix(relative).as_rotvec(), axis=1))


def triad_frames(a: Arr, m: Arr) -> Arr:
    """(k, 3, 3) R_sensor_level of TRIAD: z along gravity's 'up' `a`, y across `m`."""
    z = a / np.linalg.norm(a, axis=1, keepdims=True)
    y = np.cross(z, m)
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    return np.stack([np.cross(y, z), y, z], axis=2)


def _servo1_axis_in_link1(rig: SimRig) -> Arr:
    b, links = rig.build, rig.config.links
    axis_error = rot_x(np.radians(b.servo2_axis_deg[0])) @ rot_y(np.radians(b.servo2_axis_deg[1]))
    return (axis_error.T @ rot_x(np.array(links[0].alpha_rad)).T) @ UP_WORLD


def _servo2_field_seen(rig: SimRig, torque_checked: bool) -> Arr:
    """Servo 2's field as the fit's `servo 2 field` sees it: its magnets', and its coils'
    too where no torque-off pose told them apart."""
    b = rig.build
    S = np.asarray(b.servo2_field_uT, dtype=float)
    return S if torque_checked else S + np.asarray(b.holding_field_uT)


def base_field_uT(rig: SimRig, torque_checked: bool = False) -> Arr:
    """Everything fixed in the base, as the fit's field B sees it (base frame, µT): the
    Earth's, servo 1's magnets, and servo 2's along servo 1's axis."""
    b = rig.build
    R_level_base = rig.chain.R_level_base
    vertical = _servo1_axis_in_link1(rig)
    along = _servo2_field_seen(rig, torque_checked)[1] / vertical[1]
    return R_level_base.T @ rig.field_world_uT + np.asarray(b.servo1_field_uT) + along * UP_WORLD


def mag_scale_in_fit_gauge(rig: SimRig, torque_checked: bool = False) -> float:
    """The factor the fit's gauge (|B| = the configured Earth field) puts on the true
    magnetometer matrix: the rig's own base-fixed field is indistinguishable from the
    Earth's, so the magnetometer's scale is relative to their sum."""
    earth = rig.config.fit.earth_field_uT
    field = base_field_uT(rig, torque_checked)
    return 1.0 if earth is None else earth / float(np.linalg.norm(field))


def rig_truth_in_fit_gauge(rig: SimRig, torque_checked: bool = False) -> RigGeometry:
    """The simulated rig's build as the full fit can see it (calibration/rig_model.py): the
    joints' zeros and servo 2's axis error about link 1's y folded into the tilt's azimuth
    and the mounts, servo 2's field along servo 1's axis folded into the base's field."""
    b = rig.build
    # q1's zero (and the axis error about link 1's y, the same turn) turns the base frame
    # the fit sees about servo 1's axis: gravity's direction in it turns back.
    turn = b.joint_zero_deg[0] - b.servo2_axis_deg[1]  # R_base_fitbase = Rz(turn)
    up_base = level_from_base(np.asarray(b.base_tilt_deg)).T @ UP_WORLD
    up_fit = rot_z(np.radians(-turn)) @ up_base
    # R_level_base = Rx(x) Ry(y): up_base = Ry(−y) Rx(−x) e_z = (−sin y cos x, sin x, cos x cos y)
    tilt_x = np.degrees(np.arcsin(up_fit[1]))
    tilt_y = np.degrees(np.arctan2(-up_fit[0], up_fit[2]))
    # servo 2's field: its component along servo 1's axis (in link 1) belongs to the base.
    vertical = _servo1_axis_in_link1(rig)
    S = _servo2_field_seen(rig, torque_checked)
    S_fit = S - S[1] / vertical[1] * vertical
    return b.model_copy(
        update={
            "base_tilt_deg": [float(tilt_x), float(tilt_y)],
            "servo2_axis_deg": [b.servo2_axis_deg[0], 0.0],
            "joint_zero_deg": [0.0, 0.0],
            "servo2_field_uT": S_fit.tolist(),
            "servo1_field_uT": [0.0, 0.0, 0.0],
            "holding_field_uT": b.holding_field_uT if torque_checked else [0.0, 0.0, 0.0],
        }
    )
