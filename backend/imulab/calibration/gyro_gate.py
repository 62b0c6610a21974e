"""The gyroscope's quality gate: does the calibrated gyroscope, integrated over each move
between two static poses, turn the IMU as the rig did?

Per move, the calibrated rates (deg/s, sensor frame) are integrated in order into the
rotation R_a_b they say the IMU made, and compared with the reference:
- on a rig, the rig's rotation between the poses, R_world_imu[a]ᵀ R_world_imu[b] (the full
  fit's poses, else the nominal chain at the measured joint angles with each mount's rotation
  found from the calibrated accelerometer);
- without joint angles (hand-held), gravity: the up seen at pose b against R_a_bᵀ up_a (the
  tilt part of the rotation only).
The error is the angle between the two (degrees). Its expected size comes from the noise:
the gyroscope's white noise integrated over the move, and the reference's (the joint
readings at both ends, or the accelerometer's pose means). The gate passes where the RMS is
within GATE_SIGMAS of the expected RMS and the worst move within WORST_SIGMAS of its own σ.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from imulab.calibration.contract import Calibration
from imulab.calibration.gyro_fit import moves
from imulab.calibration.quality_report import GateCheck, GyroscopeChecks, GyroscopeVerdict
from imulab.data.sweep_csv import SweepData
from imulab.rig.config import RigConfig
from imulab.rig.kinematics import RigKinematics, mount_transform
from imulab.so3 import angle_deg, compose_in_order, matrices_from_rotvecs

Arr = NDArray[np.float64]
GATE_SIGMAS = 3.0
WORST_SIGMAS = 5.0
MIN_MOVE_DEG = 2.0  # smaller moves say little about the matrix
FLOOR_DEG = 0.05  # the reference's unmodelled part (ringing, the chain's small errors)


@dataclass(frozen=True)
class GyroMoves:
    """Each move's error (deg) against the reference and its expected σ (deg)."""

    error_deg: Arr
    sigma_deg: Arr
    reference: Literal["rig", "gravity"]

    @property
    def rms_deg(self) -> float:
        return float(np.sqrt(np.mean(self.error_deg**2))) if len(self.error_deg) else 0.0

    @property
    def worst_deg(self) -> float:
        return float(self.error_deg.max()) if len(self.error_deg) else 0.0

    def limits(self) -> tuple[float, float]:
        """(RMS limit, worst limit), degrees."""
        expected = float(np.sqrt(np.mean(self.sigma_deg**2)))
        return GATE_SIGMAS * expected, WORST_SIGMAS * float(self.sigma_deg.max())


def integrated_rotation(rate_dps: Arr, dt_s: Arr) -> Arr:
    """R_a_b (3×3): body rates (deg/s, one per interval, the interval's mean) composed in
    order, R_a_b = Π exp(ω_k dt_k)."""
    return compose_in_order(matrices_from_rotvecs(np.radians(rate_dps * dt_s[:, None])))


def _pose_means(data: SweepData, values: Arr) -> dict[int, Arr]:
    means, poses, _ = _means_and_rows(data, values)
    return {int(p): m for p, m in zip(poses, means, strict=True)}


def _means_and_rows(data: SweepData, values: Arr) -> tuple[Arr, NDArray[np.int64], Arr]:
    """(each static pose's mean, the poses, each static row's scatter about its mean)."""
    static = data.pose >= 0
    poses, inverse, counts = np.unique(data.pose[static], return_inverse=True, return_counts=True)
    sums = np.zeros((len(poses), values.shape[1]))
    np.add.at(sums, inverse, values[static])
    means = sums / counts[:, None]
    return means, poses, values[static] - means[inverse]


