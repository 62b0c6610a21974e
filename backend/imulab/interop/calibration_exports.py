"""A calibration as a C header for firmware, and as imucal's JSON.

The header holds the contract's arrays as `static const float` and an inline function that
applies them (the same equations as the JSON contract), for a Teensy/Arduino sketch.
imucal's FerrarisCalibrationInfo stores the sensor model raw = K R x + b, so its K R is
the inverse of our matrix, and its accelerometer works in m/s².
"""

from __future__ import annotations

import json
import re
from typing import Any

import numpy as np

from imulab import __version__
from imulab.calibration.contract import Calibration

G_MPS2 = 9.81  # imucal's expected gravity


def c_array(name: str, values: Any) -> str:
    array = np.asarray(values, dtype=float)
    shape = "".join(f"[{n}]" for n in array.shape)

    def body(a: np.ndarray) -> str:
        if a.ndim == 1:
            return "{" + ", ".join(f"{v:.9e}f" for v in a) + "}"
        return "{" + ", ".join(body(row) for row in a) + "}"

    return f"static const float {name}{shape} = {body(array)};"


def c_header(cal: Calibration, guard: str = "IMULAB_CALIBRATION_H") -> str:
    """C header text; raw inputs in the sweep CSV's units (g, deg/s, µT in accel axes)."""
    g_sens = cal.gyroscope.g_sensitivity or np.zeros((3, 3)).tolist()
    extra = cal.model_dump()
    stamp = re.sub(r"[^\w .:+-]", "", f"{extra.get('method', '?')} {extra.get('created', '')}")
    lines = [
        f"/* imulab calibration ({stamp}), written by imulab {__version__}.",
        " * acc  = A (raw_acc − a_bias)                       [g]",
        " * gyro = G (raw_gyro − g_bias) − G_SENS · acc       [deg/s]",
        " * mag  = M (raw_mag − m_bias)                       [uT]",
        " * Raw inputs in the units the imulab stream uses; magnetometer in accel axes. */",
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
