"""The full fit's model functions alone: the Jacobian against central differences, the
whitening against its definition, the planner's nominal point as the fit's solution."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from imulab.calibration.acc_mag_fit import fit_acc_mag
from imulab.calibration.acc_mag_model import (
    AccMagProblem,
    acc_mag_problem,
    data_jacobian,
    data_residuals,
    gauge_jacobian,
    gauge_residual,
    nominal_parameters,
    raw_predictions,
    reading_covariance,
    right_jacobian,
    whitening,
)
from imulab.calibration.plan_check import nominal_stats, planner_field
from imulab.calibration.poses import pose_stats
from imulab.calibration.thermal import ThermalDesign
from imulab.data.plans import GridAxis, SweepPlan
from imulab.rig.config import RigConfig

from .conftest import run_sim_sweep

# 4 × 3 poses per mount on two mounts, with torque checks: every block of the layout
# (the holding field, servo 2's axial field, a second mount's rotation) is present.
SMALL = SweepPlan(
    name="small",
    q1=GridAxis(start_deg=0, stop_deg=270, step_deg=90),
    q2=GridAxis(start_deg=0, stop_deg=300, step_deg=150),
    samples_per_pose=10,
    settle_s=0.3,
    mounts=2,
    torque_check=True,
)


@pytest.fixture(scope="module")
def problem(rig_config: RigConfig) -> AccMagProblem:
    _, data = run_sim_sweep(rig_config, SMALL, seed=5)
    stats = pose_stats(data)
    # a linear thermal term, so the thermal columns are checked too
    t = stats.temp_c
    thermal = ThermalDesign(float(np.mean(t)), 1, float(t.min()), float(t.max()) + 1.0, True)
    return acc_mag_problem(stats, rig_config, 2e-3, 0.3, thermal=thermal)


def _random_point(problem: AccMagProblem, seed: int = 1) -> np.ndarray:
    """Parameters a few prior σ from their means: a general point, mounts turned by ~1°."""
    rng = np.random.default_rng(seed)
    p = nominal_parameters(problem, np.array([20.0, 3.0, -40.0]))
    p += 0.3 * problem.prior_sigma * rng.standard_normal(problem.size)
    p[problem.layout.mounts] = rng.normal(0.0, 0.02, problem.layout.n_mounts * 3)
    return p


def _central_differences(f: object, p: np.ndarray, rel: float = 1e-6) -> np.ndarray:
    assert callable(f)
    cols = []
    for i in range(len(p)):
        h = rel * max(1.0, abs(p[i]))
        up, down = p.copy(), p.copy()
        up[i] += h
        down[i] -= h
        cols.append((f(up) - f(down)) / (2 * h))
    return np.column_stack(cols)


def test_the_data_jacobian_matches_central_differences(problem: AccMagProblem) -> None:
    p = _random_point(problem)
    W = whitening(problem, p)
    analytic = data_jacobian(problem, p, W)
    numeric = _central_differences(lambda x: data_residuals(problem, x, W), p)
    assert analytic.shape == (6 * problem.n_poses, problem.size)
    # column by column, relative to the column's size: all analytic, so what is left is the
    # central differences' own error (~3e-6 on q1's sin2, a column this 90° grid barely sees)
    scale = np.maximum(np.abs(numeric).max(axis=0), 1e-12)
    err = np.abs(analytic - numeric).max(axis=0) / scale
    imu = problem.layout.imu_size
    assert err[:imu].max() < 1e-6, np.argmax(err[:imu])
    assert err[imu:].max() < 1e-5, imu + np.argmax(err[imu:])
    assert (np.abs(numeric).max(axis=0) > 0).all()  # every parameter reaches the data


def test_the_gauge_jacobian_matches_central_differences(
    problem: AccMagProblem, rig_config: RigConfig
) -> None:
    p = _random_point(problem, seed=2)
    numeric = _central_differences(lambda x: gauge_residual(problem, x), p)
    np.testing.assert_allclose(gauge_jacobian(problem, p), numeric, rtol=1e-6, atol=1e-6)
    # the other gauge, det(M) = 1, where the config names no Earth field
    free = acc_mag_problem_without_field(problem)
    numeric = _central_differences(lambda x: gauge_residual(free, x), p)
    np.testing.assert_allclose(gauge_jacobian(free, p), numeric, rtol=1e-6, atol=1e-3)


def acc_mag_problem_without_field(problem: AccMagProblem) -> AccMagProblem:
    from dataclasses import replace

    return replace(problem, earth_field_uT=None)


def test_the_right_jacobian_is_the_exponential_map_s_derivative() -> None:
    from scipy.spatial.transform import Rotation

    phi = np.array([0.3, -0.2, 0.5])
    R = Rotation.from_rotvec(phi)
    for i in range(3):
        d = np.zeros(3)
        d[i] = 1e-7
        # Exp(φ)⁻¹ Exp(φ + δ) = Exp(J_r δ)
        step = (R.inv() * Rotation.from_rotvec(phi + d)).as_rotvec() / 1e-7
        np.testing.assert_allclose(step, right_jacobian(phi)[:, i], atol=1e-6)
    np.testing.assert_allclose(right_jacobian(np.zeros(3)), np.eye(3))


def test_the_whitening_is_its_definition(problem: AccMagProblem) -> None:
    """W is lower triangular with W C Wᵀ = I, C the readings' noise plus the joints' noise
    through the predictions (their derivative by the measured angles, taken here by central
    differences of the predictions at moved angles)."""
    p = _random_point(problem, seed=3)
    model, h = problem.model, 1e-4  # deg
    cols = []
    for j in range(2):
        step = np.zeros(2)
        step[j] = h
        plus = raw_predictions(problem, p, model.frames(p[problem.rig_block], model.q_deg + step))
        minus = raw_predictions(problem, p, model.frames(p[problem.rig_block], model.q_deg - step))
        diff = np.hstack(plus) - np.hstack(minus)
        cols.append(diff / (2 * np.radians(h)))
    J_q = np.stack(cols, axis=2)  # (k, 6, 2)
    own = np.concatenate(
        [
            np.repeat(problem.acc_mean_sigma[:, None] ** 2, 3, axis=1),
            np.repeat(problem.mag_mean_sigma[:, None] ** 2, 3, axis=1),
        ],
        axis=1,
    )
    C = problem.joint_sigma_rad**2 * J_q @ J_q.transpose(0, 2, 1) + own[:, :, None] * np.eye(6)
    np.testing.assert_allclose(reading_covariance(problem, p), C, rtol=1e-5, atol=1e-14)
    W = whitening(problem, p)
    np.testing.assert_allclose(W @ C @ W.transpose(0, 2, 1), np.broadcast_to(np.eye(6), C.shape),
                               atol=1e-6)  # fmt: skip
    assert np.abs(np.triu(W, 1)).max() < 1e-12 * np.abs(W).max()  # lower triangular
    # a row's own joint covariance (a sample taken while moving: rates × timing σ) adds
    # J_q Σ J_qᵀ to that row alone
    rate = np.radians([180.0, -90.0])
    extra = np.zeros((problem.n_poses, 2, 2))
    extra[1] = 0.005**2 * np.outer(rate, rate)
    moving = replace(problem, joint_extra_cov=extra)
    C[1] += J_q[1] @ extra[1] @ J_q[1].T
    np.testing.assert_allclose(reading_covariance(moving, p), C, rtol=1e-5, atol=1e-14)


def test_a_nominal_part_s_readings_are_fitted_at_the_nominal_parameters(
    rig_config: RigConfig,
) -> None:
    """The planner takes the information at `nominal_parameters` without solving: that
    point is where the fit of a nominal part's noise-free readings ends."""
    plan = SMALL.model_copy(update={"torque_check": False})
    field = planner_field(rig_config)
    stats = nominal_stats(plan, rig_config, field)
    problem = acc_mag_problem(stats, rig_config, stats.acc_noise_g, stats.mag_noise_uT)
    p0 = nominal_parameters(problem, field)
    W = whitening(problem, p0)
    assert np.abs(data_residuals(problem, p0, W)).max() < 1e-9
    assert abs(gauge_residual(problem, p0)[0]) < 1e-9
    sol = fit_acc_mag(stats, rig_config, stats.acc_noise_g, stats.mag_noise_uT)
    np.testing.assert_allclose(sol.params, p0, atol=1e-6)
