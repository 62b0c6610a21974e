"""The adaptive sweep at a site whose field is not the config's (issue 24.5): the config
says the field dips 65° (the planner's assumption), the simulated site's dips 20°. Against
the optimizer's fixed plan for the same rig time (planned in the config's field), on a few
parts: TRIAD's held-out error (500 orientations, the site's field) and the fused
orientation's on held-out motion (static and moving RMS against the rig's), through the
default (robust) filter and through the ESKF.

    PYTHONPATH=backend python bench/bench_adaptive_site.py [parts] [budget s]

Figures, not pass/fail; the machine is shared.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import sys

import numpy as np

from imulab.acquisition.memory import record
from imulab.calibration.adaptive import adaptive_plan
from imulab.calibration.fit import fit
from imulab.calibration.plan_optimizer import optimize
from imulab.devices.sim.rig import SimRig
from imulab.devices.sim.truth import HELD_OUT_PLAN, held_out_orientation_errors_deg
from imulab.fusion.scoring import score
from imulab.rig.config import RigConfig, load_rig_config

CONFIG_DIP_DEG, SITE_DIP_DEG, FIELD_UT = 65.0, 20.0, 30.0


def at_site(config: RigConfig, seed: int, run_seed: int | None = None) -> SimRig:
    """A simulated part at the site: its field FIELD_UT dipping SITE_DIP_DEG, north along x."""
    sim = SimRig(config, seed=seed, run_seed=run_seed)
    dip = np.radians(SITE_DIP_DEG)
    sim.field_world_uT = FIELD_UT * np.array([np.cos(dip), 0.0, -np.sin(dip)])
    return sim


def main(parts: int = 3, budget_s: float = 150.0) -> None:
    base = load_rig_config("seed")
    config = base.model_copy(
        update={
            "fit": base.fit.model_copy(
                update={"earth_field_uT": FIELD_UT, "earth_field_dip_deg": CONFIG_DIP_DEG}
            )
        }
    )
    fixed = optimize(config, budget_s=budget_s).plan
    print(
        f"config's dip {CONFIG_DIP_DEG:g}°, the site's {SITE_DIP_DEG:g}°; {budget_s:g} s of rig "
        f"time, two mounts, {parts} parts"
    )
    heads = ("poses", 5), ("rig s", 6), ("TRIAD °", 8), ("static °", 9), ("moving °", 9)
    print(f"{'plan':16s} " + " ".join(f"{h:>{w}s}" for h, w in heads) + "  (robust; eskf)")
    for name in ("optimized", "adaptive"):
        triad, static, moving, eskf = [], [], [], []
        for seed in range(91, 91 + parts):
            sim = at_site(config, seed)
            plan = fixed if name == "optimized" else adaptive_plan(config, budget_s, None)
            _, data = record(sim, config, plan, "bench")
            cal = fit([data], "full", rig=config)
            triad.append(float(np.sqrt(np.mean(held_out_orientation_errors_deg(sim, cal) ** 2))))
            _, held = record(at_site(config, seed, seed + 1000), config, HELD_OUT_PLAN, "held out")
            result = score({"cal": cal}, cal, held, config)["cal"]
            static.append(float(result.static.rms_deg))
            moving.append(float(result.moving.rms_deg))
            by_eskf = score({"cal": cal}, cal, held, config, kind="eskf")["cal"]
            eskf.append((float(by_eskf.static.rms_deg), float(by_eskf.moving.rms_deg)))
            poses = len(np.unique(data.pose[data.pose >= 0]))
            print(
                f"{name:16s} {poses:5d} {float(data.t[data.pose >= 0].max()):6.0f} "
                f"{triad[-1]:8.4f} {static[-1]:9.3f} {moving[-1]:9.3f}  eskf "
                f"{eskf[-1][0]:.3f} {eskf[-1][1]:.3f}  (part {seed})"
            )
            sys.stdout.flush()
        print(
            f"{name + ' median':16s} {'':5s} {'':6s} {np.median(triad):8.4f} "
            f"{np.median(static):9.3f} {np.median(moving):9.3f}  eskf "
            f"{np.median([e[0] for e in eskf]):.3f} {np.median([e[1] for e in eskf]):.3f}"
        )


if __name__ == "__main__":
    main(
        int(sys.argv[1]) if len(sys.argv) > 1 else 3,
        float(sys.argv[2]) if len(sys.argv) > 2 else 150.0,
    )
