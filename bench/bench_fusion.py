"""The orientation filters' cost per sample (one core: the error-state Kalman filter, numpy on
6×6 matrices; Mahony's, pure Python), and their error against the rig's own orientation on a
simulated two-mount seed-plan sweep and on the quick plan's (issue 15's targets there: ≤ 0.2°
RMS static, ≤ 1.0° moving)."""

from __future__ import annotations

import time

from imulab.acquisition.memory import record
from imulab.calibration.contract import identity_calibration
from imulab.calibration.fit import fit
from imulab.data.plans import resolve_plan
from imulab.devices.sim.rig import SimRig
from imulab.fusion.filters import FILTERS
from imulab.fusion.scoring import OrientationScore, fuse, score
from imulab.rig.config import load_rig_config


def main() -> None:
    config = load_rig_config()
    _, data = record(SimRig(config, seed=0), config, resolve_plan("seed", mounts=2), "bench")
    full = fit([data], "full", rig=config)
    seed = fit([data], "seed", rig=config)
    _, field = full.rig_frame("the benchmark")
    for kind in FILTERS:
        t0 = time.perf_counter()
        fuse(full, data, field, kind=kind)
        per_sample = (time.perf_counter() - t0) / len(data)
        print(
            f"{kind} filter: {per_sample * 1e6:.1f} µs per sample ({len(data)} samples); "
            f"the 67 Hz stream needs {67 * per_sample * 100:.2f} % of a core"
        )
    calibrations = {"raw": identity_calibration(), "seed": seed, "full": full}
    for kind in FILTERS:
        report = score(calibrations, full, data, config, kind=kind)
        for name, parts in report.items():
            print(f"seed plan, {kind:6s} {name:5s} " + figures(parts))
    _, quick = record(SimRig(config, seed=0), config, resolve_plan("quick", mounts=2), "bench")
    quick_full = fit([quick], "full", rig=config)
    for kind in FILTERS:
        parts = score({"full": quick_full}, quick_full, quick, config, kind=kind)["full"]
        print(f"quick plan, {kind:6s} full  " + figures(parts))


def figures(parts: OrientationScore) -> str:
    return (
        f"static RMS {parts.static.rms_deg:.3f}° max {parts.static.max_deg:.2f}° | "
        f"moving RMS {parts.moving.rms_deg:.3f}° max {parts.moving.max_deg:.2f}°"
    )


if __name__ == "__main__":
    main()
