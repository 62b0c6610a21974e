"""The rig calibrated with the IMU (issue 17): what the rig's parameters cost and what they buy.

1. Cost: the full fit on 2 mounts × 868 poses × 20 samples of the `bracket-rig` preset, with
   the rig's parameters estimated (the default) and with its nominal chain taken as exact
   (fit.rig_model = false). Target: ≤ 1 s on one core with the rig's parameters.
2. Accuracy: the held-out orientation error (TRIAD over 500 random orientations, through the
   IMU's calibration alone) of a perfect rig, the bent rig with its parameters estimated and
   the bent rig fitted as if it were perfect, over a few simulated parts.

Threads are pinned to one before numpy loads. Figures, not pass/fail: the machine is shared,
so the best of several repeats is printed.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import sys

import numpy as np

from bench_fit import best_of  # bench/ is on the path: these run as scripts
from imulab.acquisition.memory import record
from imulab.calibration.contract import Calibration
from imulab.calibration.fit import fit
from imulab.data.plans import resolve_plan
from imulab.devices.sim.rig import SimRig
from imulab.devices.sim.truth import held_out_orientation_errors_deg
from imulab.rig.config import RigConfig, load_rig_config


def nominal(config: RigConfig) -> RigConfig:
    """`config` fitted as if its chain were exact."""
    return config.model_copy(update={"fit": config.fit.model_copy(update={"rig_model": False})})


def perfect(config: RigConfig) -> RigConfig:
    """`config` with a simulated rig that is built exactly as its nominal chain says."""
    sim = load_rig_config().simulator
    return config.model_copy(update={"simulator": sim})


def rms_deg(rig: SimRig, cal: Calibration) -> float:
    return float(np.sqrt(np.mean(held_out_orientation_errors_deg(rig, cal) ** 2)))


def main(parts: int = 3) -> None:
    bracket = load_rig_config("bracket-rig")
    plan = resolve_plan("seed", mounts=2)
    _, data = record(SimRig(bracket, seed=0), bracket, plan, "bench")
    with_rig = best_of(lambda: fit([data], "full", rig=bracket), 3)
    without = best_of(lambda: fit([data], "full", rig=nominal(bracket)), 3)
    print(
        f"full fit, bracket-rig, 2 mounts × 868 poses × 20 samples ({len(data)} rows): "
        f"{with_rig:.2f} s with the rig's parameters (target 1 s), "
        f"{without:.2f} s with the nominal chain ({with_rig / without:.2f}×)"
    )

    medium = plan.model_copy(  # every third q1, every second q2 of the seed's grid
        update={
            "q1": plan.q1.model_copy(update={"step_deg": 30.0}),
            "q2": plan.q2.model_copy(update={"step_deg": 20.0}),
        }
    )
    rows = []
    for seed in range(61, 61 + parts):
        sim = SimRig(perfect(bracket), seed=seed)
        _, sweep = record(sim, bracket, medium, "bench")
        ideal = rms_deg(sim, fit([sweep], rig=perfect(bracket)))
        sim = SimRig(bracket, seed=seed)
        _, sweep = record(sim, bracket, medium, "bench")
        modelled = rms_deg(sim, fit([sweep], rig=bracket))
        exact = rms_deg(sim, fit([sweep], rig=nominal(bracket)))
        rows.append((seed, ideal, modelled, exact))
        print(
            f"part {seed}: perfect rig {ideal:.3f}°, bent rig with its parameters "
            f"{modelled:.3f}°, bent rig as if perfect {exact:.2f}° (held-out RMS)"
        )
    ideal, modelled, exact = (
        float(np.sqrt(np.mean(np.square(c)))) for c in list(zip(*rows, strict=True))[1:]
    )
    print(
        f"over {parts} parts: bent/perfect {modelled / ideal:.2f}× with the rig's parameters "
        f"(issue 17's bound 1.5×), {exact / ideal:.0f}× without"
    )


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 3)
