"""The magnetometer's moving samples measured, not predicted (issue 24 item 4): on simulated
parts, the full fit's accelerometer and magnetometer solved again with each moving sample of
the sweep (pose −1, the joints turning faster than 5°/s) as a row of its own
(bench_moving_mag.py's model: the sample's noise, the joints' 0.12°, the timing's σ_t² q̇ q̇ᵀ;
its accelerometer left out), and the held-out TRIAD error against the same solve without
them. The fit's other parts (gyroscope, rig report) are the full method's; the thermal
design is the full fit's own, so the solve without the moving rows is the full fit's.

    PYTHONPATH=backend python bench/bench_moving_mag_measured.py [parts] [timing σ ms] [plan]
        [grid]

`grid`: the seed grid as well, on the same parts, and each part's ratio of the plan's error
to the grid's, with and without the moving samples (the grid's sweep is the costly part).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from imulab.acquisition.memory import record
from imulab.calibration.acc_mag_fit import fit_acc_mag, solve_whitened
from imulab.calibration.acc_mag_model import (
    AccMagProblem,
    acc_mag_problem,
    unpack,
)
from imulab.calibration.contract import Calibration
from imulab.calibration.fit import fit
from imulab.calibration.plan_optimizer import optimize
from imulab.calibration.poses import PoseStats, pose_stats
from imulab.calibration.thermal import ThermalDesign
from imulab.data.plans import SweepPlan, resolve_plan
from imulab.data.sweep_csv import SweepData
from imulab.devices.sim.rig import SimRig
from imulab.devices.sim.truth import held_out_orientation_errors_deg
from imulab.rig.config import RigConfig, load_rig_config

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_moving_mag import ACC_IGNORED_G
from bench_time_to_accuracy import part

Arr = NDArray[np.float64]
MOVING_DPS = 5.0  # a pose −1 row whose joints turn faster than this is a moving sample


def with_moving_rows(data: SweepData, stats: PoseStats) -> tuple[PoseStats, Arr, Arr]:
    """The poses' stats and the sweep's moving samples as rows of their own; the moving
    rows' mask and each row's joint rates (rad/s, 0 for the poses)."""
    rate = np.gradient(data.q_deg, data.t, axis=0)  # deg/s, the rows are in time order
    keep = (data.pose < 0) & np.isfinite(data.q_deg).all(axis=1)
    keep &= np.abs(rate).max(axis=1) > MOVING_DPS
    n = int(keep.sum())
    both = PoseStats(
        pose=np.concatenate([stats.pose, -1 - np.arange(n)]),
        mount=np.concatenate([stats.mount, data.mount[keep]]),
        q_deg=np.vstack([stats.q_deg, data.q_deg[keep]]),
        acc_g=np.vstack([stats.acc_g, data.acc_g[keep]]),
        gyro_dps=np.vstack([stats.gyro_dps, data.gyro_dps[keep]]),
        mag_uT=np.vstack([stats.mag_uT, data.mag_uT[keep]]),
        n_samples=np.concatenate([stats.n_samples, np.ones(n, dtype=np.int64)]),
        torque=np.concatenate([stats.torque, data.torque_on[keep]]),
        temp_c=np.concatenate([stats.temp_c, data.temp_c[keep]]),
        acc_noise_g=stats.acc_noise_g,
        gyro_noise_dps=stats.gyro_noise_dps,
        mag_noise_uT=stats.mag_noise_uT,
    )
    moving = np.r_[np.zeros(len(stats), bool), np.ones(n, bool)]
    qdot = np.vstack([np.zeros((len(stats), 2)), np.radians(rate[keep])])
    return both, moving, qdot


def with_acc_mag(cal: Calibration, problem: AccMagProblem, p: Arr) -> Calibration:
    """`cal` with its accelerometer and magnetometer those of `p`."""
    u = unpack(problem, p)
    lay = problem.layout
    acc = cal.accelerometer.model_copy(
        update={"bias": u.acc_bias.tolist(), "matrix": u.acc_matrix.tolist()}
    )
    if acc.thermal is not None:
        coeffs = p[lay.acc_thermal].reshape(lay.thermal_order, 3).tolist()
        acc = acc.model_copy(update={"thermal": acc.thermal.model_copy(update={"coeffs": coeffs})})
    mag = cal.magnetometer.model_copy(
        update={"bias": u.mag_bias.tolist(), "matrix": u.mag_matrix.tolist()}
    )
    return cal.model_copy(update={"accelerometer": acc, "magnetometer": mag})


def _rms(sim: SimRig, cal: Calibration) -> float:
    return float(np.sqrt(np.mean(held_out_orientation_errors_deg(sim, cal) ** 2)))


def measure(rig: RigConfig, plan: SweepPlan, seed: int, timing_ms: float) -> tuple[float, ...]:
    """(full fit, this solve without, with the moving samples) held-out TRIAD RMS (deg) and
    the moving samples' count, for part `seed` swept with `plan`."""
    config, sim = part(rig, seed)
    _, data = record(sim, config, plan, "bench")
    cal = fit([data], "full", rig=rig)
    stats = pose_stats(data)
    th = cal.accelerometer.thermal
    design = (
        ThermalDesign(th.t_ref_c, len(th.coeffs), th.t_min_c, th.t_max_c, True)
        if th is not None and th.t_min_c is not None and th.t_max_c is not None
        else None
    )
    acc_noise, mag_noise = stats.acc_noise_g, stats.mag_noise_uT
    static = fit_acc_mag(stats, rig, acc_noise, mag_noise, thermal=design, max_nfev=100)
    both, moving, qdot = with_moving_rows(data, stats)
    problem = acc_mag_problem(both, rig, acc_noise, mag_noise, thermal=design)
    extra = (timing_ms / 1e3) ** 2 * np.einsum("ki,kj->kij", qdot, qdot)
    problem = replace(
        problem,
        acc_mean_sigma=np.where(moving, ACC_IGNORED_G, problem.acc_mean_sigma),
        joint_extra_cov=extra,
    )
    p = solve_whitened(problem, static.params.copy(), passes=2, max_nfev=200)[0].x
    problem_static = acc_mag_problem(stats, rig, acc_noise, mag_noise, thermal=design)
    return (
        _rms(sim, cal),
        _rms(sim, with_acc_mag(cal, problem_static, static.params)),
        _rms(sim, with_acc_mag(cal, problem, p)),
        float(moving.sum()),
    )


