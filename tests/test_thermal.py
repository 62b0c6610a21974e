"""The biases' temperature (issue 18): the simulated die warms, the full fit models the biases
as polynomials in temperature, the contract, the exports and the checks on a `temp` column."""

from __future__ import annotations

import itertools
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from imulab.calibration.contract import (
    Calibration,
    SensorCalibration,
    ThermalModel,
    parse_calibration,
)
from imulab.calibration.fit import fit
from imulab.calibration.poses import FitError
from imulab.cli import main
from imulab.data.plans import PRESETS, GridAxis, SweepPlan, expand
from imulab.data.sweep_csv import SweepData, read_sweep_csv, write_rows
from imulab.devices.imu_protocol import CountsLine, decode, encode, xor_checksum
from imulab.devices.sim.rig import SimRig
from imulab.devices.sim.truth import held_out_orientation_errors_deg
from imulab.interop.calibration_exports import (
    STANDARD_G_MPS2,
    ExportError,
    c_header,
    px4_thermal_params,
)
from imulab.rig.config import RigConfig, load_rig_config
from imulab.service.session import SweepJob
from tests.conftest import compile_and_run_c, run_sim_sweep

# Its module-scoped fixtures are built once: all its tests on one worker.
pytestmark = pytest.mark.xdist_group("thermal")

# A warm-up the tests can afford: 4 °C with a 1-minute time constant over ~3 min of poses.
WARM_PLAN = SweepPlan(
    name="warm-test",
    q1=GridAxis(start_deg=0, stop_deg=270, step_deg=90),
    q2=GridAxis(start_deg=0, stop_deg=300, step_deg=60),
    samples_per_pose=20,
    settle_s=0.3,
    cycles=4,
    mounts=2,
)


def warming(config: RigConfig, rise_c: float = 4.0, tau_s: float = 60.0) -> RigConfig:
    sim = config.simulator.model_copy(
        update={"die_start_c": 25.0, "self_heating_c": rise_c, "self_heating_tau_s": tau_s}
    )
    return config.model_copy(update={"simulator": sim})


def with_order(config: RigConfig, order: str | int) -> RigConfig:
    return config.model_copy(update={"fit": config.fit.model_copy(update={"thermal_order": order})})


@pytest.fixture(scope="module")
def warm_sweep() -> tuple[SimRig, SweepData, RigConfig]:
    config = warming(load_rig_config())
    rig, data = run_sim_sweep(config, WARM_PLAN, seed=5)
    return rig, data, config


@pytest.fixture(scope="module")
def warm_fit(warm_sweep: tuple[SimRig, SweepData, RigConfig]) -> Calibration:
    _, data, config = warm_sweep
    return fit([data], "full", rig=config)


def rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(a))))


def test_the_simulated_die_warms_and_the_servos_with_it() -> None:
    config = warming(load_rig_config())
    config = config.model_copy(
        update={"simulator": config.simulator.model_copy(update={"servo_heating_c": 2.0})}
    )
    rig = SimRig(config, seed=1)
    assert rig.die.at(0.0) == pytest.approx(25.0)
    assert rig.die.at(1e6) == pytest.approx(31.0)
    cold = rig.servos.health(1)["temperature_c"]
    rig.clock.sleep(2000.0)
    assert rig.servos.health(1)["temperature_c"] > cold + 5.0  # a servo warms more than the IMU
    # the reading follows the die and the biases follow it
    line = rig.imu.read_counts()
    sample = rig.imu.read()
    assert sample.temp_c == pytest.approx(rig.die.at(sample.t_s), abs=0.3)
    assert line.temp is not None
    model = rig.error_model
    shift = model.acc_bias_at(rig.die.at(sample.t_s)) - model.acc_bias_g
    expected = model.acc_thermal_g[0] * (rig.die.at(sample.t_s) - model.thermal_ref_c)
    np.testing.assert_allclose(shift, expected, atol=abs(model.acc_thermal_g[1]).max() * 40)


