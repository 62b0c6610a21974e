"""A calibration as a C header for firmware, as imucal's JSON, and as PX4's thermal
calibration parameters.

The header holds the contract's arrays as `static const float` and inline functions that
apply them (the same equations as the JSON contract, the biases' temperature polynomial
included), for a Teensy/Arduino sketch.
imucal's FerrarisCalibrationInfo stores the sensor model raw = K R x + b, so its K R is
the inverse of our matrix, and its accelerometer works in m/s².
"""

from __future__ import annotations

import json
import re
from typing import Any

import numpy as np

from imulab import __version__
from imulab.calibration.contract import (
    Calibration,
    CalibrationError,
    SensorCalibration,
    ThermalModel,
)

G_MPS2 = 9.81  # imucal's expected gravity
STANDARD_G_MPS2 = 9.80665  # PX4's CONSTANTS_ONE_G


def c_array(name: str, values: Any) -> str:
    array = np.asarray(values, dtype=float)
    shape = "".join(f"[{n}]" for n in array.shape)

    def body(a: np.ndarray) -> str:
        if a.ndim == 1:
            return "{" + ", ".join(f"{v:.9e}f" for v in a) + "}"
        return "{" + ", ".join(body(row) for row in a) + "}"

    return f"static const float {name}{shape} = {body(array)};"


def _c_thermal(prefix: str, thermal: ThermalModel | None) -> list[str]:
    """The polynomial's arrays and the bias-at-temperature function of one sensor."""
    name = prefix.lower()
    head = [
        f"/* {prefix}: bias(T) = bias + sum_k c[k-1] (T - T_REF)^k, T clamped to [T_MIN, T_MAX]",
        " * (degrees C, the die's TEMP_OUT). */",
        f"static inline void imulab_{name}_bias_at(float temp_c, float out[3]) {{",
    ]
    if thermal is None:
        return [
            *head,
            "  (void)temp_c; /* no temperature model: the bias is a constant */",
            f"  for (int i = 0; i < 3; ++i) out[i] = IMULAB_{prefix}_BIAS[i];",
            "}",
        ]
    lo = thermal.t_min_c if thermal.t_min_c is not None else -1e30
    hi = thermal.t_max_c if thermal.t_max_c is not None else 1e30
    return [
        c_array(f"IMULAB_{prefix}_THERMAL", thermal.coeffs),
        f"static const float IMULAB_{prefix}_T_REF = {thermal.t_ref_c:.9e}f;",
        f"static const float IMULAB_{prefix}_T_MIN = {lo:.9e}f;",
        f"static const float IMULAB_{prefix}_T_MAX = {hi:.9e}f;",
        *head,
        f"  if (temp_c < IMULAB_{prefix}_T_MIN) temp_c = IMULAB_{prefix}_T_MIN;",
        f"  if (temp_c > IMULAB_{prefix}_T_MAX) temp_c = IMULAB_{prefix}_T_MAX;",
        f"  const float d = temp_c - IMULAB_{prefix}_T_REF;",
        "  for (int i = 0; i < 3; ++i) {",
        f"    float power = 1.0f, b = IMULAB_{prefix}_BIAS[i];",
        f"    for (int k = 0; k < {thermal.order}; ++k) {{",
        "      power *= d;",
        f"      b += IMULAB_{prefix}_THERMAL[k][i] * power;",
        "    }",
        "    out[i] = b;",
        "  }",
        "}",
    ]


