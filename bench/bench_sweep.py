"""How fast the simulated seed sweep and the seed fit run on this machine.

Prints the simulated duration of one mount of the thesis's plan, the wall time it takes on
the fast clock (the speed-up over real time), and the seed fit's time. Figures, not
pass/fail: the machine is shared and noisy, so the speed-up ratio is the number to compare.
"""

from __future__ import annotations

import time

from imulab.acquisition.memory import record
from imulab.calibration.fit import fit
from imulab.data.plans import PRESETS
from imulab.devices.sim.rig import SimRig
from imulab.rig.config import load_rig_config


def main() -> None:
    config = load_rig_config()
    rig = SimRig(config, seed=0)
    t0 = time.perf_counter()
    _, data = record(rig, config, PRESETS["seed"], "bench", auto_remount=False)
    sweep_s = time.perf_counter() - t0
    simulated_s = rig.clock.now()
    print(
        f"seed sweep, 1 mount: {simulated_s:.0f} s simulated ({simulated_s / 60:.1f} min on "
        f"the real rig), {sweep_s:.2f} s wall: {simulated_s / sweep_s:.0f}× real time, "
        f"{len(data)} rows"
    )

    t0 = time.perf_counter()
    repeats = 5
    for _ in range(repeats):
        fit([data], "seed")
    print(f"seed fit of 868 poses: {(time.perf_counter() - t0) / repeats * 1000:.0f} ms")


if __name__ == "__main__":
    main()