def test_by_default_the_die_holds_and_the_biases_are_the_parts(rig_config: RigConfig) -> None:
    rig = SimRig(rig_config, seed=2)
    rig.clock.sleep(5000.0)
    assert rig.die.at(rig.clock.now()) == rig_config.simulator.thermal_ref_c
    np.testing.assert_array_equal(
        rig.error_model.acc_bias_at(rig.die.at(rig.clock.now())), rig.error_model.acc_bias_g
    )


def test_the_fit_recovers_the_thermal_coefficients(
    warm_sweep: tuple[SimRig, SweepData, RigConfig], warm_fit: Calibration
) -> None:
    rig, data, _ = warm_sweep
    assert data.temp_c.min() < 25.5 and data.temp_c.max() > 28.5
    model = rig.error_model
    for section, truth in (
        (warm_fit.accelerometer, model.acc_thermal_g),
        (warm_fit.gyroscope, model.gyro_thermal_dps),
    ):
        thermal = section.thermal
        assert thermal is not None and thermal.order == 1
        assert thermal.t_min_c == pytest.approx(data.temp_c.min(), abs=0.2)
        assert thermal.coeffs_std is not None
        # the truth's linear term, and its curvature's slope at the fit's reference
        slope = truth[0] + 2 * truth[1] * (thermal.t_ref_c - model.thermal_ref_c)
        z = (np.asarray(thermal.coeffs[0]) - slope) / np.asarray(thermal.coeffs_std[0])
        assert np.all(np.abs(z) < 4.0), z
    # the bias at the fit's reference temperature is the part's there
    acc_bias_ref = model.acc_bias_at(warm_fit.accelerometer.thermal.t_ref_c)  # type: ignore[union-attr]
    z = (np.asarray(warm_fit.accelerometer.bias) - acc_bias_ref) / np.asarray(
        warm_fit.accelerometer.bias_std
    )
    assert np.all(np.abs(z) < 4.0), z
    report = warm_fit.report
    assert report is not None and report.thermal is not None and report.thermal.modelled
    assert report.thermal.accelerometer is not None and len(report.thermal.accelerometer.bias) > 5
    assert any("polynomials in the die's temperature" in n for n in report.notes)


def test_the_thermal_model_is_what_keeps_a_warming_sweep_accurate(
    warm_sweep: tuple[SimRig, SweepData, RigConfig], warm_fit: Calibration
) -> None:
    rig, data, config = warm_sweep
    span = (float(data.temp_c.min()), float(data.temp_c.max()))
    constant = fit([data], "full", rig=with_order(config, 0))
    assert constant.accelerometer.thermal is None and constant.gyroscope.thermal is None
    with_model = rms(held_out_orientation_errors_deg(rig, warm_fit, temp_range_c=span))
    without = rms(held_out_orientation_errors_deg(rig, constant, temp_range_c=span))
    assert with_model < without / 3, (with_model, without)
    assert with_model < 0.05
    # the accelerometer's norm residual is back at its noise
    assert warm_fit.report is not None and constant.report is not None
    modelled = warm_fit.report.accelerometer_norm_residual_mg_rms
    assert modelled is not None and constant.report.accelerometer_norm_residual_mg_rms is not None
    assert modelled < 0.6 * constant.report.accelerometer_norm_residual_mg_rms
    # the gyroscope at rest reads ~0 across the span only with the model
    still = data.pose >= 0
    _, gyro_model, _ = warm_fit.apply(data.acc_g, data.gyro_dps, data.mag_uT, data.temp_c)
    _, gyro_const, _ = constant.apply(data.acc_g, data.gyro_dps, data.mag_uT, data.temp_c)
    early, late = still & (data.temp_c < span[0] + 0.5), still & (data.temp_c > span[1] - 0.5)
    drift_model = np.abs(gyro_model[late].mean(axis=0) - gyro_model[early].mean(axis=0)).max()
    drift_const = np.abs(gyro_const[late].mean(axis=0) - gyro_const[early].mean(axis=0)).max()
    assert drift_model < 0.3 * drift_const, (drift_model, drift_const)


