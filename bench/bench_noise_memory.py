"""`imulab noise`'s peak memory against the capture's length (issue 28 / 25.2: a multi-hour
sweep CSV analysed in flat memory per sample).

A static capture (white noise on a level IMU at 100 Hz, with magnetometer and temperature,
no joints: what `imulab import rosbag` or a hold writes) is written as a sweep CSV at 1× and
4× a base length; each is read and analysed by `imulab noise` in a fresh process, whose peak
RSS (VmHWM) is printed with the growth per sample over the 1× file's, and the time the read
and the analysis took.

Figures, not pass/fail: a shared machine's RSS varies by a few MB between runs.

    python bench/bench_noise_memory.py [--base 200000]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from imulab.data.sweep_csv import COLUMNS

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_rosbag_memory import PEAK  # the child's own peak (VmHWM)

RATE_HZ = 100.0
BLOCK = 100_000  # rows written at a time

CHILD = (
    PEAK
    + """
import sys, time, json
from imulab.data.sweep_csv import read_sweep_csv
from imulab.noise.capture import analyse_capture
start = time.perf_counter()
data = read_sweep_csv(sys.argv[1])
read_s = time.perf_counter() - start
report = analyse_capture(data)
total_s = time.perf_counter() - start
figures = {"samples": len(data), "read_s": read_s, "total_s": total_s, "peak_kb": peak_kb()}
print(json.dumps(figures))
"""
)


def write_static_csv(path: Path, samples: int, seed: int = 25) -> None:
    """`samples` rows at 100 Hz held level, joints empty, torque on, a block at a time."""
    rng = np.random.default_rng(seed)
    with path.open("w") as f:
        f.write(",".join(COLUMNS) + "\n")
        for start in range(0, samples, BLOCK):
            n = min(BLOCK, samples - start)
            t = (start + np.arange(n)) / RATE_HZ
            acc = np.array([0.0, 0.0, 1.0]) + 3e-3 * rng.standard_normal((n, 3))
            gyro = 0.05 * rng.standard_normal((n, 3))
            mag = np.array([20.0, 0.0, -40.0]) + 0.2 * rng.standard_normal((n, 3))
            temp = 25.0 + 1e-5 * (start + np.arange(n))
            lines = [
                f"{t[i]:.9g},0,0,,,,,{acc[i, 0]:.9g},{acc[i, 1]:.9g},{acc[i, 2]:.9g},"
                f"{gyro[i, 0]:.9g},{gyro[i, 1]:.9g},{gyro[i, 2]:.9g},"
                f"{mag[i, 0]:.9g},{mag[i, 1]:.9g},{mag[i, 2]:.9g},{temp[i]:.9g},1\n"
                for i in range(n)
            ]
            f.writelines(lines)


def measure(csv: Path) -> dict[str, float]:
    out = subprocess.run(
        [sys.executable, "-c", CHILD, str(csv)], capture_output=True, text=True, check=True
    )
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", type=int, default=200_000, help="samples of the 1× capture")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="imulab-noise-bench-") as folder:
        figures = {}
        for k in (1, 4):
            path = Path(folder) / f"static-{k}.csv"
            write_static_csv(path, k * args.base)
            figures[k] = measure(path)
            f = figures[k]
            print(
                f"{k}× {int(f['samples'])} samples ({f['samples'] / RATE_HZ / 3600:.2f} h, "
                f"{path.stat().st_size / 1e6:.0f} MB): peak RSS {f['peak_kb'] / 1024:.0f} MB, "
                f"read {f['read_s']:.2f} s, read + noise {f['total_s']:.2f} s"
            )
        grown = (figures[4]["peak_kb"] - figures[1]["peak_kb"]) * 1024
        print(f"growth: {grown / (3 * args.base):.0f} bytes a sample")


if __name__ == "__main__":
    main()
