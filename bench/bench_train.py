"""Training and inference: each route to early stop on a seed sweep (17,360 samples), scored
on a second sweep of the same simulated IMU; the C forward pass's time per sample.

Target (issue 4): training to early stop in ≤ 60 s on 2 CPU cores. Figures, not pass/fail.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from imulab.acquisition.memory import record
from imulab.calibration.fit import fit
from imulab.data.plans import PRESETS
from imulab.data.sweep_csv import SweepData
from imulab.devices.sim.rig import SimRig
from imulab.learning.geometric import geometric_angles
from imulab.learning.metrics import angle_metrics
from imulab.learning.model_file import NetworkModel
from imulab.learning.network_exports import c_header
from imulab.learning.train import TrainOptions, predict_angles, train
from imulab.rig.config import RigConfig, load_rig_config


def sweep(config: RigConfig, run_seed: int) -> SweepData:
    """One mount of the seed plan on simulated part 0; run_seed picks the sweep's noise."""
    return record(SimRig(config, seed=0, run_seed=run_seed), config, PRESETS["seed"])[1]


def c_time_per_sample(model: NetworkModel, config: RigConfig, x: np.ndarray) -> float | None:
    gcc = shutil.which("gcc")
    if gcc is None:
        return None
    with tempfile.TemporaryDirectory() as d:
        folder = Path(d)
        (folder / "net.h").write_text(c_header(model, config))
        (folder / "main.c").write_text(f"""
#include <stdio.h>
#include <time.h>
#include "net.h"
int main(void) {{
  float in[9] = {{{", ".join(f"{v:.6e}f" for v in x)}}}, q[2], acc = 0.0f;
  const int n = 200000;
  clock_t start = clock();
  for (int k = 0; k < n; ++k) {{ in[0] += 1e-7f; imulab_net(in, q); acc += q[0]; }}
  printf("%.9f %f\\n", (double)(clock() - start) / CLOCKS_PER_SEC / n, acc);
  return 0;
}}""")
        subprocess.run(
            [gcc, "-O2", "-o", str(folder / "net"), str(folder / "main.c"), "-lm"], check=True
        )
        out = subprocess.run([str(folder / "net")], capture_output=True, text=True, check=True)
        return float(out.stdout.split()[0])


def main() -> None:
    torch.set_num_threads(2)
    config = load_rig_config()
    data, second = sweep(config, 0), sweep(config, 1)
    cal = fit([data], "full", rig=config)
    still = second.pose >= 0
    held = second.select(still)
    print(
        f"{'route':28s} {'train s':>8s} {'q1 RMSE°':>9s} {'q1 max°':>8s} {'q2 RMSE°':>9s} "
        f"{'q2 max°':>8s}  (on a second sweep, {len(held)} samples)"
    )
    g = angle_metrics(geometric_angles(cal, held, config), held.q_deg, config).joints
    print(
        f"{'geometric (full calibration)':28s} {'-':>8s} {g['q1'].rmse_deg:9.3f} "
        f"{g['q1'].max_error_deg:8.2f} {g['q2'].rmse_deg:9.3f} "
        f"{g['q2'].max_error_deg:8.2f}"
    )
    models = {}
    for arch, inputs in (
        ("seed", "raw"),
        ("seed", "calibrated"),
        ("sincos", "calibrated"),
        ("hybrid", "calibrated"),
        ("sklearn", "calibrated"),
    ):
        t0 = time.perf_counter()
        model = train(data, config, TrainOptions(arch=arch, inputs=inputs), cal)  # type: ignore[arg-type]
        seconds = time.perf_counter() - t0
        m = angle_metrics(predict_angles(model, held, config), held.q_deg, config).joints
        models[(arch, inputs)] = model
        print(
            f"{arch + ' (' + inputs + ')':28s} {seconds:8.1f} {m['q1'].rmse_deg:9.3f} "
            f"{m['q1'].max_error_deg:8.2f} {m['q2'].rmse_deg:9.3f} "
            f"{m['q2'].max_error_deg:8.2f}"
        )
    seed_model = models[("seed", "raw")]
    x = np.hstack([data.acc_g, data.gyro_dps, data.mag_uT])[0]
    per_sample = c_time_per_sample(seed_model, config, x)
    if per_sample is not None:
        print(
            f"seed network, plain-C forward pass (gcc -O2, this CPU): {per_sample * 1e6:.2f} µs "
            "per sample"
        )


if __name__ == "__main__":
    main()