def test_an_order_the_span_cannot_determine_is_said(
    warm_sweep: tuple[SimRig, SweepData, RigConfig],
) -> None:
    _, data, config = warm_sweep
    cal = fit([data], "full", rig=with_order(config, 3))
    assert cal.accelerometer.thermal is not None and cal.accelerometer.thermal.order == 3
    assert cal.report is not None
    note = next(n for n in cal.report.notes if "too little to determine" in n)
    assert "order 3" in note and "determines order 1" in note
    assert cal.report.thermal is not None and not cal.report.thermal.determined


def test_a_small_span_still_corrects_the_drift_and_says_so(rig_config: RigConfig) -> None:
    config = warming(rig_config, rise_c=1.2, tau_s=40.0)
    plan = PRESETS["quick"].model_copy(update={"mounts": 2, "cycles": 3})
    _, data = run_sim_sweep(config, plan, seed=6)
    cal = fit([data], "full", rig=config)
    assert cal.accelerometer.thermal is not None and cal.accelerometer.thermal.order == 1
    assert cal.report is not None
    assert any("corrects the biases' drift within the sweep" in n for n in cal.report.notes)


def test_constant_temperature_means_no_thermal_section(
    quick_sweep: tuple[SimRig, SweepData],
) -> None:
    cal = fit([quick_sweep[1]], "full")
    assert cal.thermal_sensors == []
    assert cal.report is not None and cal.report.thermal is not None
    assert not cal.report.thermal.modelled
    assert cal.report.thermal.span_c[1] - cal.report.thermal.span_c[0] < 0.5


# --- the contract ------------------------------------------------------------------------


def test_the_thermal_section_round_trips_and_applies(warm_fit: Calibration) -> None:
    again = parse_calibration(warm_fit.to_json())
    assert again.accelerometer.thermal == warm_fit.accelerometer.thermal
    thermal = again.accelerometer.thermal
    assert thermal is not None and thermal.t_min_c is not None and thermal.t_max_c is not None
    raw = np.tile([[0.01, -0.02, 1.01]], (4, 1))
    temps = np.array([thermal.t_ref_c, thermal.t_ref_c + 1.0, thermal.t_max_c + 10.0, np.nan])
    out = again.accelerometer.apply(raw, temps)
    c1 = np.asarray(thermal.coeffs[0])
    M = np.asarray(again.accelerometer.matrix)
    b = np.asarray(again.accelerometer.bias)
    np.testing.assert_allclose(out[0], M @ (raw[0] - b))
    np.testing.assert_allclose(out[1], M @ (raw[1] - b - c1))
    # outside the span the bias holds at the span's end; no temperature: at t_ref_c
    np.testing.assert_allclose(out[2], M @ (raw[2] - b - c1 * (thermal.t_max_c - thermal.t_ref_c)))
    np.testing.assert_allclose(out[3], out[0])
    note = again.thermal_note(None)
    assert note is not None and "no temperature" in note and f"{thermal.t_ref_c:.1f} °C" in note
    assert again.thermal_note(np.full(3, 27.0)) is None


def test_the_contract_formula_without_a_span() -> None:
    thermal = ThermalModel(t_ref_c=20.0, coeffs=[[1.0, 0.0, 0.0], [0.0, 0.5, 0.0]])
    np.testing.assert_allclose(thermal.offset(np.array([22.0])), [[2.0, 2.0, 0.0]])
    with pytest.raises(ValueError):
        ThermalModel(t_ref_c=20.0, coeffs=[[1.0, 0.0, 0.0]] * 4)
    with pytest.raises(ValueError):
        ThermalModel(t_ref_c=3000.0, coeffs=[[1.0, 0.0, 0.0]])


