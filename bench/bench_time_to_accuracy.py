"""Time to accuracy (issue 12): held-out orientation error against rig time on the simulator.

Plans: the seed grid (2 × 868 poses), the quick grid, plans the optimizer chose for 60, 150
and 300 s of rig time, and adaptive sweeps with a 150 s budget (no target) and with a 0.04°
target. Each runs on a few simulated parts (two mounts) and is fitted with the full method;
printed per plan: rig time (the simulated run's sensor clock, moves + settling + samples,
remounts not counted), the planner's predicted error (the datasheet's noise; for adaptive,
the last refit's), and the measured held-out error (TRIAD over 500 orientations, RMS over
parts). Then the adaptive refit's cost: the warm-started full fit on up to 200 poses, one
core (target ≤ 0.1 s). Writes docs/images/time-to-accuracy.png.

Beside TRIAD, what the operator sees (issue 24): the fused orientation (the rig config's
filter, gyroscope included) on held-out motion, a second sweep of the same part on poses and
moves the plan never visited, static and moving RMS against the rig's. Parts are judged on
draws they were not designed on: each part's error draw across the datasheet's ranges (the
simulator's seeds: scale ±3 %, cross-axis ±2 %, offsets), its accelerometer's and
gyroscope's noise 0.5–2× the datasheet's (log-uniform) and its magnetometer's 0.3 µT or
0.6 µT (alternate parts); per plan the median and 90th percentile over the parts, the worst
part's fused figures against the goal (0.3° static, 1.0° moving), the same through the ESKF
on a line of its own (the robust filter, through its rig set, 0.15–0.28° static on these
sweeps, the ESKF 0.14–0.26°: README, 2026-12-17), and the 90th percentile of each part's
ratio to the seed grid's error on the same part (goal ≤ 2×).

    PYTHONPATH=backend python bench/bench_time_to_accuracy.py [parts] [plan names, comma]
        [parts of the seed grid]

The seed grid (2 × 868 poses) is the costly sweep: its last argument runs it on the first
few parts only (the ratios are then over those), the other plans on every part.

Figures, not pass/fail; the machine is shared (timings are the best of 3).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import dataclasses
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from imulab.acquisition.memory import record
from imulab.calibration.acc_mag_fit import fit_acc_mag
from imulab.calibration.adaptive import adaptive_plan
from imulab.calibration.contract import Calibration
from imulab.calibration.fit import fit
from imulab.calibration.plan_check import assess_plan
from imulab.calibration.plan_optimizer import optimize
from imulab.calibration.poses import PoseStats, pose_stats
from imulab.data.documents import Document, Replan
from imulab.data.plans import SweepPlan, resolve_plan
from imulab.devices.sim.rig import SimRig
from imulab.devices.sim.truth import HELD_OUT_PLAN, held_out_orientation_errors_deg
from imulab.fusion.scoring import score
from imulab.rig.config import RigConfig, load_rig_config

FIELDS = ("pose", "mount", "q_deg", "acc_g", "gyro_dps", "mag_uT", "n_samples", "torque", "temp_c")


def first(stats: PoseStats, n: int) -> PoseStats:
    return replace(stats, **{k: getattr(stats, k)[:n] for k in FIELDS})


MAG_NOISE_UT = (0.3, 0.6)  # the magnetometer's per-sample noise, alternate parts


def _with_mag_noise(sim: SimRig, mag_uT: float) -> SimRig:
    """The simulated part with its magnetometer's noise at `mag_uT` (its other sensors' as
    drawn): the simulator scales all three alike, so the bench sets this one itself."""
    model = dataclasses.replace(sim.error_model, mag_noise_uT=mag_uT)
    sim.error_model = model
    sim.imu.error_model = model
    return sim


def part(rig: RigConfig, seed: int, run_seed: int | None = None) -> tuple[RigConfig, SimRig]:
    """A part off the design's: its own error draw, its accelerometer's and gyroscope's noise
    0.5–2× the datasheet's, its magnetometer's 0.3 or 0.6 µT."""
    scale = float(np.exp(np.random.default_rng([seed, 9]).uniform(np.log(0.5), np.log(2.0))))
    config = rig.model_copy(
        update={"simulator": rig.simulator.model_copy(update={"noise_scale": scale})}
    )
    sim = SimRig(config, seed=seed, run_seed=run_seed)
    return config, _with_mag_noise(sim, MAG_NOISE_UT[seed % 2])


def fused_deg(config: RigConfig, seed: int, cal: Calibration) -> tuple[float, float, float, float]:
    """(static, moving) RMS of the fused orientation on held-out motion of the same part,
    through the rig config's filter (the robust one by default), then through the ESKF."""
    _, sim = part(config, seed, run_seed=seed + 1000)
    _, held = record(sim, config, HELD_OUT_PLAN, "held out")
    result = score({"cal": cal}, cal, held, config)["cal"]
    eskf = score({"cal": cal}, cal, held, config, kind="eskf")["cal"]
    return (
        float(result.static.rms_deg),
        float(result.moving.rms_deg),
        float(eskf.static.rms_deg),
        float(eskf.moving.rms_deg),
    )


def _pct(values: list[float]) -> str:
    return f"{np.median(values):7.3f} {np.percentile(values, 90):7.3f}"


