"""Fit speed: the full method on 2 mounts × 868 poses × 20 samples, the ellipsoid method
on 100,000 magnetometer samples.

Targets (issue 3): full fit ≤ 1 s and ellipsoid fit ≤ 100 ms on one core. Threads are
pinned to one before numpy loads. Figures, not pass/fail: the machine is shared, so the
best of several repeats is printed.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import time

import numpy as np

from imulab.acquisition.memory import record
from imulab.calibration.fit import fit
from imulab.calibration.methods.ellipsoid import fit_magnetometer
from imulab.calibration.poses import pose_stats
from imulab.data.plans import resolve_plan
from imulab.devices.sim.rig import SimRig
from imulab.rig.config import load_rig_config


def best_of(fn, repeats: int) -> float:  # type: ignore[no-untyped-def]
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    config = load_rig_config()
    _, data = record(SimRig(config, seed=0), config, resolve_plan("seed", mounts=2), "bench")
    full_s = best_of(lambda: fit([data], "full", rig=config), 3)
    stats_s = best_of(lambda: pose_stats(data), 3)
    print(
        f"full fit, 2 mounts × 868 poses × 20 samples ({len(data)} rows): {full_s:.2f} s "
        f"(target 1 s; of which grouping the samples into poses {stats_s:.2f} s)"
    )

    rng = np.random.default_rng(0)
    directions = rng.normal(size=(100_000, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    soft = np.eye(3) + rng.uniform(-0.05, 0.05, (3, 3))
    mag = 30 * directions @ np.linalg.inv(soft).T + [20.0, -10.0, 35.0]
    mag += rng.normal(0, 0.3, mag.shape)
    ellipsoid_s = best_of(lambda: fit_magnetometer(mag, 30.0), 5)
    print(
        f"ellipsoid fit of 100,000 magnetometer samples: {ellipsoid_s * 1000:.0f} ms "
        "(target 100 ms)"
    )


if __name__ == "__main__":
    main()