def test_c_header_applies_the_polynomial(warm_fit: Calibration, tmp_path: Path) -> None:
    thermal = warm_fit.accelerometer.thermal
    assert thermal is not None and thermal.t_max_c is not None
    raw = np.array([[0.02, -0.5, 0.9, 1.0, -2.0, 3.0, 20.0, -5.0, 30.0]] * 3)
    temps = [thermal.t_ref_c - 1.0, thermal.t_ref_c + 1.5, thermal.t_max_c + 20.0]
    rows = ",\n".join("{" + ", ".join(f"{v}f" for v in r) + "}" for r in raw)
    out = compile_and_run_c(
        tmp_path,
        c_header(warm_fit),
        f"""
#include <stdio.h>
#include "imulab_calibration.h"
static const float RAW[3][9] = {{{rows}}};
static const float TEMP[3] = {{{", ".join(f"{t}f" for t in temps)}}};
int main(void) {{
  for (int k = 0; k < 3; ++k) {{
    float acc[3], gyro[3], mag[3];
    imulab_calibrate_at(RAW[k], RAW[k] + 3, RAW[k] + 6, TEMP[k], acc, gyro, mag);
    printf("%.7g %.7g %.7g %.7g %.7g %.7g %.7g %.7g %.7g\\n", acc[0], acc[1], acc[2],
           gyro[0], gyro[1], gyro[2], mag[0], mag[1], mag[2]);
  }}
  return 0;
}}
""",
    )
    from_c = np.array([[float(v) for v in line.split()] for line in out.splitlines()])
    acc, gyro, mag = warm_fit.apply(raw[:, :3], raw[:, 3:6], raw[:, 6:], np.array(temps))
    np.testing.assert_allclose(from_c, np.hstack([acc, gyro, mag]), rtol=1e-5, atol=1e-5)


def _px4(text: str) -> dict[str, float]:
    params = {}
    for line in text.splitlines():
        if line.startswith("#"):
            continue
        _, _, name, value, kind = line.split("\t")
        params[name] = float(value)
        assert kind in ("6", "9")
    return params


def test_px4_params_reproduce_the_offsets(warm_fit: Calibration) -> None:
    params = _px4(px4_thermal_params(warm_fit, accel_id=1310988, gyro_id=1310989))
    assert params["TC_A_ENABLE"] == 1 and params["TC_G_ENABLE"] == 1
    assert params["TC_A0_ID"] == 1310988 and params["TC_G0_ID"] == 1310989
    for letter, section, to_si in (
        ("A", warm_fit.accelerometer, STANDARD_G_MPS2),
        ("G", warm_fit.gyroscope, np.radians(1.0)),
    ):
        thermal = section.thermal
        assert thermal is not None
        for temp in (params[f"TC_{letter}0_TMIN"] - 5.0, thermal.t_ref_c + 0.7):
            # PX4: offset = Σ X_k dT^k with dT = clamp(T, TMIN, TMAX) − TREF
            t = min(max(temp, params[f"TC_{letter}0_TMIN"]), params[f"TC_{letter}0_TMAX"])
            dT = t - params[f"TC_{letter}0_TREF"]
            px4 = [
                sum(params[f"TC_{letter}0_X{k}_{axis}"] * dT**k for k in range(4))
                for axis in range(3)
            ]
            ours = thermal.offset(np.array([temp]))[0] * to_si
            np.testing.assert_allclose(px4, ours, rtol=1e-6, atol=1e-9)


def test_px4_export_of_a_calibration_without_temperature_is_refused(
    quick_sweep: tuple[SimRig, SweepData], tmp_path: Path
) -> None:
    cal = fit([quick_sweep[1]], "full")
    with pytest.raises(ExportError, match="no temperature model"):
        px4_thermal_params(cal)
    path = tmp_path / "cal.json"
    path.write_text(cal.to_json())
    out = tmp_path / "tc.params"
    assert main(["export", str(path), "--format", "px4-params", "--out", str(out)]) == 2
    assert not out.exists()


