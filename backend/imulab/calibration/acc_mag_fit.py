"""The rig-referenced full calibration of accelerometer and magnetometer, with the rig's own
parameters (calibration/rig_model.py) estimated jointly.

Model, per static pose k on mount m (frames: base = the rig's DH frame 0, tool = last DH
frame, imu = the common sensor frame):
    T_a (ā_k − b_a) = R_imu_tool_m up_tool(k)                                   (1 g)
    M_m (m̄_k − b_m) = R_imu_tool_m [R_tool_base(k) B_base + servo field_tool(k)]  (µT)
Unknowns: accelerometer bias and upper-triangular matrix T_a (the common frame is the
accelerometer's own: its x axis, then its xy plane — the three remaining rotational degrees
of freedom live in the mount rotations); magnetometer bias and full matrix M_m; one
rotation per mount (a small rotation of the nominal mount); the field B in the base frame;
and the rig's block (base tilt, servo 2's axis, the pots' gain and nonlinearity, servo 2's
magnets and holding current), each with a prior.

Measured joint angles are noisy, so each pose's 6 residuals are whitened with their own
covariance: the sensors' noise over the pose's samples plus the joint noise pushed
through the kinematics (J Σ_q Jᵀ). Datasheet priors keep what a sweep cannot see (one
mount leaves the accelerometer's out-of-plane axis) at the datasheet value, with its
uncertainty. A soft-L1 loss limits what a corrupted pose can do.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from imulab.calibration import priors
from imulab.calibration.poses import FitError, PoseStats
from imulab.calibration.rig_model import RigModel
from imulab.calibration.thermal import ACC_LINEAR_SIGMA_G_PER_C, ThermalDesign, bias_at
from imulab.rig.calibration import RigCalibration
from imulab.rig.config import RigConfig, RigGeometry
from imulab.rig.kinematics import level_from_base

Arr = NDArray[np.float64]
TRIU = np.triu_indices(3)
FD_STEP = float(np.finfo(float).eps) ** 0.5  # forward differences' relative step, as scipy's
MOUNT_ROTATIONS_AT = 24  # the parameters' index of the first mount's rotation
ROBUST_SCALE = 3.0  # whitened residuals beyond ~3σ count less than quadratically


@dataclass(frozen=True)
class AccMagSolution:
    acc_bias: Arr
    acc_matrix: Arr
    mag_bias: Arr
    mag_matrix: Arr
    field_base: Arr  # the field fixed in the base frame (the Earth's and servo 1's), µT
    R_tool_imu: Arr  # (mounts, 3, 3)
    params: Arr
    cov: Arr  # parameter covariance (priors included)
    fisher_data: Arr  # information from the data alone, for observability
    data_jacobian: Arr  # (6 per pose, params) the whitened data rows' Jacobian (the planner's)
    prior_information: Arr  # the priors' and the gauge's information (params × params)
    names: list[str]
    prior_mean: Arr
    prior_sigma: Arr
    chi2_per_dof: float
    nfev: int  # the solver's evaluations, both passes
    converged: bool  # False: stopped at max_nfev
    acc_noise: float  # per-sample noise measured within poses, g
    mag_noise: float  # µT
    rig: RigModel
    R_base_tool: Arr  # (k, 3, 3) of each pose, with the fitted rig
    up_tool: Arr  # (k, 3) gravity in the tool frame
    servo_field_tool: Arr  # (k, 3) servo 2's field in the tool frame, µT
    thermal: ThermalDesign | None  # how the bias's temperature was modelled (None: not)
    acc_thermal: Arr  # (order, 3) the accelerometer bias's temperature coefficients, g/°C^k
    layout: ParameterLayout  # where each parameter sits in `params` and `cov`

    def std(self) -> Arr:
        return np.sqrt(np.clip(np.diag(self.cov), 0.0, None))

    def acc_bias_at(self, temp_c: Arr) -> Arr:
        """(n, 3) the accelerometer's bias at each temperature (°C), g."""
        return bias_at(self.acc_bias, self.thermal, self.acc_thermal, temp_c)

    @property
    def rig_block(self) -> slice:
        """The rig's parameters in `params` (and the rows of `cov`)."""
        return slice(len(self.params) - self.rig.size, len(self.params))

    @property
    def rig_geometry(self) -> RigGeometry:
        return self.rig.geometry(self.params[self.rig_block])

    @property
    def R_level_base(self) -> Arr:
        return level_from_base(np.asarray(self.rig_geometry.base_tilt_deg))

    @property
    def R_base_imu(self) -> Arr:
        """(k, 3, 3) each pose's IMU orientation in the base frame."""
        return self.R_base_tool @ self.R_tool_imu[self.rig.mount_index]

    @property
    def R_level_imu(self) -> Arr:
        """(k, 3, 3) each pose's IMU orientation in the level frame (gravity along +z)."""
        return self.R_level_base @ self.R_base_imu

    @property
    def field_level(self) -> Arr:
        """The field fixed in the base (the Earth's and servo 1's), in the level frame, µT."""
        return self.R_level_base @ self.field_base

    @property
    def up_imu(self) -> Arr:
        """(k, 3) what a calibrated accelerometer should read at each pose, g."""
        return np.einsum("kji,kj->ki", self.R_tool_imu[self.rig.mount_index], self.up_tool)

    @property
    def servo_field_imu(self) -> Arr:
        """(k, 3) servo 2's field (magnets, and coils while holding) in the IMU frame, µT."""
        R = self.R_tool_imu[self.rig.mount_index]
        return np.einsum("kji,kj->ki", R, self.servo_field_tool)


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
        self.mounts = slice(MOUNT_ROTATIONS_AT, MOUNT_ROTATIONS_AT + 3 * n_mounts)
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


