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
uncertainty. A soft-L1 loss limits what a corrupted pose can do. The model's functions (the
residuals, the whitening, the Jacobian) are calibration/acc_mag_model.py's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import OptimizeResult, least_squares

from imulab.calibration.acc_mag_model import (
    TRIU,
    AccMagProblem,
    ParameterLayout,
    acc_mag_problem,
    data_residuals,
    jacobian,
    residuals,
    unpack,
    whitening,
)
from imulab.calibration.poses import FitError, PoseStats
from imulab.calibration.rig_model import RigModel
from imulab.calibration.thermal import ThermalDesign, bias_at
from imulab.rig.calibration import RigCalibration
from imulab.rig.config import RigConfig, RigGeometry
from imulab.rig.kinematics import level_from_base

__all__ = ["TRIU", "AccMagSolution", "ParameterLayout", "fit_acc_mag"]
Arr = NDArray[np.float64]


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


def solve_whitened(
    problem: AccMagProblem, start: Arr, passes: int, max_nfev: int | None
) -> tuple[OptimizeResult, Arr, int]:
    """`problem` solved from `start` in `passes` (≥ 1) least-squares passes, each whitened at
    the last one's solution (the whitening depends, weakly, on the mounts and the field):
    (the last pass's result, its whitening, the residual evaluations of all passes)."""
    p, nfev = start, 0
    # the solver asks for the Jacobian where it last evaluated the residuals: the data's are
    # kept, keyed by the point, for the Jacobian's differences to start from
    last: dict[bytes, Arr] = {}

    def fun(x: Arr, W: Arr) -> Arr:
        last.clear()
        last[x.tobytes()] = data = data_residuals(problem, x, W)
        return residuals(problem, x, W, data)

    for _ in range(max(1, passes)):
        W = whitening(problem, p)
        last.clear()  # a new whitening: new residuals
        result = least_squares(
            fun,
            p,
            jac=lambda x, W: jacobian(problem, x, W, last.get(x.tobytes())),
            args=(W,),
            method="trf",
            x_scale="jac",
            max_nfev=max_nfev,
        )
        p = result.x
        nfev += result.nfev
    return result, W, nfev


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
    problem = acc_mag_problem(stats, rig, acc_noise, mag_noise, rig_prior, thermal)
    lay, model, prior_mean = problem.layout, problem.model, problem.prior_mean
    size = problem.size
    if start is not None and start.shape == prior_mean.shape and np.isfinite(start).all():
        p = start.copy()
    else:
        p = _initial_guess(stats, model, lay, prior_mean, rig.fit.earth_field_uT)
    result, W, nfev = solve_whitened(problem, p, passes, max_nfev)
    p = result.x
    if not result.success and max_nfev is None:
        raise FitError(f"the full fit did not converge: {result.message}")
    converged = bool(result.success) or result.status > 0
    n_data = 6 * len(stats)
    J = result.jac
    J_data = J[:n_data]
    r_data = data_residuals(problem, p, W)
    dof = max(1, n_data - size)
    chi2 = float(r_data @ r_data) / dof
    cov = np.linalg.pinv(J.T @ J) * max(1.0, chi2)
    b_a, T, b_m, M, B, R_ti = unpack(problem, p)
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
        prior_sigma=problem.prior_sigma,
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
