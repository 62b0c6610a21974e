"""The full fit's model, one function per job: the parameters' layout, the raw readings each
pose should show, the residuals' whitening, the residuals and their Jacobian.

`fit_acc_mag` (acc_mag_fit.py, whose docstring states the model) solves it; the planner
(plan_check.py, plan_optimizer.py) takes its information at a nominal part without solving:
the whitened data rows' Jacobian J at the nominal parameters gives JᵀJ, the priors' and the
gauge's rows the rest (`prior_information`).

Residuals live in the raw readings' space (g, µT), where the noise does not depend on the
unknowns: compared after calibration, shrinking a matrix would shrink the noise with it, and
the fit would shrink what the data cannot pin down. Each pose's 6 residuals are whitened by
its own covariance's inverse Cholesky factor W (`whitening`): the readings' mean noise plus
the joints' noise pushed through the kinematics.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from imulab.calibration import priors
from imulab.calibration.poses import PoseStats
from imulab.calibration.rig_model import RigModel
from imulab.calibration.thermal import ACC_LINEAR_SIGMA_G_PER_C, ThermalDesign
from imulab.rig.calibration import RigCalibration
from imulab.rig.config import RigConfig

Arr = NDArray[np.float64]
Frames = tuple[Arr, Arr, Arr]  # RigModel.frames: (R_base_tool, up_tool, servo field_tool µT)
TRIU = np.triu_indices(3)
ROBUST_SCALE = 3.0  # whitened residuals beyond ~3σ count less than quadratically
GAUGE_SCALE = 1e-4  # the gauge's relative σ: a constraint, not a prior


class ParameterLayout:
    """Where each parameter sits in the fit's vector (`params`, `cov`'s rows): the IMU's
    block (acc bias g, acc matrix's upper triangle, mag bias µT, mag matrix row-major, the
    base-fixed field µT, each mount's rotation from nominal as a rotation vector rad, the acc
    bias's temperature coefficients row-major), then the rig's block from `imu_size` on."""

    def __init__(self, n_mounts: int, thermal_order: int = 0) -> None:
        self.acc_bias = slice(0, 3)
        self.acc_T = slice(3, 9)
        self.mag_bias = slice(9, 12)
        self.mag_M = slice(12, 21)
        self.field = slice(21, 24)
        self.mounts = slice(self.field.stop, self.field.stop + 3 * n_mounts)
        self.acc_thermal = slice(self.mounts.stop, self.mounts.stop + 3 * thermal_order)
        self.imu_size = self.acc_thermal.stop
        self.n_mounts = n_mounts
        self.thermal_order = thermal_order

    def mount(self, j: int) -> slice:
        """The rotation vector of the j-th fitted mount (rad)."""
        return slice(self.mounts.start + 3 * j, self.mounts.start + 3 * (j + 1))

    def names(self, mount_ids: NDArray[np.int64]) -> list[str]:
        tri = [f"acc M[{priors.AXES[i]},{priors.AXES[j]}]" for i, j in zip(*TRIU, strict=True)]
        mounts = [f"mount {m} rotation {a}" for m in mount_ids for a in priors.AXES]
        thermal = [
            f"acc thermal c{k + 1} {a}" for k in range(self.thermal_order) for a in priors.AXES
        ]
        return [
            *priors.vector_names("acc bias"),
            *tri,
            *priors.vector_names("mag bias"),
            *priors.matrix_names("mag"),
            *priors.vector_names("field"),
            *mounts,
            *thermal,
        ]


@dataclass(frozen=True)
class AccMagProblem:
    """What the fit holds fixed: the poses' mean readings and their σ, the rig's model, the
    parameters' layout and their priors (mean, σ)."""

    layout: ParameterLayout
    model: RigModel
    acc_g: Arr  # (k, 3) each pose's mean reading, g
    mag_uT: Arr  # (k, 3) µT
    acc_mean_sigma: Arr  # (k,) 1σ of each pose's mean, per axis, g
    mag_mean_sigma: Arr  # (k,) µT
    powers: Arr  # (k, thermal order) the temperature's powers the acc bias is linear in
    joint_sigma_rad: float  # the measured joint angles' noise
    earth_field_uT: float | None  # the gauge: |B| where known, else det(M) = 1
    prior_mean: Arr
    prior_sigma: Arr
    # (k, 2, 2) each row's joint-angle covariance beyond joint_sigma_rad's (rad²): a sample
    # taken while moving is off by the joints' rates times its timing error. None: none.
    joint_extra_cov: Arr | None = None

    @property
    def size(self) -> int:
        return len(self.prior_mean)

    @property
    def n_poses(self) -> int:
        return len(self.acc_g)

    @property
    def rig_block(self) -> slice:
        return slice(self.layout.imu_size, self.size)


def acc_mag_problem(
    stats: PoseStats,
    rig: RigConfig,
    acc_noise: float,
    mag_noise: float,
    rig_prior: RigCalibration | None = None,
    thermal: ThermalDesign | None = None,
) -> AccMagProblem:
    """The fit's problem for a sweep's poses; acc_noise/mag_noise are per-sample 1σ (g, µT),
    `rig_prior` the rig's last calibration (else the config's priors), `thermal` the acc
    bias's temperature model (None: constant)."""
    config = rig.fit
    lay = ParameterLayout(len(np.unique(stats.mount)), thermal.order if thermal else 0)
    model = RigModel(stats, rig, fitted=config.rig_model, previous=rig_prior)
    size = lay.imu_size + model.size
    prior_mean = np.zeros(size)
    prior_sigma = np.zeros(size)
    prior_mean[lay.acc_T] = np.eye(3)[TRIU]
    prior_sigma[lay.acc_bias] = priors.ACC_BIAS_SIGMA_G
    prior_sigma[lay.acc_T] = np.where(
        TRIU[0] == TRIU[1], priors.ACC_SCALE_SIGMA, priors.ACC_CROSS_SIGMA
    )
    prior_sigma[lay.mag_bias] = priors.MAG_BIAS_SIGMA_UT
    prior_mean[lay.mag_M] = np.eye(3).ravel()
    prior_sigma[lay.mag_M] = priors.MAG_MATRIX_SIGMA
    prior_sigma[lay.field] = priors.FIELD_SIGMA_UT
    prior_sigma[lay.mounts] = np.radians(config.mount_uncertainty_deg)
    if thermal is not None:
        prior_sigma[lay.acc_thermal] = np.repeat(thermal.prior_sigma(ACC_LINEAR_SIGMA_G_PER_C), 3)
    prior_mean[lay.imu_size :], prior_sigma[lay.imu_size :] = model.prior()
    return AccMagProblem(
        layout=lay,
        model=model,
        acc_g=stats.acc_g,
        mag_uT=stats.mag_uT,
        acc_mean_sigma=stats.mean_sigma(acc_noise),
        mag_mean_sigma=stats.mean_sigma(mag_noise),
        powers=thermal.powers(stats.temp_c) if thermal is not None else np.zeros((len(stats), 0)),
        joint_sigma_rad=float(np.radians(config.joint_noise_deg)),
        earth_field_uT=config.earth_field_uT,
        prior_mean=prior_mean,
        prior_sigma=prior_sigma,
    )


def nominal_parameters(problem: AccMagProblem, field_base_uT: Arr) -> Arr:
    """A nominal part's parameters: the priors' means (a datasheet IMU, the nominal mounts
    and rig) in the field `field_base_uT` (the base frame, µT): where the fit of noise-free
    readings of such a part ends, for the planner's information."""
    p = problem.prior_mean.copy()
    p[problem.layout.field] = field_base_uT
    return p


class Unpacked(NamedTuple):
    acc_bias: Arr  # g
    acc_matrix: Arr  # T_a (3, 3), upper triangular
    mag_bias: Arr  # µT
    mag_matrix: Arr  # M (3, 3)
    field_base: Arr  # µT
    R_tool_imu: Arr  # (mounts, 3, 3)


def unpack(problem: AccMagProblem, p: Arr) -> Unpacked:
    """The IMU's block of `p` as vectors and matrices."""
    lay = problem.layout
    T = np.zeros((3, 3))
    T[TRIU] = p[lay.acc_T]
    deltas = Rotation.from_rotvec(p[lay.mounts].reshape(lay.n_mounts, 3)).as_matrix()
    return Unpacked(
        p[lay.acc_bias],
        T,
        p[lay.mag_bias],
        p[lay.mag_M].reshape(3, 3),
        p[lay.field],
        problem.model.R_tool_imu_nominal @ deltas,
    )


def frames_at(problem: AccMagProblem, p: Arr) -> Frames:
    """The rig's frames at each pose for the rig's block of `p`."""
    return problem.model.frames(p[problem.rig_block])


def in_sensor(
    problem: AccMagProblem, p: Arr, frames: Frames, u: Unpacked | None = None
) -> tuple[Arr, Arr]:
    """(k, 3) gravity (g) and (k, 3) the field (µT) each pose should show in the calibrated
    frame, for the rig's `frames` (`u`: `unpack(problem, p)`, where already known)."""
    u = unpack(problem, p) if u is None else u
    R_base_tool, up_tool, servo_tool = frames
    R_pose = u.R_tool_imu[problem.model.mount_index]  # (k, 3, 3) R_tool_imu of each pose
    up = np.einsum("kji,kj->ki", R_pose, up_tool)
    field_tool = np.einsum("kji,j->ki", R_base_tool, u.field_base) + servo_tool
    return up, np.einsum("kji,kj->ki", R_pose, field_tool)


def raw_predictions(
    problem: AccMagProblem, p: Arr, frames: Frames | None = None, u: Unpacked | None = None
) -> tuple[Arr, Arr]:
    """(k, 3) what each pose's raw accelerometer (g) and magnetometer (µT) should read
    (`frames`: the rig's at p, `u`: `unpack(problem, p)`, where already known)."""
    u = unpack(problem, p) if u is None else u
    up, field = in_sensor(problem, p, frames_at(problem, p) if frames is None else frames, u)
    lay = problem.layout
    b_a = u.acc_bias + problem.powers @ p[lay.acc_thermal].reshape(lay.thermal_order, 3)
    acc = np.linalg.solve(u.acc_matrix, up.T).T + b_a
    return acc, np.linalg.solve(u.mag_matrix, field.T).T + u.mag_bias


def reading_covariance(problem: AccMagProblem, p: Arr) -> Arr:
    """(k, 6, 6) the covariance of each pose's raw mean readings (acc g, mag µT): their own
    noise plus the measured joints' noise pushed through the predictions, σ_q² J_q J_qᵀ
    (and J_q Σ_extra J_qᵀ where a row has more: `joint_extra_cov`)."""
    u = unpack(problem, p)
    dR, dup, dservo = problem.model.dq_frames(p[problem.rig_block])
    T_inv, M_inv = np.linalg.inv(u.acc_matrix), np.linalg.inv(u.mag_matrix)
    cols = []
    for j in range(2):  # the raw readings' derivative per radian of each joint
        up, field = in_sensor(problem, p, (dR[:, j], dup[:, j], dservo[:, j]))
        cols.append(np.hstack([up @ T_inv.T, field @ M_inv.T]))
    J_q = np.stack(cols, axis=2)  # (k, 6, 2)
    C = problem.joint_sigma_rad**2 * J_q @ J_q.transpose(0, 2, 1)
    if problem.joint_extra_cov is not None:
        C = C + J_q @ problem.joint_extra_cov @ J_q.transpose(0, 2, 1)
    diag = np.column_stack(
        [
            np.repeat(problem.acc_mean_sigma[:, None] ** 2, 3, axis=1),
            np.repeat(problem.mag_mean_sigma[:, None] ** 2, 3, axis=1),
        ]
    )
    return C + np.einsum("ki,ij->kij", diag, np.eye(6))


def whitening(problem: AccMagProblem, p: Arr) -> Arr:
    """(k, 6, 6) per pose, the lower-triangular W with W C Wᵀ = I for the readings'
    covariance C (`reading_covariance`): the inverse of C's Cholesky factor."""
    return np.linalg.inv(np.linalg.cholesky(reading_covariance(problem, p)))


def data_residuals(
    problem: AccMagProblem,
    p: Arr,
    W: Arr,
    frames: Frames | None = None,
    u: Unpacked | None = None,
) -> Arr:
    """(6k,) the whitened residuals, readings minus predictions, pose by pose (acc, mag)."""
    a_pred, m_pred = raw_predictions(problem, p, frames, u)
    r = np.concatenate([problem.acc_g - a_pred, problem.mag_uT - m_pred], axis=1)
    return np.einsum("kij,kj->ki", W, r).ravel()


def gauge_residual(problem: AccMagProblem, p: Arr) -> Arr:
    """(1,) the gauge: the field's magnitude at the config's Earth field, else det(M) = 1
    (the field's scale and the magnetometer's matrix trade otherwise)."""
    lay, earth = problem.layout, problem.earth_field_uT
    if earth is not None:
        return np.array([(np.linalg.norm(p[lay.field]) - earth) / (GAUGE_SCALE * earth)])
    return np.array([np.log(abs(np.linalg.det(p[lay.mag_M].reshape(3, 3)))) / GAUGE_SCALE])


def gauge_jacobian(problem: AccMagProblem, p: Arr) -> Arr:
    """(1, size) gauge_residual's derivative."""
    lay, earth = problem.layout, problem.earth_field_uT
    J = np.zeros((1, problem.size))
    if earth is not None:
        B = p[lay.field]
        J[0, lay.field] = B / np.linalg.norm(B) / (GAUGE_SCALE * earth)
    else:  # d log|det M| / dM = M⁻ᵀ
        J[0, lay.mag_M] = np.linalg.inv(p[lay.mag_M].reshape(3, 3)).T.ravel() / GAUGE_SCALE
    return J


def residuals(problem: AccMagProblem, p: Arr, W: Arr, data: Arr | None = None) -> Arr:
    """Everything the fit minimises the squares of: the data's (through the robust loss),
    the priors' and the gauge's (quadratic); `data`: data_residuals at p, where known."""
    return np.concatenate(
        [
            soft_l1(data_residuals(problem, p, W) if data is None else data),
            (p - problem.prior_mean) / problem.prior_sigma,
            gauge_residual(problem, p),
        ]
    )


def _skew(v: Arr) -> Arr:
    """(…, 3, 3) [v]× of (…, 3) vectors."""
    out = np.zeros((*v.shape[:-1], 3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def right_jacobian(phi: Arr) -> Arr:
    """SO(3)'s right Jacobian at the rotation vector `phi` (rad): Exp(φ + δ) ≈ Exp(φ)
    Exp(J_r δ)."""
    theta = float(np.linalg.norm(phi))
    K = _skew(phi)
    if theta < 1e-5:  # the series' first terms
        return np.eye(3) - K / 2 + K @ K / 6
    return (
        np.eye(3)
        - (1 - np.cos(theta)) / theta**2 * K
        + (theta - np.sin(theta)) / theta**3 * (K @ K)
    )


def _imu_prediction_jacobian(problem: AccMagProblem, p: Arr, frames: Frames, u: Unpacked) -> Arr:
    """(k, 6, imu_size) the raw predictions' derivatives by the IMU's block, analytic:
    d T⁻¹ = −T⁻¹ dT T⁻¹, and a mount's rotation by the right Jacobian, d(Rᵀx)/dφ = [Rᵀx]× J_r."""
    lay, model = problem.layout, problem.model
    R_base_tool, up_tool, servo_tool = frames
    k = problem.n_poses
    R_pose = u.R_tool_imu[model.mount_index]
    up = np.einsum("kji,kj->ki", R_pose, up_tool)
    field_tool = np.einsum("kji,j->ki", R_base_tool, u.field_base) + servo_tool
    field = np.einsum("kji,kj->ki", R_pose, field_tool)
    T_inv, M_inv = np.linalg.inv(u.acc_matrix), np.linalg.inv(u.mag_matrix)
    v, w = up @ T_inv.T, field @ M_inv.T  # T⁻¹ up, M⁻¹ field
    D = np.zeros((k, 6, lay.imu_size))
    D[:, 0:3, lay.acc_bias] = np.eye(3)
    for n, (a, b) in enumerate(zip(*TRIU, strict=True)):
        D[:, 0:3, lay.acc_T.start + n] = -T_inv[None, :, a] * v[:, b, None]
    D[:, 3:6, lay.mag_bias] = np.eye(3)
    for row in range(3):
        for col in range(3):
            D[:, 3:6, lay.mag_M.start + 3 * row + col] = -M_inv[None, :, row] * w[:, col, None]
    # field = R_poseᵀ R_base_toolᵀ B + …
    D[:, 3:6, lay.field] = M_inv @ (R_base_tool @ R_pose).transpose(0, 2, 1)
    phis = p[lay.mounts].reshape(lay.n_mounts, 3)
    for j in range(lay.n_mounts):
        on = model.mount_index == j
        J_r = right_jacobian(phis[j])
        D[on, 0:3, lay.mount(j)] = T_inv @ _skew(up[on]) @ J_r
        D[on, 3:6, lay.mount(j)] = M_inv @ _skew(field[on]) @ J_r
    for o in range(lay.thermal_order):
        D[:, 0:3, lay.acc_thermal.start + 3 * o : lay.acc_thermal.start + 3 * (o + 1)] = (
            problem.powers[:, o, None, None] * np.eye(3)
        )
    return D


def data_jacobian(problem: AccMagProblem, p: Arr, W: Arr) -> Arr:
    """(6k, size) data_residuals' Jacobian (the robust loss aside), analytic: the IMU's
    block here, the rig's through its frames' derivatives (RigModel.frames_and_derivatives)."""
    return _data_jacobian(problem, p, W)[0]


def _data_jacobian(
    problem: AccMagProblem, p: Arr, W: Arr, e0: Arr | None = None
) -> tuple[Arr, Arr]:
    """(data_jacobian, data_residuals) at p (`e0`: the residuals there, where known)."""
    lay, model = problem.layout, problem.model
    u = unpack(problem, p)
    frames, d_up, d_field = model.frames_and_derivatives(p[problem.rig_block], u.field_base)
    k, size = problem.n_poses, problem.size
    D = np.empty((k, 6, size))
    D[:, :, : lay.imu_size] = _imu_prediction_jacobian(problem, p, frames, u)
    # the raw predictions T⁻¹ R_poseᵀ up_tool + …, M⁻¹ R_poseᵀ field_tool + …
    R_pose = u.R_tool_imu[model.mount_index]
    T_inv, M_inv = np.linalg.inv(u.acc_matrix), np.linalg.inv(u.mag_matrix)
    # batched matmul: einsum's loops over these (k, 3, 3) and (k, 6, 6) stacks took ~8x as long
    R_imu_tool = R_pose.transpose(0, 2, 1)
    D[:, 0:3, lay.imu_size :] = (T_inv @ R_imu_tool) @ d_up
    D[:, 3:6, lay.imu_size :] = (M_inv @ R_imu_tool) @ d_field
    J = -(W @ D).reshape(6 * k, size)
    return J, data_residuals(problem, p, W, frames, u) if e0 is None else e0


def jacobian(problem: AccMagProblem, p: Arr, W: Arr, data: Arr | None = None) -> Arr:
    """`residuals`' Jacobian: the data rows' scaled by the robust loss's slope, the priors'
    and the gauge's below; `data`: data_residuals at p, where known."""
    J, e0 = _data_jacobian(problem, p, W, data)
    J *= soft_l1_slope(e0)[:, None]
    return np.vstack([J, np.diag(1.0 / problem.prior_sigma), gauge_jacobian(problem, p)])


def prior_information(problem: AccMagProblem, p: Arr) -> Arr:
    """(size, size) the priors' and the gauge's information at p."""
    g = gauge_jacobian(problem, p)
    return np.diag(1.0 / problem.prior_sigma**2) + g.T @ g


def soft_l1_slope(r: Arr, c: float = ROBUST_SCALE) -> Arr:
    """d soft_l1(r) / dr = √((1 + u)/2) / u with u = √(1 + (r/c)²)."""
    u = np.sqrt(1.0 + (r / c) ** 2)
    return np.sqrt((1.0 + u) / 2.0) / u


def soft_l1(r: Arr, c: float = ROBUST_SCALE) -> Arr:
    """Residuals whose squares are the soft-L1 cost 2c²(√(1 + (r/c)²) − 1): ≈ r near 0,
    growing as √|r| past c. Written as r·√(2 / (1 + √(1 + (r/c)²))), which keeps its
    precision for tiny r (the plan check's noise-free residuals; the textbook form rounds
    them, and their derivatives, to zero)."""
    return r * np.sqrt(2.0 / (1.0 + np.sqrt(1.0 + (r / c) ** 2)))