# --- bad temperature columns ---------------------------------------------------------------


def _with_temp(data: SweepData, temp: np.ndarray) -> SweepData:
    return replace(data, temp_c=temp)


def test_a_temp_column_with_gaps_is_refused_naming_the_row(
    warm_sweep: tuple[SimRig, SweepData, RigConfig],
) -> None:
    _, data, config = warm_sweep
    temp = data.temp_c.copy()
    temp[1000:1010] = np.nan
    with pytest.raises(FitError, match=r"temp is empty in 10 of .* data row 1001"):
        fit([_with_temp(data, temp)], "full", rig=config)
    # asked to ignore the temperature, the fit goes on without it
    cal = fit([_with_temp(data, temp)], "full", rig=with_order(config, 0))
    assert cal.thermal_sensors == []


def test_a_temp_column_that_jumps_or_is_not_celsius_is_refused(
    warm_sweep: tuple[SimRig, SweepData, RigConfig],
) -> None:
    _, data, config = warm_sweep
    temp = data.temp_c.copy()
    temp[2000:] += 15.0
    with pytest.raises(FitError, match=r"temp jumps .* data rows 2000 and 2001"):
        fit([_with_temp(data, temp)], "full", rig=config)
    with pytest.raises(FitError, match="outside a die's"):
        fit([_with_temp(data, data.temp_c * 333.87)], "full", rig=config)


def test_a_stuck_temp_column_is_said_and_ignored(
    warm_sweep: tuple[SimRig, SweepData, RigConfig],
) -> None:
    _, data, config = warm_sweep
    cal = fit([_with_temp(data, np.full(len(data), 27.0))], "full", rig=config)
    assert cal.thermal_sensors == []
    assert cal.report is not None
    assert any("stuck sensor" in n for n in cal.report.notes)


def test_the_cli_refuses_a_bad_temp_column_and_takes_thermal_order(
    warm_sweep: tuple[SimRig, SweepData, RigConfig], tmp_path: Path
) -> None:
    _, data, _ = warm_sweep
    temp = data.temp_c.copy()
    temp[500] = np.nan
    bad = tmp_path / "bad.csv"
    with bad.open("w") as f:
        write_rows(f, _with_temp(data, temp).rows())
    out = tmp_path / "cal.json"
    assert main(["fit", str(bad), "--out", str(out)]) == 2  # the seed rig's config: auto
    assert not out.exists()
    args = ["fit", str(bad), "--out", str(out), "--thermal-order", "0"]
    assert main(args) == 0
    assert parse_calibration(out.read_text()).thermal_sensors == []


# --- the warm-up plan, the stream, the sweep's status ------------------------------------------


def test_the_warmup_plan_cycles_with_single_joint_moves() -> None:
    plan = PRESETS["warmup"]
    poses = expand(plan)
    assert len(poses) == plan.poses_per_mount() * plan.mounts
    grid = plan.grid()
    assert len({(p.q1_deg, p.q2_deg) for p in poses}) == len(grid)
    for a, b in itertools.pairwise(poses):
        moved = (a.q1_deg != b.q1_deg) + (a.q2_deg != b.q2_deg)
        assert moved == 1, (a, b)  # every move turns one joint: the gyroscope's matrix
    with pytest.raises(ValueError, match="one cycle"):
        SweepPlan.model_validate({**PRESETS["static"].model_dump(), "cycles": 2})


def test_the_cli_warmup_takes_a_duration(tmp_path: Path) -> None:
    out = tmp_path / "warm.csv"
    args = ["sweep", "--plan", "warmup", "--duration", "90s", "--out", str(out), "--seed", "3"]
    assert main(args) == 0
    data = read_sweep_csv(out)
    assert 60.0 < data.t[-1] < 140.0  # about the 90 s asked
    assert len(np.unique(data.pose[data.pose >= 0])) > PRESETS["warmup"].q1.count * 6


