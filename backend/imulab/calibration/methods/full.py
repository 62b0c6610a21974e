"""The `full` method: rig-referenced accelerometer + magnetometer, and the gyroscope,
with a standard deviation for every parameter, observability words and quality gates."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from imulab.calibration import priors
from imulab.calibration.acc_mag_fit import (
    TRIU,
    AccMagSolution,
    fit_acc_mag,
)
from imulab.calibration.contract import (
    NO_GYROSCOPE_NOTE,
    Calibration,
    FitReport,
    GyroCalibration,
    NoiseModel,
    SensorCalibration,
    ThermalPoints,
    ThermalReport,
    uncalibrated_gyroscope,
)
from imulab.calibration.gyro_fit import GyroSolution, fit_gyro
from imulab.calibration.gyro_gate import gyro_moves
from imulab.calibration.observability import (
    MAG_ADVICE,
    describe,
    remount_advice,
    sensor_observability,
)
from imulab.calibration.poses import PoseStats
from imulab.calibration.quality import gates, residual_figures
from imulab.calibration.rig_faults import MAIN_NFEV, diagnose
from imulab.calibration.rig_report import (
    DRIFT_SIGMAS,
    drift,
    forgetting_sigma,
    prior_conflict,
    rig_calibration,
    rig_words,
)
from imulab.calibration.thermal import (
    SIGNIFICANT,
    ThermalDesign,
    binned,
    check_temperature,
    plan_thermal,
)
from imulab.data.sweep_csv import SweepData
from imulab.rig.calibration import RigCalibration
from imulab.rig.config import RigConfig

Arr = NDArray[np.float64]


def _axial_field_note(sol: AccMagSolution, rig: RigConfig, prior: RigCalibration | None) -> str:
    """One mount: servo 2's field along its axis is hard iron to the data."""
    source = (
        "its value in the rig's last calibration"
        if prior is not None and "rig servo 2 field z" not in prior.undetermined
        else "0: the rig has no two-mount calibration yet"
    )
    return (
        f"magnetometer: with one mount, servo 2's field along its own axis is not told apart "
        f"from hard iron; the fit holds it at {sol.rig.axial_uT:.1f} µT ({source}), and the "
        f"bias takes any difference. {remount_advice(rig, sol.rig.mount_ids)}"
    )


POSES_NOISIER = 1.3  # the poses scatter this much more than the IMU at rest: say so


def _measured_noise(
    model: NoiseModel, data: SweepData, acc_scatter: float, mag_scatter: float
) -> tuple[float, float, list[str]]:
    """The per-sample σ (g, µT) a measured noise model gives at this sweep's line rate, and
    the notes that say so and compare it with the poses' own scatter."""
    rate = 1.0 / float(np.median(np.diff(data.t)))
    acc = model.per_sample_sigma("accelerometer", rate) or acc_scatter
    mag = model.per_sample_sigma("magnetometer", rate) or mag_scatter
    notes = [
        f"weights from the measured noise model ({model.source or 'a static capture'}): "
        f"{acc * 1000:.2f} mg and {mag:.3f} µT per sample at {rate:.1f} Hz; the sweep's poses "
        f"scatter by {acc_scatter * 1000:.2f} mg and {mag_scatter:.3f} µT"
    ]
    if acc_scatter > POSES_NOISIER * acc or mag_scatter > POSES_NOISIER * mag:
        notes.append(
            "the sweep's poses are noisier than the IMU at rest: the arm may still ring when "
            "the samples start (raise settle_s) or the table vibrates"
        )
    return acc, mag, notes


def _top_order_insignificant(sol: AccMagSolution) -> bool:
    """The accelerometer's highest temperature order is not seen (every axis within
    SIGNIFICANT σ of 0)."""
    if sol.thermal is None or sol.thermal.order <= 1:
        return False
    top = slice(sol.layout.acc_thermal.stop - 3, sol.layout.acc_thermal.stop)
    return bool(np.max(np.abs(sol.params[top] / sol.std()[top])) < SIGNIFICANT)


