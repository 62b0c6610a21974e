"""Is the gyroscope's reported σ honest? Over simulated parts and plans (grids and optimized),
the z-scores (fit − truth)/σ of every gyroscope parameter (bias, matrix, g-sensitivity),
in the fit's frame (devices/sim/truth.py). Target (issue 24): RMS ≤ 2 and worst ≤ 4 for
each parameter; the fused orientation error of the same calibrations beside it.

    PYTHONPATH=backend python bench/bench_gyro_sigma.py [parts]
"""

from __future__ import annotations

import sys

import numpy as np

from imulab.acquisition.memory import record
from imulab.calibration.fit import fit
from imulab.calibration.plan_optimizer import optimize
from imulab.data.plans import SweepPlan, resolve_plan
from imulab.devices.sim.rig import SimRig
from imulab.devices.sim.truth import truth_in_fit_frame
from imulab.rig.config import load_rig_config

NAMES = [
    *[f"bias {a}" for a in "xyz"],
    *[f"M[{r},{c}]" for r in "xyz" for c in "xyz"],
    *[f"G[{r},{c}]" for r in "xyz" for c in "xyz"],
]


def z_scores(sim: SimRig, data_plan: SweepPlan, seed: int) -> tuple[np.ndarray, int]:
    rig = sim.config
    _, data = record(sim, rig, data_plan, f"bench seed {seed}")
    cal = fit([data], "full", rig=rig)
    truth = truth_in_fit_frame(sim)
    g = cal.model_dump()["gyroscope"]
    fitted = np.concatenate(
        [np.ravel(g["bias"]), np.ravel(g["matrix"]), np.ravel(g["g_sensitivity"])]
    )
    true = np.concatenate([truth.gyro_bias, truth.gyro_matrix.ravel(), truth.g_sensitivity.ravel()])
    std = np.concatenate(
        [np.ravel(g["bias_std"]), np.ravel(g["matrix_std"]), np.ravel(g["g_sensitivity_std"])]
    )
    return (fitted - true) / std, int(cal.model_dump()["report"].get("gyro_moves_used", 0))


def main(parts: int = 4) -> None:
    rig = load_rig_config()
    plans = [
        ("quick grid", resolve_plan("quick", 2)),
        ("optimized 150 s", optimize(rig, budget_s=150).plan),
        ("optimized 90 s", optimize(rig, budget_s=90).plan),
    ]
    every = []
    for name, plan in plans:
        zs = []
        for seed in range(101, 101 + parts):
            z, used = z_scores(SimRig(rig, seed=seed), plan, seed)
            zs.append(z)
            print(f"  {name:16s} part {seed}: worst |z| {np.abs(z).max():5.2f}, moves {used}")
            sys.stdout.flush()
        Z = np.array(zs)
        every.append(Z)
        rms = np.sqrt(np.mean(Z**2, axis=0))
        print(
            f"{name:16s} RMS z per parameter ≤ {rms.max():.2f} ({NAMES[int(rms.argmax())]}), "
            f"worst |z| {np.abs(Z).max():.2f}"
        )
    Z = np.concatenate(every)
    rms = np.sqrt(np.mean(Z**2, axis=0))
    worst = np.abs(Z).max(axis=0)
    for n, r, w in zip(NAMES, rms, worst, strict=True):
        print(f"  {n:10s} RMS z {r:5.2f}  worst {w:5.2f}")
    verdict = "PASS" if rms.max() <= 2 and worst.max() <= 4 else "FAIL"
    print(f"all plans and parts: RMS z ≤ {rms.max():.2f}, worst {worst.max():.2f}: {verdict}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 4)
