"""The robust filter on the rig (issue 24 item 4), small: where its static error comes from.

A few of bench_time_to_accuracy's parts, calibrated on one plan (the quick grid or the
optimized 150 s plan) and scored on their held-out motion, through the robust filter with
the rig's parameter set (what scoring uses), with the defaults (what a hand's recording gets)
and through the ESKF. Per part: static / moving RMS against the rig (fusion/scoring.py), and
the static error split into tilt and heading over the 2–10 s after each mount's start (the
filter's convergence) and after them.

    PYTHONPATH=backend python bench/bench_robust_rig.py [parts] [quick|optimized]

Figures, not pass/fail; a few minutes on a loaded 2-core machine (the sweeps are simulated,
the seeds fixed, so the figures repeat).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import sys

import numpy as np
from scipy.spatial.transform import Rotation

import imulab.fusion.scoring as scoring
from bench_time_to_accuracy import part
from imulab.acquisition.memory import record
from imulab.calibration.contract import Calibration
from imulab.calibration.fit import fit
from imulab.calibration.plan_optimizer import optimize
from imulab.data.plans import resolve_plan
from imulab.data.sweep_csv import SweepData
from imulab.devices.sim.truth import HELD_OUT_PLAN
from imulab.fusion.filters import FilterKind, robust_params
from imulab.fusion.robust import RobustParams
from imulab.rig.config import RigConfig, load_rig_config
from imulab.rig.kinematics import RigKinematics


def world_errors(
    cal: Calibration, held: SweepData, rig: RigConfig, kind: FilterKind, robust: RobustParams
) -> np.ndarray:
    """(n, 3) rotation vector (deg) from the fused orientation to the rig's, world frame."""
    mounts, field = cal.rig_frame("scoring")
    kinematics = RigKinematics(rig, cal.rig_geometry())
    rig_field = scoring.servo_field_imu(held, mounts, kinematics)
    fused = scoring.fuse(
        cal, held, field, rig_field_imu=rig_field, kind=kind, fusion=rig.fusion, robust=robust
    )
    R_tool_imu = np.stack([mounts[int(m)] for m in held.mount])
    ref = kinematics.R_level_tools(held.q_deg) @ R_tool_imu
    error: np.ndarray = np.degrees(
        Rotation.from_matrix(np.einsum("kij,klj->kil", ref, fused)).as_rotvec()
    )
    return error


def split(err: np.ndarray, held: SweepData) -> str:
    """Static RMS, tilt / heading, over 2–10 s after each mount's start and after that."""
    start = {int(m): float(held.t[held.mount == m][0]) for m in np.unique(held.mount)}
    since = held.t - np.array([start[int(m)] for m in held.mount])
    cells = []
    for a, b in ((2.0, 10.0), (10.0, np.inf)):
        w = (held.pose >= 0) & (since >= a) & (since < b)
        tilt = np.sqrt(np.mean(np.sum(err[w, :2] ** 2, axis=1)))
        heading = np.sqrt(np.mean(err[w, 2] ** 2))
        cells.append(f"{tilt:.2f}/{heading:.2f}")
    return " ".join(cells)


def main(parts: int = 3, plan_name: str = "quick") -> None:
    rig = load_rig_config()
    plan = (
        optimize(rig, budget_s=150).plan if plan_name == "optimized" else resolve_plan("quick", 2)
    )
    print("part  filter        static  moving   tilt/heading 2–10 s, after (°)")
    for seed in range(71, 71 + parts):
        config, sim = part(rig, seed)
        _, data = record(sim, config, plan, "bench")
        cal = fit([data], "full", rig=rig)
        _, held_sim = part(config, seed, run_seed=seed + 1000)
        _, held = record(held_sim, config, HELD_OUT_PLAN, "held out")
        runs: tuple[tuple[str, FilterKind, bool], ...] = (
            ("robust (rig)", "robust", True),
            ("robust (def)", "robust", False),
            ("eskf", "eskf", True),
        )
        for label, kind, on_rig in runs:
            params = robust_params(cal, rig_sweep=on_rig)
            result = scoring.score({"c": cal}, cal, held, config, kind=kind, robust=params)["c"]
            err = world_errors(cal, held, config, kind, params)
            print(
                f"{seed:4d}  {label:12s} {result.static.rms_deg or 0:7.3f} "
                f"{result.moving.rms_deg or 0:7.3f}   {split(err, held)}",
                flush=True,
            )


if __name__ == "__main__":
    main(
        int(sys.argv[1]) if len(sys.argv) > 1 else 3,
        sys.argv[2] if len(sys.argv) > 2 else "quick",
    )