def fit_acc_mag(
    stats: PoseStats,
    rig: RigConfig,
    acc_noise: float,
    mag_noise: float,
    rig_prior: RigCalibration | None = None,
    max_nfev: int | None = None,
    thermal: ThermalDesign | None = None,
    start: Arr | None = None,
    passes: int = 2,
) -> AccMagSolution:
    """Joint least-squares fit; acc_noise/mag_noise are per-sample 1σ (g, µT); `rig_prior`
    takes the rig's parameters from its last calibration (with a drift allowance); `max_nfev` caps
    each solver pass (for trying hypotheses quickly); `thermal` models the accelerometer's
    bias as a polynomial in the poses' temperatures; `start` warm-starts the solver from a
    previous fit's parameters (of the same layout; an adaptive sweep's refits), which then
    need fewer `passes` (each re-whitens the poses at the last solution)."""
    config = rig.fit
    n_mounts = len(np.unique(stats.mount))
    lay = ParameterLayout(n_mounts, thermal.order if thermal is not None else 0)
    powers = thermal.powers(stats.temp_c) if thermal is not None else np.zeros((len(stats), 0))
    model = RigModel(stats, rig, fitted=config.rig_model, previous=rig_prior)
    size = lay.imu_size + model.size
    a, m = stats.acc_g, stats.mag_uT
    sigma_q = np.radians(config.joint_noise_deg)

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
    rig_mean, rig_sigma = model.prior()
    prior_mean[lay.imu_size :], prior_sigma[lay.imu_size :] = rig_mean, rig_sigma

    def unpack(p: Arr) -> tuple[Arr, Arr, Arr, Arr, Arr, Arr]:
        T = np.zeros((3, 3))
        T[TRIU] = p[lay.acc_T]
        deltas = Rotation.from_rotvec(p[lay.mounts].reshape(n_mounts, 3)).as_matrix()
        R_tool_imu = model.R_tool_imu_nominal @ deltas
        return (
            p[lay.acc_bias],
            T,
            p[lay.mag_bias],
            p[lay.mag_M].reshape(3, 3),
            p[lay.field],
            R_tool_imu,
        )

    def in_sensor(p: Arr, frames: tuple[Arr, Arr, Arr]) -> tuple[Arr, Arr]:
        """Gravity (g) and the field (µT) each pose should show in the calibrated frame."""
        _, _, _, _, B, R_ti = unpack(p)
        R_base_tool, up_tool, servo_tool = frames
        R_pose = R_ti[model.mount_index]  # (k, 3, 3) R_tool_imu of each pose
        up = np.einsum("kji,kj->ki", R_pose, up_tool)
        field_tool = np.einsum("kji,j->ki", R_base_tool, B) + servo_tool
        return up, np.einsum("kji,kj->ki", R_pose, field_tool)

    def raw_predictions(p: Arr, frames: tuple[Arr, Arr, Arr] | None = None) -> tuple[Arr, Arr]:
        """What each pose's raw accelerometer and magnetometer should read (`frames`: the
        rig's at p, where already known).

        Residuals live in the raw readings' space, where the noise does not depend on the
        unknowns: compared after calibration, shrinking a matrix would shrink the noise
        with it, and the fit would shrink what the data cannot pin down.
        """
        b_a, T, b_m, M, _, _ = unpack(p)
        up, field = in_sensor(p, model.frames(p[lay.imu_size :]) if frames is None else frames)
        b_a_poses = b_a + powers @ p[lay.acc_thermal].reshape(lay.thermal_order, 3)
        return np.linalg.solve(T, up.T).T + b_a_poses, np.linalg.solve(M, field.T).T + b_m

    def whitening(p: Arr) -> Arr:
        """Per-pose 6×6 inverse Cholesky factor of the raw residuals' covariance."""
        _, T, _, M, _, _ = unpack(p)
        rig_p = p[lay.imu_size :]
        dR, dup, dservo = model.dq_frames(rig_p)
        cols = []
        for j in range(2):  # the raw readings' derivative per radian of each joint
            up, field = in_sensor(p, (dR[:, j], dup[:, j], dservo[:, j]))
            cols.append(np.hstack([up @ np.linalg.inv(T).T, field @ np.linalg.inv(M).T]))
        J = np.stack(cols, axis=2)  # (k, 6, 2)
        C = sigma_q**2 * J @ J.transpose(0, 2, 1)
        diag = np.column_stack(
            [
                np.repeat(stats.mean_sigma(acc_noise)[:, None] ** 2, 3, axis=1),
                np.repeat(stats.mean_sigma(mag_noise)[:, None] ** 2, 3, axis=1),
            ]
        )
        C += np.einsum("ki,ij->kij", diag, np.eye(6))
        return np.linalg.inv(np.linalg.cholesky(C))

    def gauge_residual(p: Arr) -> Arr:
        if config.earth_field_uT is not None:
            field = np.linalg.norm(p[lay.field])
            return np.array([(field - config.earth_field_uT) / (1e-4 * config.earth_field_uT)])
        return np.array([np.log(abs(np.linalg.det(p[lay.mag_M].reshape(3, 3)))) / 1e-4])

    def data_residuals(p: Arr, W: Arr, frames: tuple[Arr, Arr, Arr] | None = None) -> Arr:
        a_pred, m_pred = raw_predictions(p, frames)
        r = np.concatenate([a - a_pred, m - m_pred], axis=1)
        return np.einsum("kij,kj->ki", W, r).ravel()

    def all_residuals(p: Arr, W: Arr) -> Arr:
        # The robust loss acts on the data only: priors and the gauge stay quadratic.
        return np.concatenate(
            [_soft_l1(data_residuals(p, W)), (p - prior_mean) / prior_sigma, gauge_residual(p)]
        )

    def jacobian(p: Arr, W: Arr) -> Arr:
        """all_residuals' Jacobian by forward differences, as scipy's "2-point" would take
        it but cheaper: the IMU's columns reuse the rig's frames, and the pots' gain and
        harmonics follow from one step of each true joint angle (the chain rule)."""
        frames = model.frames(p[lay.imu_size :])
        e0 = data_residuals(p, W, frames)
        J = np.zeros((e0.size, size))
        through_joints = model.joint_columns()
        chained = {lay.imu_size + c for cols, _ in through_joints for c in cols}
        for i in range(size):
            if i in chained:
                continue
            step = FD_STEP * max(1.0, abs(p[i]))
            p1 = p.copy()
            p1[i] += step
            own = frames if i < lay.imu_size else None
            J[:, i] = (data_residuals(p1, W, own) - e0) / (p1[i] - p[i])
        n_poses = len(stats)
        for j, (cols, dq_dcol) in enumerate(through_joints):
            dq = np.zeros((n_poses, 2))
            dq[:, j] = FD_STEP
            moved = model.frames(p[lay.imu_size :], dq_true_rad=dq)
            de_dq = (data_residuals(p, W, moved) - e0).reshape(n_poses, 6) / FD_STEP
            J[:, lay.imu_size + cols] = (de_dq[:, :, None] * dq_dcol[:, None, :]).reshape(
                e0.size, len(cols)
            )
        J *= _soft_l1_slope(e0)[:, None]
        g0 = gauge_residual(p)
        J_gauge = np.zeros((1, size))
        gauged = lay.field if config.earth_field_uT is not None else lay.mag_M
        for i in range(*gauged.indices(size)):
            step = FD_STEP * max(1.0, abs(p[i]))
            p1 = p.copy()
            p1[i] += step
            J_gauge[0, i] = (gauge_residual(p1)[0] - g0[0]) / (p1[i] - p[i])
        return np.vstack([J, np.diag(1.0 / prior_sigma), J_gauge])

    if start is not None and start.shape == prior_mean.shape and np.isfinite(start).all():
        p = start.copy()
    else:
        p = _initial_guess(stats, model, lay, prior_mean, config.earth_field_uT)
    nfev = 0
    for _ in range(passes):  # the whitening depends (weakly) on the mounts and the field
        W = whitening(p)
        result = least_squares(
            all_residuals,
            p,
            jac=jacobian,
            args=(W,),
            method="trf",
            x_scale="jac",
            max_nfev=max_nfev,
        )
        p = result.x
        nfev += result.nfev
    if not result.success and max_nfev is None:
        raise FitError(f"the full fit did not converge: {result.message}")
    converged = bool(result.success) or result.status > 0
    n_data = 6 * len(stats)
    J = result.jac
    J_data = J[:n_data]
    r_data = data_residuals(p, W)
    dof = max(1, n_data - size)
    chi2 = float(r_data @ r_data) / dof
    cov = np.linalg.pinv(J.T @ J) * max(1.0, chi2)
    b_a, T, b_m, M, B, R_ti = unpack(p)
    R_base_tool, up_tool, servo_tool = model.frames(p[lay.imu_size :])
    return AccMagSolution(
        acc_bias=b_a,
        acc_matrix=T,
        mag_bias=b_m,
        mag_matrix=M,
        field_base=B,
        R_tool_imu=R_ti,
        params=p,
        cov=cov,
        fisher_data=J_data.T @ J_data,
        data_jacobian=J_data,
        prior_information=J[n_data:].T @ J[n_data:],
        names=lay.names(model.mount_ids) + model.layout.names(),
        prior_mean=prior_mean,
        prior_sigma=prior_sigma,
        chi2_per_dof=chi2,
        nfev=nfev,
        converged=converged,
        acc_noise=acc_noise,
        mag_noise=mag_noise,
        rig=model,
        R_base_tool=R_base_tool,
        up_tool=up_tool,
        servo_field_tool=servo_tool,
        thermal=thermal,
        acc_thermal=p[lay.acc_thermal].reshape(lay.thermal_order, 3),
        layout=lay,
    )