def _pct(x: Arr) -> str:
    return f"median {np.median(x):.4g}, 90th percentile {np.percentile(x, 90):.4g}"


def main(parts: int, timing_ms: float, plan_spec: str | None, grid: bool) -> None:
    rig: RigConfig = load_rig_config()
    plan = resolve_plan(plan_spec) if plan_spec else optimize(rig, budget_s=150).plan
    runs = {"plan": plan, **({"seed grid": resolve_plan("seed", 2)} if grid else {})}
    table: dict[str, Arr] = {}
    for name, run in runs.items():
        rows = []
        for seed in range(71, 71 + parts):
            e_full, e_static, e_moving, n = measure(rig, run, seed, timing_ms)
            rows.append((e_static, e_moving))
            print(
                f"{name}, part {seed}: {n:.0f} moving samples; TRIAD full fit {e_full:.4f}°, "
                f"this solve without them {e_static:.4f}°, with them {e_moving:.4f}° "
                f"({e_static / e_moving:.2f}× better)"
            )
            sys.stdout.flush()
        table[name] = np.array(rows)
        e = table[name]
        print(
            f"{name} (σ_t {timing_ms:g} ms): without {_pct(e[:, 0])}°; with {_pct(e[:, 1])}°; "
            f"each part's gain {_pct(e[:, 0] / e[:, 1])}×"
        )
    if grid:
        P, G = table["plan"], table["seed grid"]
        for label, r in (
            ("both without", P[:, 0] / G[:, 0]),
            ("the plan with, the grid without", P[:, 1] / G[:, 0]),
            ("both with", P[:, 1] / G[:, 1]),
        ):
            print(f"plan / seed grid per part, {label}: {_pct(r)}×")


if __name__ == "__main__":
    main(
        int(sys.argv[1]) if len(sys.argv) > 1 else 3,
        float(sys.argv[2]) if len(sys.argv) > 2 else 2.0,
        sys.argv[3] if len(sys.argv) > 3 and sys.argv[3] else None,
        len(sys.argv) > 4 and sys.argv[4] == "grid",
    )