def main(parts: int = 10, only: set[str] | None = None, seed_parts: int | None = None) -> None:
    rig = load_rig_config()
    plans: list[tuple[str, SweepPlan | None, float | None, float | None]] = [
        ("seed grid", resolve_plan("seed", 2), None, None),
        ("quick grid", resolve_plan("quick", 2), None, None),
        *[(f"optimized {b:.0f} s", None, float(b), None) for b in (60, 150, 300)],
        ("adaptive 150 s", None, 150.0, None),
        ("adaptive → 0.04°", None, 600.0, 0.04),
    ]
    plans = [p for p in plans if only is None or p[0] in only]
    rows = []
    print(
        f"{'plan':18s} {'poses':>6s} {'rig time':>9s} {'predicted':>10s} "
        f"{'TRIAD med p90':>15s} {'fused static':>15s} {'fused moving':>15s}"
    )
    per_part: dict[str, list[tuple[float, float, float]]] = {}
    for name, plan, budget, target in plans:
        if plan is None and name.startswith("optimized"):
            plan = optimize(rig, budget_s=budget).plan
        errors, times, predicted, poses = [], [], [], []
        static, moving, eskf_static, eskf_moving = [], [], [], []
        count = min(parts, seed_parts or parts) if name == "seed grid" else parts
        for seed in range(71, 71 + count):
            config, sim = part(rig, seed)
            docs: list[Document] = []
            run = plan if plan is not None else adaptive_plan(rig, budget or 0.0, target)
            _, data = record(sim, config, run, "bench", on_document=docs.append)
            cal = fit([data], "full", rig=rig)
            errors.append(float(np.sqrt(np.mean(held_out_orientation_errors_deg(sim, cal) ** 2))))
            s_deg, m_deg, es_deg, em_deg = fused_deg(config, seed, cal)
            static.append(s_deg)
            moving.append(m_deg)
            eskf_static.append(es_deg)
            eskf_moving.append(em_deg)
            times.append(float(data.t[data.pose >= 0].max()))
            replans = [d for d in docs if isinstance(d, Replan)]
            predicted.append(
                replans[-1].predicted_deg
                if replans
                else assess_plan(run, rig).orientation_error_deg
            )
            poses.append(len(np.unique(data.pose[data.pose >= 0])))
        per_part[name] = list(zip(errors, static, moving, strict=True))
        print(
            f"  per part (seed {71}–{71 + count - 1}): TRIAD "
            + " ".join(f"{e:.4f}" for e in errors)
            + "; fused static "
            + " ".join(f"{e:.3f}" for e in static)
            + "; moving "
            + " ".join(f"{e:.3f}" for e in moving)
        )
        rms = float(np.sqrt(np.mean(np.square(errors))))
        rows.append((name, float(np.mean(times)), rms))
        print(
            f"{name:18s} {np.mean(poses):6.0f} {np.mean(times):8.0f}s {np.mean(predicted):9.4f}° "
            f"{_pct(errors)} {_pct(static)} {_pct(moving)}  fused worst "
            f"{max(static):.3f}/{max(moving):.3f}° ({len(errors)} parts; goal 0.3/1.0° met on "
            f"{sum(a <= 0.3 and b <= 1.0 for a, b in zip(static, moving, strict=True))})"
        )
        print(
            f"{'  (ESKF)':18s} {'':6s} {'':9s} {'':10s} {'':15s} {_pct(eskf_static)} "
            f"{_pct(eskf_moving)}  fused worst {max(eskf_static):.3f}/{max(eskf_moving):.3f}°"
        )
        sys.stdout.flush()
    if "seed grid" in per_part:
        base = np.array(per_part["seed grid"])
        for name, figures in per_part.items():
            if name == "seed grid":
                continue
            n = min(len(base), len(figures))
            p90 = np.percentile(np.array(figures[:n]) / base[:n], 90, axis=0)
            print(
                f"  {name:18s} 90th percentile of its error / the seed grid's on the same "
                f"part ({n} parts): TRIAD {p90[0]:.2f}×, fused static {p90[1]:.2f}×, "
                f"moving {p90[2]:.2f}× (goal ≤ 2×)"
            )
    if only is not None:
        return

    # the adaptive sweep's refit: warm-started from the previous one, up to 200 poses
    sim = SimRig(rig, seed=5)
    _, data = record(sim, rig, optimize(rig, budget_s=300).plan, "bench")
    stats = pose_stats(data)
    for n in (50, 100, 200):
        sub = first(stats, min(n, len(stats)))
        cold = fit_acc_mag(sub, rig, stats.acc_noise_g, stats.mag_noise_uT)
        grown = first(stats, min(n + 8, len(stats)))  # eight more poses since the last refit
        best = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            fit_acc_mag(
                grown, rig, stats.acc_noise_g, stats.mag_noise_uT, start=cold.params, passes=1
            )
            best = min(best, time.perf_counter() - t0)
        print(f"refit of {len(grown)} poses, warm-started: {best * 1000:.0f} ms (target 100 ms)")

    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    fig, ax = plt.subplots(figsize=(7, 4))
    for name, t, e in rows:
        ax.loglog(t, e, "o")
        ax.annotate(name, (t, e), textcoords="offset points", xytext=(6, 4), fontsize=8)
    ax.set_xlabel("rig time (s)")
    ax.set_ylabel("held-out orientation error (°, RMS)")
    ax.set_title("Time to accuracy on the simulator (full method, two mounts)")
    ax.grid(True, which="both", alpha=0.3)
    out = Path(__file__).resolve().parent.parent / "docs" / "images" / "time-to-accuracy.png"
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print(f"plot written to {out}")


if __name__ == "__main__":
    main(
        int(sys.argv[1]) if len(sys.argv) > 1 else 10,
        set(sys.argv[2].split(",")) if len(sys.argv) > 2 and sys.argv[2] else None,
        int(sys.argv[3]) if len(sys.argv) > 3 else None,
    )
