"""The biases' temperature (issue 18): what a warm-up costs a calibration, with and without the
thermal model.

For simulated parts with datasheet-level thermal coefficients (±1.5 mg/°C, ±0.03 °/s/°C, a
little curvature), the two-mount seed sweep (2 × 868 poses, ~25 min of rig time) runs while
the die warms by 0 (the baseline), 2, 5 and 15 °C (self-heating τ 5 min, the servos' τ
15 min), and the 15 °C warm-up is also swept with the warmup plan. Each sweep is fitted
with the full method twice: biases constant (thermal_order = 0) and modelled in temperature
(auto). Printed per case:
  - held-out orientation error: TRIAD over 500 random orientations, each at a temperature
    drawn across the sweep's span, through the calibration alone (RMS, degrees);
  - the accelerometer's norm residual over the poses (mg RMS);
  - the gyroscope at rest: the RMS of the calibrated rate's per-pose means (°/s);
  - the fitted linear coefficients' error in their own σ (max |z| over the axes).
Figures, not pass/fail; the fit's time is on a shared machine (one BLAS thread).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import sys
import time

import numpy as np

from imulab.acquisition.memory import record
from imulab.calibration.contract import Calibration
from imulab.calibration.fit import fit
from imulab.data.plans import resolve_plan
from imulab.data.sweep_csv import SweepData
from imulab.devices.sim.rig import SimRig
from imulab.devices.sim.truth import held_out_orientation_errors_deg
from imulab.rig.config import RigConfig, load_rig_config

WARMUPS_C = (0.0, 2.0, 5.0, 15.0)


def warming(config: RigConfig, rise_c: float) -> RigConfig:
    sim = config.simulator.model_copy(
        update={
            "die_start_c": 25.0,
            "self_heating_c": 0.6 * rise_c,
            "servo_heating_c": 0.4 * rise_c,
            "self_heating_tau_s": 300.0,
            "servo_heating_tau_s": 900.0,
        }
    )
    return config.model_copy(update={"simulator": sim})


def with_order(config: RigConfig, order: str | int) -> RigConfig:
    return config.model_copy(update={"fit": config.fit.model_copy(update={"thermal_order": order})})


def figures(rig: SimRig, data: SweepData, cal: Calibration) -> tuple[float, float, float, float]:
    span = (float(data.temp_c.min()), float(data.temp_c.max()))
    held_out = held_out_orientation_errors_deg(rig, cal, temp_range_c=span)
    temp = data.temp_c if cal.thermal_sensors else None
    _, gyro, _ = cal.apply(data.acc_g, data.gyro_dps, data.mag_uT, temp)
    poses = np.unique(data.pose[data.pose >= 0])
    means = np.array([gyro[data.pose == p].mean(axis=0) for p in poses])
    z = np.nan
    thermal = cal.accelerometer.thermal
    if thermal is not None and thermal.coeffs_std is not None:
        model = rig.error_model
        slope = model.acc_thermal_g[0] + 2 * model.acc_thermal_g[1] * (
            thermal.t_ref_c - model.thermal_ref_c
        )
        z = float(np.max(np.abs((np.array(thermal.coeffs[0]) - slope) / thermal.coeffs_std[0])))
    acc_mg = cal.report.accelerometer_norm_residual_mg_rms if cal.report else None
    return (
        float(np.sqrt(np.mean(held_out**2))),
        float(acc_mg or np.nan),
        float(np.sqrt(np.mean(means**2))),
        z,
    )


def main(parts: int = 2) -> None:
    base = load_rig_config()
    cases = [(rise, "seed") for rise in WARMUPS_C] + [(15.0, "warmup")]
    print(
        "warm-up  plan     part  span °C      |  constant biases: held-out  acc norm  gyro rest"
        "  |  thermal model: held-out  acc norm  gyro rest  order  max|z| c1  fit s"
    )
    for rise, plan_name in cases:
        config = warming(base, rise)
        for seed in range(21, 21 + parts):
            rig = SimRig(config, seed=seed)
            _, data = record(rig, config, resolve_plan(plan_name, mounts=2), "bench")
            flat = fit([data], "full", rig=with_order(config, 0))
            t0 = time.perf_counter()
            modelled = fit([data], "full", rig=with_order(config, "auto"))
            took = time.perf_counter() - t0
            a, b = figures(rig, data, flat), figures(rig, data, modelled)
            order = modelled.accelerometer.thermal.order if modelled.accelerometer.thermal else 0
            print(
                f"{rise:5.0f} °C  {plan_name:7s}  {seed:4d}  "
                f"{data.temp_c.min():5.1f}–{data.temp_c.max():5.1f}  |  "
                f"{a[0]:8.4f}°  {a[1]:7.3f} mg  {a[2]:7.4f} °/s  |  "
                f"{b[0]:8.4f}°  {b[1]:7.3f} mg  {b[2]:7.4f} °/s  {order:4d}  "
                f"{b[3]:8.1f}  {took:5.1f}"
            )
            sys.stdout.flush()


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 2)
