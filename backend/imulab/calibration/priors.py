"""Datasheet priors (MPU-9250, PS-MPU-9250A-01) for what a sweep may leave undetermined.

A datasheet bound is read as a uniform spread, so its 1σ is bound / √3. Parameters a sweep
determines move far from these; those it cannot determine stay at the prior, with the
prior's uncertainty, and the report says so.
"""

from __future__ import annotations

import numpy as np

SQRT3 = np.sqrt(3.0)
ACC_BIAS_SIGMA_G = np.array([0.060, 0.060, 0.080]) / SQRT3
ACC_SCALE_SIGMA = 0.03 / SQRT3
ACC_CROSS_SIGMA = 0.02  # an upper-triangular entry mixes two ±2 % cross-axis terms
GYRO_BIAS_SIGMA_DPS = 5.0 / SQRT3
GYRO_SCALE_SIGMA = 0.03 / SQRT3
GYRO_CROSS_SIGMA = 0.02 / SQRT3
GYRO_G_SENSITIVITY_SIGMA = 0.1 / SQRT3  # deg/s per g; typical MEMS figure
# The magnetometer's hard and soft iron depend on the board, not the chip: weak priors.
MAG_BIAS_SIGMA_UT = 100.0
MAG_MATRIX_SIGMA = 0.5
FIELD_SIGMA_UT = 100.0

# Per-sample noise the planner assumes (datasheet densities over a 41 Hz bandwidth; the
# AK8963's noise is not in its datasheet: ~4 LSB).
DATASHEET_ACC_NOISE_G = 300e-6 * np.sqrt(41.0)
DATASHEET_GYRO_NOISE_DPS = 0.01 * np.sqrt(41.0)
DATASHEET_MAG_NOISE_UT = 0.6

AXES = "xyz"


def matrix_names(sensor: str) -> list[str]:
    """Names of a 3×3 matrix's entries, row-major: 'acc M[x,y]'."""
    return [f"{sensor} M[{AXES[i]},{AXES[j]}]" for i in range(3) for j in range(3)]


def vector_names(label: str) -> list[str]:
    return [f"{label} {a}" for a in AXES]
