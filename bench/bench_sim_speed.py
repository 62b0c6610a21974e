"""How fast the simulated rig runs a plan: the seed plan (868 poses × 20 samples) by default.

Prints the wall and CPU seconds of `record()` (executor + simulator + the sweep in memory),
the samples (every line, moving ones included) per second, and the speed-up over the real
rig (the simulated seconds over the wall seconds). Issue 25's goal: the seed plan in ≤ 20 s.
Figures, not pass/fail: on a shared machine the CPU seconds are the steadier number.

    python bench/bench_sim_speed.py [--plan seed] [--repeats 1]
"""

from __future__ import annotations

import argparse
import time

from imulab.acquisition.memory import record
from imulab.data.plans import PRESETS
from imulab.devices.sim.rig import SimRig
from imulab.rig.config import load_rig_config


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plan", default="seed", choices=sorted(PRESETS))
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()
    config = load_rig_config()
    plan = PRESETS[args.plan]
    for run in range(args.repeats):
        rig = SimRig(config, seed=run)
        wall0, cpu0 = time.perf_counter(), time.process_time()
        stop, data = record(rig, config, plan, "bench", auto_remount=True)
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
        simulated = rig.clock.now()
        print(
            f"plan {plan.name!r}, seed {run}: {stop.exit_status}, {stop.poses_done} poses, "
            f"{len(data)} samples in {wall:.1f} s wall ({cpu:.1f} s CPU): "
            f"{len(data) / wall:,.0f} samples/s; {simulated:.0f} s of rig time "
            f"({simulated / 60:.1f} min), {simulated / wall:.0f}× real time"
        )


if __name__ == "__main__":
    main()