def _thermal_report(
    sol: AccMagSolution, gyro: GyroSolution | None, stats: PoseStats, acc_cal: Arr
) -> ThermalReport | None:
    """The span, the orders, and each bias's apparent value per temperature bin (what the
    Results page plots against the fitted curve); acc_cal: the poses' calibrated
    accelerometer (g), as the fit computed it."""
    design = sol.thermal or (gyro.thermal if gyro is not None else None)
    if design is None:
        temps = stats.temp_c
        if not np.isfinite(temps).all():
            return None
        lo, hi = float(temps.min()), float(temps.max())
        # the die held its temperature: the biases are the span's
        return ThermalReport(
            t_ref_c=round((lo + hi) / 2, 2), span_c=[lo, hi], determined=False, modelled=False
        )
    # each pose's accelerometer reading less what gravity explains: its bias at that temperature
    acc_apparent = stats.acc_g - np.linalg.solve(sol.acc_matrix, sol.up_imu.T).T
    out = ThermalReport(
        t_ref_c=design.t_ref_c,
        span_c=[design.t_min_c, design.t_max_c],
        determined=design.determined,
        modelled=True,
    )

    def points(thermal: ThermalDesign | None, apparent: Arr) -> ThermalPoints:
        t, v = binned(stats.temp_c, apparent)
        order = thermal.order if thermal is not None else 0
        return ThermalPoints(order=order, temp_c=t.tolist(), bias=v.tolist())

    out.accelerometer = points(sol.thermal, acc_apparent)
    if gyro is not None:
        K = np.linalg.solve(gyro.matrix, gyro.g_sensitivity)
        out.gyroscope = points(gyro.thermal, stats.gyro_dps - acc_cal @ K.T)
    return out


def _thermal_words(sol: AccMagSolution, gyro: GyroSolution | None) -> str | None:
    design = sol.thermal
    if design is None:
        return None
    parts = [
        f"accelerometer order {design.order} "
        f"(c1 = {', '.join(f'{c * 1000:+.2f}' for c in sol.acc_thermal[0])} mg/°C)"
    ]
    if gyro is not None and gyro.thermal is not None and gyro.thermal_coeffs is not None:
        parts.append(
            f"gyroscope order {gyro.thermal.order} "
            f"(c1 = {', '.join(f'{c:+.4f}' for c in gyro.thermal_coeffs[0])} °/s/°C)"
        )
    return (
        f"temperature: the poses span {design.t_min_c:.1f}–{design.t_max_c:.1f} °C; the biases "
        f"are polynomials in the die's temperature about {design.t_ref_c:.1f} °C: "
        + "; ".join(parts)
        + " (each coefficient's σ in the calibration's `thermal`); the magnetometer's bias is "
        "taken as constant"
    )


def _or(value: float, fallback: float) -> float:
    return value if np.isfinite(value) and value > 0 else fallback