def c_header(cal: Calibration, guard: str = "IMULAB_CALIBRATION_H") -> str:
    """C header text; raw inputs in the sweep CSV's units (g, deg/s, µT in accel axes) and
    the die's temperature in °C."""
    g_sens = cal.gyroscope.g_sensitivity or np.zeros((3, 3)).tolist()
    extra = cal.model_dump()
    stamp = re.sub(r"[^\w .:+-]", "", f"{extra.get('method', '?')} {extra.get('created', '')}")
    lines = [
        f"/* imulab calibration ({stamp}), written by imulab {__version__}.",
        " * acc  = A (raw_acc − a_bias)                       [g]",
        " * gyro = G (raw_gyro − g_bias) − G_SENS · acc       [deg/s]",
        " * mag  = M (raw_mag − m_bias)                       [uT]",
        " * Raw inputs in the units the imulab stream uses; magnetometer in accel axes.",
        " * imulab_calibrate_at() takes the die's temperature (the biases' polynomials);",
        " * imulab_calibrate() holds the biases at the calibration's reference temperature. */",
        f"#ifndef {guard}",
        f"#define {guard}",
        "",
        c_array("IMULAB_ACC_BIAS", cal.accelerometer.bias),
        c_array("IMULAB_ACC_MATRIX", cal.accelerometer.matrix),
        c_array("IMULAB_GYRO_BIAS", cal.gyroscope.bias),
        c_array("IMULAB_GYRO_MATRIX", cal.gyroscope.matrix),
        c_array("IMULAB_GYRO_G_SENSITIVITY", g_sens),
        c_array("IMULAB_MAG_BIAS", cal.magnetometer.bias),
        c_array("IMULAB_MAG_MATRIX", cal.magnetometer.matrix),
        "",
        *_c_thermal("ACC", cal.accelerometer.thermal),
        *_c_thermal("GYRO", cal.gyroscope.thermal),
        *_c_thermal("MAG", cal.magnetometer.thermal),
        "",
        "static inline void imulab_affine(const float m[3][3], const float b[3],",
        "                                 const float raw[3], float out[3]) {",
        "  for (int i = 0; i < 3; ++i) {",
        "    out[i] = 0.0f;",
        "    for (int j = 0; j < 3; ++j) out[i] += m[i][j] * (raw[j] - b[j]);",
        "  }",
        "}",
        "",
        "/* Calibrate one sample in place of the raw arrays' values. */",
        "static inline void imulab_calibrate(const float raw_acc[3], const float raw_gyro[3],",
        "                                    const float raw_mag[3], float acc[3],",
        "                                    float gyro[3], float mag[3]) {",
        "  imulab_affine(IMULAB_ACC_MATRIX, IMULAB_ACC_BIAS, raw_acc, acc);",
        "  imulab_affine(IMULAB_GYRO_MATRIX, IMULAB_GYRO_BIAS, raw_gyro, gyro);",
        "  for (int i = 0; i < 3; ++i)",
        "    for (int j = 0; j < 3; ++j) gyro[i] -= IMULAB_GYRO_G_SENSITIVITY[i][j] * acc[j];",
        "  imulab_affine(IMULAB_MAG_MATRIX, IMULAB_MAG_BIAS, raw_mag, mag);",
        "}",
        "",
        "/* The same at the die's temperature temp_c (degrees C). */",
        "static inline void imulab_calibrate_at(const float raw_acc[3], const float raw_gyro[3],",
        "                                       const float raw_mag[3], float temp_c,",
        "                                       float acc[3], float gyro[3], float mag[3]) {",
        "  float acc_bias[3], gyro_bias[3], mag_bias[3];",
        "  imulab_acc_bias_at(temp_c, acc_bias);",
        "  imulab_gyro_bias_at(temp_c, gyro_bias);",
        "  imulab_mag_bias_at(temp_c, mag_bias);",
        "  imulab_affine(IMULAB_ACC_MATRIX, acc_bias, raw_acc, acc);",
        "  imulab_affine(IMULAB_GYRO_MATRIX, gyro_bias, raw_gyro, gyro);",
        "  for (int i = 0; i < 3; ++i)",
        "    for (int j = 0; j < 3; ++j) gyro[i] -= IMULAB_GYRO_G_SENSITIVITY[i][j] * acc[j];",
        "  imulab_affine(IMULAB_MAG_MATRIX, mag_bias, raw_mag, mag);",
        "}",
        "",
        f"#endif /* {guard} */",
        "",
    ]
    return "\n".join(lines)


