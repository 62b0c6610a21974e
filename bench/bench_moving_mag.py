"""What the magnetometer's samples taken while moving would add (issue 24 item 4): the
planner's prediction, no sweep run.

Each sample of a move (pose −1 in the sweep CSV) is a magnetometer reading at an orientation
known from the joint angles interpolated to its time. It enters the full fit's information
as a row of its own (calibration/acc_mag_model.py): its own per-sample noise, the joints'
noise (0.12°, taken as independent sample to sample: the pots' rounding is, half the gear
play is not) and the timing's, σ_t² q̇ q̇ᵀ through the kinematics (a sample/joint skew of
σ_t at the joints' rate q̇; 5 ms at 180°/s is 0.9°). Its accelerometer reading is left out
(a huge σ): it holds the centripetal and tangential accelerations of an IMU a few cm off
the axes, which the kinematics give only with a fitted lever arm. The settle's samples
(0.3–0.5 s after each move) are folded into their pose where `settle` says so (after the
ringing's first 0.15 s).

Printed per noise scenario (the parts' range): the predicted TRIAD error of the optimized
150 s plan and of the seed grid, each with and without the moving samples, and the ratios;
and how a part's ratio scatters (two independent draws from the covariances).

    PYTHONPATH=backend python bench/bench_moving_mag.py [timing σ ms, comma] [plan TOML]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import itertools
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from imulab.calibration.acc_mag_model import (
    acc_mag_problem,
    data_jacobian,
    nominal_parameters,
    prior_information,
    whitening,
)
from imulab.calibration.contract import NoiseModel
from imulab.calibration.orientation_error import IMU_PARAMETERS
from imulab.calibration.plan_check import nominal_stats, planner_field, planner_sensitivity
from imulab.calibration.plan_optimizer import optimize
from imulab.calibration.poses import PoseStats
from imulab.data.plans import SweepPlan, expand, resolve_plan
from imulab.rig.config import RigConfig, load_rig_config
from imulab.rig.kinematics import RigKinematics, mount_transform

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_plan_robustness import noise_model

Arr = NDArray[np.float64]
ACC_IGNORED_G = 10.0  # a moving row's accelerometer σ: no information
RING_S = 0.15  # the settle's samples after this join their pose


def moving_samples(plan: SweepPlan, rate_hz: float) -> tuple[Arr, Arr, Arr]:
    """(mount (n,), q_deg (n, 2), q̇ rad/s (n, 2)) of every sample taken while a plan's
    moves run: both joints at the plan's speed, each stopping at its goal (the AX-12A's
    moving speed, no ramp); the first move of each mount (from home) is not counted."""
    v = plan.speed_rpm * 6.0
    poses = expand(plan)
    mounts, qs, rates = [], [], []
    for a, b in itertools.pairwise(poses):
        if a.mount != b.mount:
            continue
        start, goal = np.array([a.q1_deg, a.q2_deg]), np.array([b.q1_deg, b.q2_deg])
        dq = goal - start
        span = np.abs(dq).max() / v
        t = (np.arange(int(span * rate_hz)) + 0.5) / rate_hz
        travel = np.minimum(v * t[:, None], np.abs(dq))
        qs.append(start + np.sign(dq) * travel)
        rates.append(np.where(v * t[:, None] < np.abs(dq), np.sign(dq) * np.radians(v), 0.0))
        mounts.append(np.full(len(t), a.mount))
    return np.concatenate(mounts), np.vstack(qs), np.vstack(rates)


def with_moving(
    stats: PoseStats, plan: SweepPlan, rig: RigConfig, field: Arr, timing_s: float, settle: bool
) -> tuple[PoseStats, Arr, Arr, Arr]:
    """The static poses' stats and the moving samples' rows together; per row the
    accelerometer's and magnetometer's per-sample σ scale (1: a pose's own), and each row's
    joint covariance beyond the joints' noise."""
    rate = rig.imu.sample_rate_hz
    if settle:
        extra = max(0, int((plan.settle_s - RING_S) * rate))
        stats = replace(stats, n_samples=stats.n_samples + extra)
    mount, q, qdot = moving_samples(plan, rate)
    kin = RigKinematics(rig)
    T_mounts = [mount_transform(m) for m in rig.mounts]
    R = np.array(
        [kin.T_world_imu(a, b, T_mounts[m])[:3, :3] for m, (a, b) in zip(mount, q, strict=True)]
    )
    n = len(mount)
    acc = np.einsum("kji,j->ki", R, np.array([0.0, 0.0, 1.0]))
    mag = np.einsum("kji,j->ki", R, field)
    both = PoseStats(
        pose=np.concatenate([stats.pose, -1 - np.arange(n)]),
        mount=np.concatenate([stats.mount, mount]),
        q_deg=np.vstack([stats.q_deg, q]),
        acc_g=np.vstack([stats.acc_g, acc]),
        gyro_dps=np.vstack([stats.gyro_dps, np.zeros((n, 3))]),
        mag_uT=np.vstack([stats.mag_uT, mag]),
        n_samples=np.concatenate([stats.n_samples, np.ones(n, dtype=np.int64)]),
        torque=np.concatenate([stats.torque, np.ones(n)]),
        temp_c=np.concatenate([stats.temp_c, np.full(n, np.nan)]),
        acc_noise_g=stats.acc_noise_g,
        gyro_noise_dps=stats.gyro_noise_dps,
        mag_noise_uT=stats.mag_noise_uT,
    )
    k = len(stats)
    extra_cov = np.zeros((k + n, 2, 2))
    extra_cov[k:] = timing_s**2 * np.einsum("ki,kj->kij", qdot, qdot)
    moving = np.r_[np.zeros(k, bool), np.ones(n, bool)]
    return both, moving, extra_cov, q


def covariance(
    plan: SweepPlan,
    rig: RigConfig,
    noise: NoiseModel,
    timing_s: float | None,
    settle: bool = False,
    moving_weight: float = 1.0,
    moving_joint_deg: float | None = None,
) -> Arr:
    """The fit's covariance of the IMU's 21 parameters at a nominal part: the static poses
    alone (timing_s None) or with the moving samples at timing σ `timing_s`, their
    information × `moving_weight` (a bound: as if the arm moved that much longer), their
    joints' noise `moving_joint_deg` where given (else the static poses', the config's)."""
    field = planner_field(rig)
    stats = nominal_stats(plan, rig, field, noise)
    if timing_s is None:
        problem = acc_mag_problem(stats, rig, stats.acc_noise_g, stats.mag_noise_uT)
    else:
        both, moving, extra_cov, _ = with_moving(stats, plan, rig, field, timing_s, settle)
        problem = acc_mag_problem(both, rig, both.acc_noise_g, both.mag_noise_uT)
        acc_sigma = np.where(moving, ACC_IGNORED_G, problem.acc_mean_sigma)
        if moving_joint_deg is not None:  # each row's joint noise in its own covariance
            k = len(stats)
            extra_cov[:k] += problem.joint_sigma_rad**2 * np.eye(2)
            extra_cov[k:] += np.radians(moving_joint_deg) ** 2 * np.eye(2)
            problem = replace(problem, joint_sigma_rad=0.0)
        problem = replace(problem, acc_mean_sigma=acc_sigma, joint_extra_cov=extra_cov)
    p = nominal_parameters(problem, field)
    J = data_jacobian(problem, p, whitening(problem, p))
    if timing_s is not None:
        J = J.reshape(-1, 6, J.shape[1])
        J[moving] *= np.sqrt(moving_weight)
        J = J.reshape(-1, J.shape[2])
    cov = np.linalg.pinv(J.T @ J + prior_information(problem, p))
    return np.asarray(cov[:IMU_PARAMETERS, :IMU_PARAMETERS])


def main(timings_ms: list[float], plan_path: str | None) -> None:
    rig = load_rig_config()
    # a plan TOML (`imulab plan optimize --out`), else the optimizer's 150 s plan
    plan = resolve_plan(plan_path) if plan_path else optimize(rig, budget_s=150).plan
    grid = resolve_plan("seed", 2)
    A = planner_sensitivity(rig)
    rng = np.random.default_rng(0)
    mount, _, _ = moving_samples(plan, rig.imu.sample_rate_hz)
    gm, _, _ = moving_samples(grid, rig.imu.sample_rate_hz)
    print(f"plan: {len(expand(plan))} poses, {len(mount)} moving samples; grid: {len(gm)}")

    def err(C: Arr) -> float:
        return float(np.sqrt(np.trace(A @ C)))

    def scatter(C1: Arr, C2: Arr, draws: int = 20000) -> tuple[float, float]:
        def e(C: Arr) -> Arr:
            w, V = np.linalg.eigh(C)
            d = rng.standard_normal((draws, len(w))) * np.sqrt(np.clip(w, 0, None)) @ V.T
            return np.sqrt(np.einsum("ki,ij,kj->k", d, A, d))

        r = e(C1) / e(C2)
        return float(np.median(r)), float(np.percentile(r, 90))

    for scale, mag in ((0.5, 0.3), (1.0, 0.3), (2.0, 0.3), (0.5, 0.6), (1.0, 0.6), (2.0, 0.6)):
        noise = noise_model(rig, scale, mag)
        Cp, Cg = covariance(plan, rig, noise, None), covariance(grid, rig, noise, None)
        med, p90 = scatter(Cp, Cg)
        print(
            f"noise ×{scale:.1f}, mag {mag:.1f} µT: static only: plan {err(Cp):.4f}°, grid "
            f"{err(Cg):.4f}°, ratio {err(Cp) / err(Cg):.2f}× (drawn median {med:.2f}×, "
            f"p90 {p90:.2f}×)"
        )
        for ms in timings_ms:
            for settle in (False, True):
                Cpm = covariance(plan, rig, noise, ms / 1e3, settle)
                Cgm = covariance(grid, rig, noise, ms / 1e3, settle)
                med1, p901 = scatter(Cpm, Cg)
                med2, p902 = scatter(Cpm, Cgm)
                print(
                    f"  moving σ_t {ms:g} ms{' + settle' if settle else ''}: plan "
                    f"{err(Cpm):.4f}° ({err(Cp) / err(Cpm):.2f}× better), grid {err(Cgm):.4f}°;"
                    f" vs grid static only {err(Cpm) / err(Cg):.2f}× (median {med1:.2f}, p90 "
                    f"{p901:.2f}); vs grid with its own {err(Cpm) / err(Cgm):.2f}× (median "
                    f"{med2:.2f}, p90 {p902:.2f})"
                )
        # a bound: every second of the plan's 150 s spent moving as well as the poses held
        ms = timings_ms[-1]
        plan_s = float(len(mount)) / rig.imu.sample_rate_hz
        w = 150.0 / plan_s
        Cb = covariance(plan, rig, noise, ms / 1e3, True, w)
        Cgm = covariance(grid, rig, noise, ms / 1e3, True)
        med, p90 = scatter(Cb, Cgm)
        print(
            f"  bound, {plan_s:.0f} s of moving samples × {w:.1f} (σ_t {ms:g} ms, + settle): "
            f"plan {err(Cb):.4f}°, vs grid with its own {err(Cb) / err(Cgm):.2f}× (median "
            f"{med:.2f}, p90 {p90:.2f}); vs grid static only {err(Cb) / err(Cg):.2f}×"
        )
        # the ceiling: the same, the moving samples' joints known exactly, no timing error
        Cc = covariance(plan, rig, noise, 0.0, True, w, moving_joint_deg=0.0)
        Cgc = covariance(grid, rig, noise, 0.0, True, moving_joint_deg=0.0)
        med, p90 = scatter(Cc, Cgc)
        med1, p901 = scatter(Cc, Cg)
        print(
            f"  ceiling, as the bound, moving joints exact and no timing error: plan "
            f"{err(Cc):.4f}°, vs grid with its own {err(Cc) / err(Cgc):.2f}× (median {med:.2f}, "
            f"p90 {p90:.2f}); vs grid static only {err(Cc) / err(Cg):.2f}× (median "
            f"{med1:.2f}, p90 {p901:.2f})"
        )
        sys.stdout.flush()


if __name__ == "__main__":
    main(
        [float(x) for x in sys.argv[1].split(",")] if len(sys.argv) > 1 else [0.0, 2.0, 5.0],
        sys.argv[2] if len(sys.argv) > 2 else None,
    )
