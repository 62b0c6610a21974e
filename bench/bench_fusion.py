"""The orientation filter's cost per sample (pure Python Mahony, one core), and its error on a
simulated two-mount seed-plan sweep against the rig's own orientation."""

from __future__ import annotations

import time

from imulab.acquisition.memory import record
from imulab.acquisition.plans import resolve_plan
from imulab.calibration.contract import identity_calibration
from imulab.calibration.fit import fit
from imulab.devices.sim.rig import SimRig
from imulab.fusion.scoring import fuse, score
from imulab.rig.config import load_rig_config


def main() -> None:
    config = load_rig_config()
    _, data = record(SimRig(config, seed=0), config, resolve_plan("seed", mounts=2), "bench")
    full = fit([data], "full", rig=config)
    seed = fit([data], "seed", rig=config)
    _, field = full.rig_frame("the benchmark")
    t0 = time.perf_counter()
    fuse(full, data, field)
    per_sample = (time.perf_counter() - t0) / len(data)
    print(
        f"Mahony filter: {per_sample * 1e6:.1f} µs per sample ({len(data)} samples); "
        f"the 67 Hz stream needs {67 * per_sample * 100:.2f} % of a core"
    )
    report = score({"raw": identity_calibration(), "seed": seed, "full": full}, full, data, config)
    for name, parts in report.items():
        print(
            f"{name:5s} static RMS {parts['static']['rms_deg']:.3f}° max "
            f"{parts['static']['max_deg']:.2f}° | moving RMS {parts['moving']['rms_deg']:.3f}°"
            f" max {parts['moving']['max_deg']:.2f}°"
        )


if __name__ == "__main__":
    main()