def imucal_json(cal: Calibration) -> str:
    """imucal's FerrarisCalibrationInfo JSON (accelerometer in m/s², gyroscope in deg/s).

    imucal factors K R into a diagonal scale K and a rotation-like R; any factorisation
    reproduces the same calibration, so K is the diagonal of (our matrix)⁻¹ and R the rest.
    """

    def split(matrix: Any) -> tuple[np.ndarray, np.ndarray]:
        KR = np.linalg.inv(np.asarray(matrix, dtype=float))
        K = np.diag(np.diag(KR))
        return K, np.linalg.solve(K, KR)

    K_a, R_a = split(cal.accelerometer.matrix)
    K_g, R_g = split(cal.gyroscope.matrix)
    g_sens = np.asarray(cal.gyroscope.g_sensitivity or np.zeros((3, 3)))
    info = {
        "cal_type": "Ferraris",
        "_format_version": "2.0.0",
        "acc_unit": "m/s^2",
        "gyr_unit": "deg/s",
        "from_acc_unit": "m/s^2",
        "from_gyr_unit": "deg/s",
        "comment": "written by imulab; accelerometer bias converted from g with g = 9.81",
        "K_a": K_a.tolist(),
        "R_a": R_a.tolist(),
        "b_a": (np.asarray(cal.accelerometer.bias) * G_MPS2).tolist(),
        "K_g": K_g.tolist(),
        "R_g": R_g.tolist(),
        "K_ga": (np.linalg.inv(np.asarray(cal.gyroscope.matrix)) @ g_sens / G_MPS2).tolist(),
        "b_g": list(cal.gyroscope.bias),
    }
    return json.dumps(info, indent=2) + "\n"


class ExportError(CalibrationError):
    """A calibration the asked format cannot carry; the message says what is missing."""


def px4_thermal_params(cal: Calibration, accel_id: int = 0, gyro_id: int = 0) -> str:
    """PX4's thermal compensation (TC_A0_*, TC_G0_*) as a QGroundControl parameter file.

    PX4 subtracts offset(T) = X0 + X1 dT + X2 dT² + X3 dT³, dT = clamp(T, TMIN, TMAX) − TREF,
    from the raw reading (m/s², rad/s) before its own calibration's offsets and scales; the
    polynomial here has no constant term (X0 = 0): the bias at TREF belongs to CAL_*OFF.
    A sensor without a temperature model is written disabled.
    """
    sections: list[tuple[str, str, SensorCalibration, float, int]] = [
        ("A", "accelerometer", cal.accelerometer, STANDARD_G_MPS2, accel_id),
        ("G", "gyroscope", cal.gyroscope, float(np.radians(1.0)), gyro_id),
    ]
    if all(section.thermal is None for _, _, section, _, _ in sections):
        raise ExportError(
            "the calibration has no temperature model (no `thermal` section): fit a sweep "
            "that spans temperature (the warmup plan) to export PX4's TC_* parameters"
        )
    lines = [
        "# PX4 thermal compensation written by imulab "
        f"{__version__} ({cal.method or '?'} {cal.created or ''})",
        "# Set TC_A0_ID / TC_G0_ID to the sensors' device ids (CAL_ACC0_ID, CAL_GYRO0_ID) if",
        "# they are 0 here: PX4 applies a table only to the sensor whose id it names.",
        "#",
        "# Vehicle-Id\tComponent-Id\tName\tValue\tType",
    ]

    def param(name: str, value: float | int) -> str:
        kind = 6 if isinstance(value, int) else 9  # MAV_PARAM_TYPE_INT32, _REAL32
        shown = str(value) if isinstance(value, int) else f"{value:.9g}"
        return f"1\t1\t{name}\t{shown}\t{kind}"

    for letter, _, section, to_si, device_id in sections:
        thermal = section.thermal
        enabled = thermal is not None
        lines.append(param(f"TC_{letter}_ENABLE", 1 if enabled else 0))
        if thermal is None:
            continue
        coeffs = np.zeros((3, 3))
        coeffs[: thermal.order] = np.asarray(thermal.coeffs) * to_si
        lines += [
            param(f"TC_{letter}0_ID", device_id),
            param(f"TC_{letter}0_TREF", thermal.t_ref_c),
            param(f"TC_{letter}0_TMIN", thermal.t_min_c if thermal.t_min_c is not None else -40.0),
            param(f"TC_{letter}0_TMAX", thermal.t_max_c if thermal.t_max_c is not None else 85.0),
        ]
        for k in range(4):
            for axis in range(3):
                value = 0.0 if k == 0 else float(coeffs[k - 1, axis])
                lines.append(param(f"TC_{letter}0_X{k}_{axis}", value))
    return "\n".join(lines) + "\n"