def test_old_firmware_lines_without_temperature_are_read() -> None:
    payload = b"IMU,1000,1,2,3,4,5,6,7,8,9"
    line = decode(b"$" + payload + b"*%02X\r\n" % xor_checksum(payload))
    assert line.temp is None and line.mag_ak8963 == (7, 8, 9)
    again = decode(encode(CountsLine(5, (1, 2, 3), (4, 5, 6), (7, 8, 9), 1234)))
    assert again.temp == 1234


def test_the_sweep_status_says_the_temperature_span(
    warm_sweep: tuple[SimRig, SweepData, RigConfig],
) -> None:
    from imulab.data.documents import PoseDone

    _, data, _ = warm_sweep
    job = SweepJob(WARM_PLAN)
    rows = data.rows()
    for k, chunk in enumerate((rows[:40], rows[-40:])):
        job.observe(PoseDone(job.id, k, 0, (0.0, 0.0), (0.0, 0.0), k + 1, 2, chunk))
    detail = job.detail()
    assert detail.temp_span_c is not None
    assert detail.temp_span_c[0] < 25.5 and detail.temp_span_c[1] > 28.5
    assert detail.temp_c == pytest.approx(detail.temp_span_c[1])


def _moved_reference(cal: Calibration, shift_c: float) -> Calibration:
    """The same physical calibration written about another reference temperature."""

    def section(s: SensorCalibration) -> SensorCalibration:
        if s.thermal is None:
            return s
        t_ref = s.thermal.t_ref_c + shift_c
        c = np.asarray(s.thermal.coeffs)
        # re-expand Σ cₖ (T − T₀)^k about T₁ = T₀ + shift: linear and quadratic terms
        c1 = c[0] + (2 * c[1] * shift_c if len(c) > 1 else 0.0)
        coeffs = [c1.tolist(), *c[1:].tolist()]
        thermal = s.thermal.model_copy(update={"t_ref_c": t_ref, "coeffs": coeffs})
        return s.model_copy(
            update={"bias": s.bias_at(np.array(t_ref)).tolist(), "thermal": thermal}
        )

    return cal.model_copy(
        update={"accelerometer": section(cal.accelerometer), "gyroscope": section(cal.gyroscope)}
    )


def test_history_compares_biases_at_one_temperature(warm_fit: Calibration) -> None:
    from imulab.calibration.history import device_history

    first = warm_fit.model_copy(update={"device": "imu-7"})
    second = _moved_reference(first, 1.5)
    assert abs(second.accelerometer.bias[2] - first.accelerometer.bias[2]) > 1e-4  # as written
    rows = [
        {"id": "cal-1", "run_id": "r1", "created": 1.0, "method": "full"},
        {"id": "cal-2", "run_id": "r2", "created": 2.0, "method": "full"},
    ]
    history = device_history(zip(rows, [first, second], strict=True))
    group = history.devices[0]
    assert group.compared_at_c == pytest.approx(first.accelerometer.thermal.t_ref_c)  # type: ignore[union-attr]
    for axis in "xyz":
        assert abs(group.drift[f"acc_bias_{axis}"].change) < 1e-6
        assert abs(group.drift[f"gyro_bias_{axis}"].change) < 1e-6
    assert group.notes == []
    # a calibration without a model, fitted warmer, is said to be compared at its own temperature
    plain = second.model_copy(
        update={
            "accelerometer": second.accelerometer.model_copy(update={"thermal": None}),
            "gyroscope": second.gyroscope.model_copy(update={"thermal": None}),
        }
    )
    report = plain.report.model_copy(  # type: ignore[union-attr]
        update={"thermal": plain.report.thermal.model_copy(update={"t_ref_c": 31.0})}  # type: ignore[union-attr]
    )
    plain = plain.model_copy(update={"report": report})
    group = device_history(zip(rows, [first, plain], strict=True)).devices[0]
    assert "cal-2 was fitted at 31.0 °C without a temperature model" in group.notes[0]