def _soft_l1_slope(r: Arr, c: float = ROBUST_SCALE) -> Arr:
    """d _soft_l1(r) / dr = √((1 + u)/2) / u with u = √(1 + (r/c)²)."""
    u = np.sqrt(1.0 + (r / c) ** 2)
    return np.sqrt((1.0 + u) / 2.0) / u


def _soft_l1(r: Arr, c: float = ROBUST_SCALE) -> Arr:
    """Residuals whose squares are the soft-L1 cost 2c²(√(1 + (r/c)²) − 1): ≈ r near 0,
    growing as √|r| past c. Written as r·√(2 / (1 + √(1 + (r/c)²))), which keeps its
    precision for tiny r (the plan check's noise-free residuals; the textbook form rounds
    them, and their derivatives, to zero)."""
    return r * np.sqrt(2.0 / (1.0 + np.sqrt(1.0 + (r / c) ** 2)))


def _initial_guess(
    stats: PoseStats,
    model: RigModel,
    lay: ParameterLayout,
    prior_mean: Arr,
    earth_field_uT: float | None,
) -> Arr:
    """Datasheet values for the accelerometer; a sphere fit and the mean field for the rest;
    the rig at its prior."""
    p = prior_mean.copy()
    m = stats.mag_uT
    # Sphere fit |m − c|² = r²: linear in (c, r² − |c|²).
    A = np.column_stack([2 * m, np.ones(len(m))])
    sol, *_ = np.linalg.lstsq(A, (m**2).sum(axis=1), rcond=None)
    center = sol[:3]
    radius = np.sqrt(max(sol[3] + center @ center, 1e-9))
    target = earth_field_uT or radius
    p[lay.mag_bias] = center
    p[lay.mag_M] = (np.eye(3) * target / radius).ravel()
    R_pose = model.R_tool_imu_nominal[model.mount_index]
    R_base_tool, _, _ = model.frames(p[lay.imu_size :])
    field_imu = (m - center) * target / radius
    field_world = np.einsum("kij,kjl,kl->ki", R_base_tool, R_pose, field_imu)
    p[lay.field] = field_world.mean(axis=0)
    if not np.isfinite(p).all():
        raise FitError("could not start the full fit: the magnetometer data are degenerate")
    return p
