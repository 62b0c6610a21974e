"""The IMU's noise (issue 15): what a long static capture costs in memory and what its
analysis costs in time.

1. A static hold of the simulated rig streamed to a CSV in chunks: the process's peak
   RSS before and after (flat: the rows are not kept), and the simulator's speed.
2. `imulab noise`'s analysis (checks, overlapping Allan deviation of nine axes, the noise
   terms' fit) of a 1-hour capture at 100 Hz. Target: seconds.

Figures, not pass/fail: the machine is shared, so the best of several repeats is printed.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from imulab.acquisition.executor import SweepExecutor
from imulab.data.documents import Document, PoseDone
from imulab.data.plans import PRESETS
from imulab.data.sweep_csv import COLUMNS, SweepData, write_rows
from imulab.devices.sim.rig import SimRig
from imulab.noise.capture import analyse_capture
from imulab.rig.config import load_rig_config


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def capture_memory(minutes: float) -> None:
    config = load_rig_config()
    plan = PRESETS["static"].model_copy(update={"hold_s": minutes * 60})
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "static.csv"
        before = peak_rss_mb()
        t0 = time.perf_counter()
        samples = 0
        with path.open("w", newline="") as file:
            file.write(",".join(COLUMNS) + "\n")

            def write(doc: Document) -> None:
                nonlocal samples
                if isinstance(doc, PoseDone):
                    write_rows(file, doc.rows, header=False)
                    samples += len(doc.rows)

            SweepExecutor(SimRig(config, seed=1), config, plan, "bench", write).run()
        wall = time.perf_counter() - t0
        size = path.stat().st_size / 1e6
    print(
        f"static hold, {minutes:.0f} min simulated ({samples} samples, {size:.0f} MB CSV)"
        f" in {wall:.0f} s ({minutes * 60 / wall:.0f}× real time): peak RSS "
        f"{before:.0f} → {peak_rss_mb():.0f} MB"
    )


def analysis_time(hours: float = 1.0, rate: float = 100.0) -> None:
    rng = np.random.default_rng(0)
    n = int(hours * 3600 * rate)
    t = np.arange(n) / rate
    walk = np.cumsum(rng.normal(0, 1e-3 / np.sqrt(rate), (n, 3)), axis=0)
    data = SweepData(
        t=t,
        mount=np.zeros(n, np.int64),
        pose=np.zeros(n, np.int64),
        q_cmd_deg=np.zeros((n, 2)),
        q_deg=np.zeros((n, 2)),
        acc_g=rng.normal(0, 2e-3, (n, 3)) + np.array([0.0, 0.0, 1.0]),
        gyro_dps=rng.normal(0, 0.08, (n, 3)) + walk,
        mag_uT=rng.normal(0, 0.3, (n, 3)) + np.array([20.0, 0.0, -10.0]),
        temp_c=np.full(n, 30.0),
        source="bench",
    )
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        analyse_capture(data)
        times.append(time.perf_counter() - t0)
    print(f"noise analysis of {hours:.0f} h at {rate:.0f} Hz ({n} samples): {min(times):.2f} s")


if __name__ == "__main__":
    analysis_time()
    capture_memory(float(sys.argv[1]) if len(sys.argv) > 1 else 60.0)