def fit_full(
    data: SweepData,
    stats: PoseStats,
    rig: RigConfig,
    rig_prior: RigCalibration | None = None,
    noise_model: NoiseModel | None = None,
) -> tuple[Calibration, FitReport]:
    """`rig_prior`: the rig's last calibration, its parameters' prior (else the config's);
    `noise_model`: the IMU's measured noise, the readings' weights (else the sweep's own
    within-pose scatter)."""
    acc_noise = _or(stats.acc_noise_g, priors.DATASHEET_ACC_NOISE_G)
    mag_noise = _or(stats.mag_noise_uT, priors.DATASHEET_MAG_NOISE_UT)
    noise_notes: list[str] = []
    if noise_model is not None:
        acc_noise, mag_noise, noise_notes = _measured_noise(noise_model, data, acc_noise, mag_noise)
    previous = rig_prior
    asked = rig.fit.thermal_order
    temp_notes = check_temperature(data) if asked != 0 else []
    thermal, thermal_notes = (None, []) if temp_notes else plan_thermal(stats, asked)
    sol = fit_acc_mag(
        stats, rig, acc_noise, mag_noise, rig_prior, max_nfev=MAIN_NFEV, thermal=thermal
    )
    if rig_prior is not None and prior_conflict(sol) > DRIFT_SIGMAS:
        # the rig moved since its last calibration (a loosened bracket): that prior is
        # stale, and would drag this fit towards the rig that was
        rig_prior = forgetting_sigma(rig_prior)
        sol = fit_acc_mag(
            stats, rig, acc_noise, mag_noise, rig_prior, max_nfev=MAIN_NFEV, thermal=thermal
        )
    while asked == "auto" and sol.thermal is not None and _top_order_insignificant(sol):
        sol = fit_acc_mag(
            stats,
            rig,
            acc_noise,
            mag_noise,
            rig_prior,
            max_nfev=MAIN_NFEV,
            thermal=sol.thermal.lower(),
        )
    rig_notes = diagnose(sol, stats, rig, acc_noise, mag_noise)
    std = sol.std()
    acc_cal = (stats.acc_g - sol.acc_bias_at(stats.temp_c)) @ sol.acc_matrix.T
    # the gates judge the Earth's field: servo 2's (which turns with link 1) is the rig's
    mag_cal = (stats.mag_uT - sol.mag_bias) @ sol.mag_matrix.T - sol.servo_field_imu
    R_wi = sol.R_base_imu
    up_expected = sol.up_imu
    field_expected = np.einsum("kji,j->ki", R_wi, sol.field_base)
    acc_cal_rows = (data.acc_g - sol.acc_bias_at(data.temp_c)) @ sol.acc_matrix.T
    poses_of = {int(p): R_wi[i] for i, p in enumerate(stats.pose)}
    gyro = (
        fit_gyro(
            data,
            stats,
            acc_cal,
            acc_cal_rows,
            poses_of,
            rig.fit.joint_noise_deg,
            thermal,
            lower_unseen_orders=asked == "auto",
        )
        if data.has_gyroscope
        else None
    )

    field = float(np.linalg.norm(sol.field_base))
    figures = residual_figures(acc_cal, mag_cal, field, up_expected, field_expected)
    static = data.pose >= 0
    per_sample = np.linalg.norm(acc_cal_rows[static], axis=1)
    figures["acc_norm_residual_mg_rms_per_sample"] = float(
        1000 * np.sqrt(np.mean((per_sample - 1.0) ** 2))
    )
    if gyro is not None and gyro.move_residual_deg is not None:
        figures["gyro_move_residual_deg_rms"] = gyro.move_residual_deg

    names = sol.names
    rig_cal = rig_calibration(sol, rig.name)
    if rig_cal is not None and previous is not None:
        rig_cal.drift = drift(previous, rig_cal)
    observability = {
        "accelerometer": sensor_observability(names, sol.fisher_data, sol.prior_sigma, std, "acc "),
        "magnetometer": sensor_observability(names, sol.fisher_data, sol.prior_sigma, std, "mag "),
    }

    notes = [
        n
        for n in (
            describe(
                "accelerometer",
                observability["accelerometer"],
                remount_advice(rig, sol.rig.mount_ids),
            ),
            describe("magnetometer", observability["magnetometer"], MAG_ADVICE),
        )
        if n is not None
    ] + (gyro.notes if gyro is not None else [NO_GYROSCOPE_NOTE])
    if rig_cal is not None:
        observability["rig"] = sensor_observability(
            names, sol.fisher_data, sol.prior_sigma, std, "rig "
        )
        notable = rig_words(rig_cal, notable_only=True)
        if notable:
            notes.append(
                "The rig is not its nominal chain (the fit accounts for it, and the rig's "
                "calibration records it): " + "; ".join(notable) + "."
            )
        if not sol.rig.axial_fitted:
            notes.append(_axial_field_note(sol, rig, rig_prior))
        notes += rig_cal.drift
    words = _thermal_words(sol, gyro)
    notes += rig_notes + noise_notes + temp_notes + thermal_notes + ([words] if words else [])

    lay = sol.layout
    acc_matrix_std = np.zeros((3, 3))
    acc_matrix_std[TRIU] = std[lay.acc_T]
    mounts = []
    for j, m in enumerate(sol.rig.mount_ids):
        sl = lay.mount(j)
        mounts.append(
            {
                "mount": int(m),
                "name": rig.mounts[m].name,
                "R_tool_imu": sol.R_tool_imu[j].tolist(),
                "rotation_from_nominal_deg": np.degrees(sol.params[sl]).tolist(),
                "rotation_std_deg": np.degrees(std[sl]).tolist(),
            }
        )
    field_level = sol.field_level
    dip = float(np.degrees(np.arcsin(-field_level[2] / field)))
    field_std = np.sqrt(
        np.diag(sol.R_level_base @ np.diag(std[lay.field] ** 2) @ sol.R_level_base.T)
    )
    cal = Calibration(
        accelerometer=SensorCalibration(
            unit="g",
            bias=sol.acc_bias.tolist(),
            matrix=sol.acc_matrix.tolist(),
            bias_std=std[lay.acc_bias].tolist(),
            matrix_std=acc_matrix_std.tolist(),
            thermal=sol.thermal.model(
                sol.acc_thermal, std[lay.acc_thermal].reshape(sol.thermal.order, 3)
            )
            if sol.thermal is not None
            else None,
        ),
        gyroscope=GyroCalibration(
            unit="deg/s",
            bias=gyro.bias.tolist(),
            matrix=gyro.matrix.tolist(),
            g_sensitivity=gyro.g_sensitivity.tolist(),
            bias_std=gyro.bias_std.tolist(),
            matrix_std=gyro.matrix_std.tolist(),
            g_sensitivity_std=gyro.g_sensitivity_std.tolist(),
            thermal=gyro.thermal.model(gyro.thermal_coeffs, gyro.thermal_std)
            if gyro.thermal is not None
            and gyro.thermal_coeffs is not None
            and gyro.thermal_std is not None
            else None,
        )
        if gyro is not None
        else uncalibrated_gyroscope(),
        magnetometer=SensorCalibration(
            unit="uT",
            bias=sol.mag_bias.tolist(),
            matrix=sol.mag_matrix.tolist(),
            bias_std=std[lay.mag_bias].tolist(),
            matrix_std=std[lay.mag_M].reshape(3, 3).tolist(),
        ),
        frame=(
            "the accelerometer's axes: x along its x axis, y in its xy plane "
            "(upper-triangular accelerometer matrix); gyroscope and magnetometer "
            "expressed in the same frame"
        ),
        mounts=mounts,
        earth_field={
            "world_uT": field_level.tolist(),
            "world_std_uT": field_std.tolist(),
            "magnitude_uT": field,
            "dip_deg": dip,
        },
        noise={
            "acc_g": acc_noise,
            "mag_uT": mag_noise,
            "gyro_dps": stats.gyro_noise_dps,
            "joint_deg": rig.fit.joint_noise_deg,
        },
    )
    report = FitReport.model_validate(
        {
            "poses": len(stats),
            "mounts": len(sol.rig.mount_ids),
            "gyro_moves_used": gyro.moves_used if gyro is not None else 0,
            "chi2_per_dof": sol.chi2_per_dof,
            "residuals": figures,
            "quality": gates(
                figures,
                rig.gates,
                gyro_moves(data, cal, rig.fit.joint_noise_deg, rig, poses_of)
                if gyro is not None
                else None,
            ),
            "observability": observability,
            "notes": notes,
            # the figures the page and the CLI show for every method
            "accelerometer_norm_residual_mg_rms": figures["acc_norm_residual_mg_rms"],
            "magnetometer_norm_residual_uT_rms": figures["mag_fit_error_percent"] * field / 100,
            "field_magnitude_uT": field,
            "rig": rig_cal,
            "thermal": _thermal_report(sol, gyro, stats, acc_cal),
        }
    )
    return cal, report
