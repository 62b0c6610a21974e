"""Why a plan is worse on some parts than on others (issue 24 item 4): per part, the held-out
TRIAD error of its full-method calibration, and what each of the calibration's blocks
(accelerometer bias, accelerometer matrix, magnetometer bias, magnetometer matrix) costs on
its own (that block fitted, the others the truth, in the fit's frame: devices/sim/truth.py),
with the block's worst |fit − truth|/σ (the fit's own σ: a large one is a bias the σ does
not cover, a small one an error the information allows). The parts are
bench_time_to_accuracy.py's (their own error draws, noise 0.5–2×, magnetometer 0.3/0.6 µT).

    PYTHONPATH=backend python bench/bench_plan_robustness.py [parts] [plans, comma]

Plans: "quick grid", "seed grid", "optimized 150 s" and "optimized 150 s (poses held)" (the
greedy as it was before 2026-12-17: a pose chosen at few samples kept at them,
`optimize(more_samples=False)`). The same parts for every plan, so the figures compare.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

from imulab.acquisition.memory import record
from imulab.calibration import priors
from imulab.calibration.contract import AxisNoise, Calibration, NoiseModel, SensorNoiseModel
from imulab.calibration.fit import fit
from imulab.calibration.nominal_information import nominal_information
from imulab.calibration.orientation_error import IMU_PARAMETERS
from imulab.calibration.plan_check import nominal_stats, planner_field, planner_sensitivity
from imulab.calibration.plan_optimizer import optimize
from imulab.data.plans import SweepPlan, resolve_plan
from imulab.devices.sim.rig import SimRig
from imulab.devices.sim.truth import held_out_orientation_errors_deg, truth_in_fit_frame
from imulab.rig.config import RigConfig, load_rig_config

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_time_to_accuracy import part

BLOCKS = ("acc bias", "acc matrix", "mag bias", "mag matrix")


def _rms(sim: SimRig, cal: Calibration) -> float:
    return float(np.sqrt(np.mean(held_out_orientation_errors_deg(sim, cal) ** 2)))


def _hybrid(cal: Calibration, sim: SimRig, keep: str) -> Calibration:
    """`cal` with every block but `keep` replaced by the truth (in the fit's frame)."""
    truth = truth_in_fit_frame(sim)
    acc, mag = cal.accelerometer, cal.magnetometer
    if keep != "acc bias":
        acc = acc.model_copy(update={"bias": truth.acc_bias.tolist(), "thermal": None})
    if keep != "acc matrix":
        acc = acc.model_copy(update={"matrix": truth.acc_matrix.tolist()})
    if keep != "mag bias":
        mag = mag.model_copy(update={"bias": truth.mag_bias.tolist()})
    if keep != "mag matrix":
        mag = mag.model_copy(update={"matrix": truth.mag_matrix.tolist()})
    return cal.model_copy(update={"accelerometer": acc, "magnetometer": mag})


def _z(cal: Calibration, sim: SimRig) -> dict[str, float]:
    """Each block's worst |fit − truth|/σ (the magnetometer's matrix up to its scale, which
    TRIAD does not see)."""
    truth = truth_in_fit_frame(sim)
    a, m = cal.accelerometer, cal.magnetometer

    def worst(fitted: object, true: np.ndarray, std: object) -> float:
        if std is None:
            return float("nan")
        f, s = np.ravel(np.asarray(fitted)), np.ravel(np.asarray(std))
        ok = s > 0
        return float(np.max(np.abs(f - np.ravel(true))[ok] / s[ok]))

    mag_matrix = np.asarray(m.matrix)
    scale = np.trace(mag_matrix) / np.trace(truth.mag_matrix)
    return {
        "acc bias": worst(a.bias, truth.acc_bias, a.bias_std),
        "acc matrix": worst(a.matrix, truth.acc_matrix, a.matrix_std),
        "mag bias": worst(m.bias, truth.mag_bias, m.bias_std),
        "mag matrix": worst(mag_matrix, scale * truth.mag_matrix, m.matrix_std),
    }


def plans(rig: RigConfig, names: list[str]) -> dict[str, Callable[[], SweepPlan]]:
    known: dict[str, Callable[[], SweepPlan]] = {
        "quick grid": lambda: resolve_plan("quick", 2),
        "seed grid": lambda: resolve_plan("seed", 2),
        "optimized 150 s": lambda: optimize(rig, budget_s=150).plan,
        "optimized 150 s (poses held)": lambda: (
            optimize(rig, budget_s=150, more_samples=False).plan
        ),
    }
    return {n: known[n] for n in names}


def noise_model(rig: RigConfig, scale: float, mag_uT: float) -> NoiseModel:
    """The datasheet's accelerometer and gyroscope noise × `scale`, the magnetometer's
    `mag_uT` per sample, as a measured model the planner takes."""
    rate = rig.imu.sample_rate_hz

    def sensor(unit: str, sigma: float) -> SensorNoiseModel:
        axis = AxisNoise(white_noise_density=sigma / np.sqrt(rate))
        return SensorNoiseModel(unit=unit, axes={a: axis for a in "xyz"})

    return NoiseModel(
        rate_hz=rate,
        sensors={
            "accelerometer": sensor("g", priors.DATASHEET_ACC_NOISE_G * scale),
            "gyroscope": sensor("deg/s", priors.DATASHEET_GYRO_NOISE_DPS * scale),
            "magnetometer": sensor("uT", mag_uT),
        },
    )


def _covariance(plan: SweepPlan, rig: RigConfig, noise: NoiseModel) -> np.ndarray:
    field = planner_field(rig)
    stats = nominal_stats(plan, rig, field, noise)
    return nominal_information(stats, rig, field).cov[:IMU_PARAMETERS, :IMU_PARAMETERS]


def predicted(rig: RigConfig, plan: SweepPlan, name: str, draws: int = 20000) -> None:
    """The planner's view of `plan` against the seed grid: the predicted ratio per noise
    scenario (the parts' range), each parameter's σ ratio, and how a per-part ratio scatters
    when each plan's error is its own draw from its covariance (two independent sweeps)."""
    grid = resolve_plan("seed", 2)
    A = planner_sensitivity(rig)
    rng = np.random.default_rng(0)

    def errors(cov: np.ndarray) -> np.ndarray:
        w, V = np.linalg.eigh(cov)
        d = rng.standard_normal((draws, len(w))) * np.sqrt(np.clip(w, 0, None)) @ V.T
        return np.sqrt(np.einsum("ki,ij,kj->k", d, A, d))

    for scale, mag in ((0.5, 0.3), (1.0, 0.3), (2.0, 0.3), (0.5, 0.6), (1.0, 0.6), (2.0, 0.6)):
        noise = noise_model(rig, scale, mag)
        C_plan, C_grid = _covariance(plan, rig, noise), _covariance(grid, rig, noise)
        ratio = np.sqrt(np.trace(A @ C_plan) / np.trace(A @ C_grid))
        sigma = np.sqrt(np.diag(C_plan) / np.diag(C_grid))
        drawn = errors(C_plan) / errors(C_grid)
        print(
            f"  predicted, {name}, noise ×{scale:.1f}, mag {mag:.1f} µT: {ratio:.2f}× the seed "
            f"grid (each σ {sigma.min():.2f}–{sigma.max():.2f}×); a part's ratio, two "
            f"independent sweeps: median {np.median(drawn):.2f}×, 90th percentile "
            f"{np.percentile(drawn, 90):.2f}×"
        )


def main(parts: int, names: list[str]) -> None:
    rig = load_rig_config()
    table: dict[str, list[float]] = {}
    for name, make in plans(rig, names).items():
        plan = make()
        print(f"{name}: {len(plan.poses or [])} poses")
        if "grid" not in name:
            predicted(rig, plan, name)
        errors = []
        for seed in range(71, 71 + parts):
            config, sim = part(rig, seed)
            _, data = record(sim, config, plan, "bench")
            cal = fit([data], "full", rig=rig)
            total = _rms(sim, cal)
            errors.append(total)
            alone = {b: _rms(sim, _hybrid(cal, sim, b)) for b in BLOCKS}
            z = _z(cal, sim)
            noise = config.simulator.noise_scale
            print(
                f"  part {seed} (noise ×{noise:.2f}, mag {sim.error_model.mag_noise_uT:.1f} µT): "
                f"TRIAD {total:.4f}°; alone "
                + ", ".join(f"{b} {alone[b]:.4f}° (|z| ≤ {z[b]:.1f})" for b in BLOCKS)
            )
            sys.stdout.flush()
        table[name] = errors
        print(
            f"{name}: TRIAD median {np.median(errors):.4f}°, 90th percentile "
            f"{np.percentile(errors, 90):.4f}°"
        )
    if "seed grid" in table:
        base = np.array(table["seed grid"])
        for name, errors in table.items():
            n = min(len(base), len(errors))
            ratio = np.array(errors[:n]) / base[:n]
            print(
                f"  {name}: / seed grid per part "
                + " ".join(f"{r:.2f}" for r in ratio)
                + f"; median {np.median(ratio):.2f}×, "
                f"90th percentile {np.percentile(ratio, 90):.2f}×"
            )


if __name__ == "__main__":
    main(
        int(sys.argv[1]) if len(sys.argv) > 1 else 5,
        sys.argv[2].split(",") if len(sys.argv) > 2 else ["optimized 150 s"],
    )