def nominal_R_world_imu(data: SweepData, acc_cal: Arr, rig: RigConfig) -> dict[int, Arr]:
    """The IMU's orientation per pose from the nominal chain at the measured joint angles,
    each mount's R_tool_imu the rotation that best turns the calibrated accelerometer's pose
    means into the chain's up (Kabsch); starting from the config's mount."""
    kin = RigKinematics(rig)
    q = _pose_means(data, data.q_deg)
    acc = _pose_means(data, acc_cal)
    mount_of = {int(p): int(m) for p, m in zip(data.pose, data.mount, strict=True) if p >= 0}
    out: dict[int, Arr] = {}
    for m in sorted(set(mount_of.values())):
        poses = [p for p, mm in mount_of.items() if mm == m]
        R_level_tool = {p: kin.R_level_tool(*q[p]) for p in poses}
        up_tool = np.array([R_level_tool[p].T @ np.array([0.0, 0.0, 1.0]) for p in poses])
        a = np.array([acc[p] / np.linalg.norm(acc[p]) for p in poses])
        R_tool_imu = mount_transform(rig.mounts[min(m, len(rig.mounts) - 1)])[:3, :3]
        if np.linalg.matrix_rank(up_tool, tol=0.05) >= 2:
            # up_tool ≈ R_tool_imu a: the rotation that aligns a onto up_tool
            R_tool_imu, _ = Rotation.align_vectors(up_tool, a)
            R_tool_imu = R_tool_imu.as_matrix()
        for p in poses:
            out[p] = R_level_tool[p] @ R_tool_imu
    return out


def gyro_moves(
    data: SweepData,
    cal: Calibration,
    joint_noise_deg: float,
    rig: RigConfig | None = None,
    R_world_imu: dict[int, Arr] | None = None,
) -> GyroMoves | None:
    """Every move's error, or None where the sweep has no gyroscope or no moves."""
    if not data.has_gyroscope:
        return None
    temp = data.temp_c
    acc = cal.accelerometer.apply(data.acc_g, temp)
    rate = cal.gyroscope.apply_with_acc(data.gyro_dps, acc, temp)
    found = moves(data)
    if not found:
        return None
    on_rig = data.has_joint_angles and rig is not None
    if on_rig and R_world_imu is None:
        assert rig is not None
        R_world_imu = nominal_R_world_imu(data, acc, rig)
    up = _pose_means(data, acc)
    # per-sample σ of the rate and of gravity, from the static rows' scatter about their pose
    sigma_rate = float(np.std(_means_and_rows(data, rate)[2]))
    sigma_acc = float(np.std(_means_and_rows(data, acc)[2]))
    poses, counts_of = np.unique(data.pose[data.pose >= 0], return_counts=True)
    counts = {int(p): int(c) for p, c in zip(poses, counts_of, strict=True)}
    errors, sigmas = [], []
    for p_a, p_b, rows in found:
        dt = np.diff(data.t[rows])
        R_gyro = integrated_rotation(rate[rows][1:], dt)
        noise = sigma_rate * float(np.sqrt(np.sum(dt**2)))
        if on_rig:
            assert R_world_imu is not None
            R_ref = R_world_imu[p_a].T @ R_world_imu[p_b]
            if angle_deg(R_ref) < MIN_MOVE_DEG:
                continue
            errors.append(angle_deg(R_ref.T @ R_gyro))
            reference = 2.0 * joint_noise_deg
        else:
            u_a, u_b = up[p_a] / np.linalg.norm(up[p_a]), up[p_b] / np.linalg.norm(up[p_b])
            if np.degrees(np.arccos(np.clip(u_a @ u_b, -1, 1))) < MIN_MOVE_DEG:
                continue
            predicted = R_gyro.T @ u_a
            errors.append(float(np.degrees(np.arccos(np.clip(predicted @ u_b, -1.0, 1.0)))))
            reference = float(np.degrees(sigma_acc * np.sqrt(1 / counts[p_a] + 1 / counts[p_b])))
        sigmas.append(float(np.sqrt(noise**2 + reference**2 + FLOOR_DEG**2)))
    if not errors:
        return None
    return GyroMoves(np.array(errors), np.array(sigmas), "rig" if on_rig else "gravity")


def gyro_gate(found: GyroMoves) -> GyroscopeVerdict:
    """The gate's verdict: the moves' RMS and worst error against their limits."""
    rms_limit, worst_limit = found.limits()

    def check(value: float, limit: float) -> GateCheck:  # both shown to 4 decimals
        return GateCheck(value=round(value, 4), limit=round(limit, 4), pass_=value <= limit)

    checks = GyroscopeChecks(
        move_error_deg_rms=check(found.rms_deg, rms_limit),
        move_error_deg_worst=check(found.worst_deg, worst_limit),
    )
    return GyroscopeVerdict(
        pass_=checks.all_pass(),
        checks=checks,
        moves=len(found.error_deg),
        reference=found.reference,
    )
