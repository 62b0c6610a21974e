"""MPU-9250 raw counts to physical units, with the datasheet's nominal sensitivities only.

Shared by every IMU back-end, so that simulated, emulated and real streams are converted
by the same code. The AK8963's axes differ from the accelerometer's (mag X = accel Y,
mag Y = accel X, mag Z = −accel Z); samples leave here in the accelerometer's axes.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from imulab.devices.interfaces import ImuSample

if TYPE_CHECKING:  # the command line imports this module at start: no numpy then
    import numpy as np
    from numpy.typing import NDArray

ACC_LSB_PER_G = 16384.0  # ±2 g
GYRO_LSB_PER_DPS = 131.0  # ±250 °/s
MAG_UT_PER_LSB = 0.15  # AK8963, 16-bit output
TEMP_LSB_PER_C = 333.87
TEMP_OFFSET_C = 21.0
INT16_MIN, INT16_MAX = -32768, 32767

Counts3 = tuple[int, int, int]


def clip_int16(value: float) -> int:
    """Round to the nearest count and saturate as the 16-bit registers do."""
    return max(INT16_MIN, min(INT16_MAX, round(value)))


def ak8963_from_accel_axes(v: tuple[float, float, float]) -> tuple[float, float, float]:
    """A vector in the accelerometer's axes expressed in the AK8963's axes."""
    return (v[1], v[0], -v[2])


def accel_axes_from_ak8963(v: tuple[float, float, float]) -> tuple[float, float, float]:
    """A vector in the AK8963's axes expressed in the accelerometer's axes."""
    return (v[1], v[0], -v[2])


def sample_from_counts(
    t_s: float, acc: Counts3, gyro: Counts3, mag_ak8963: Counts3, temp: int | None
) -> ImuSample:
    """Convert one line's counts into an ImuSample (mag remapped to accel axes)."""
    mag_chip = (
        mag_ak8963[0] * MAG_UT_PER_LSB,
        mag_ak8963[1] * MAG_UT_PER_LSB,
        mag_ak8963[2] * MAG_UT_PER_LSB,
    )
    return ImuSample(
        t_s=t_s,
        acc_g=(acc[0] / ACC_LSB_PER_G, acc[1] / ACC_LSB_PER_G, acc[2] / ACC_LSB_PER_G),
        gyro_dps=(
            gyro[0] / GYRO_LSB_PER_DPS,
            gyro[1] / GYRO_LSB_PER_DPS,
            gyro[2] / GYRO_LSB_PER_DPS,
        ),
        mag_uT=accel_axes_from_ak8963(mag_chip),
        temp_c=float("nan") if temp is None else temp / TEMP_LSB_PER_C + TEMP_OFFSET_C,
    )


def samples_from_counts(
    t_us: NDArray[np.int64],
    acc: NDArray[np.int64],
    gyro: NDArray[np.int64],
    mag_ak8963: NDArray[np.int64],
    temp: NDArray[np.int64],
) -> list[ImuSample]:
    """`sample_from_counts` for many lines at once, (n,) and (n, 3) counts: the same
    arithmetic in numpy, so the same samples to the last bit."""
    import numpy as np

    mag_chip = mag_ak8963 * MAG_UT_PER_LSB
    mag = np.stack([mag_chip[:, 1], mag_chip[:, 0], -mag_chip[:, 2]], axis=1)
    return [
        ImuSample(t, (a[0], a[1], a[2]), (g[0], g[1], g[2]), (m[0], m[1], m[2]), c)
        for t, a, g, m, c in zip(
            (t_us / 1e6).tolist(),
            (acc / ACC_LSB_PER_G).tolist(),
            (gyro / GYRO_LSB_PER_DPS).tolist(),
            mag.tolist(),
            (temp / TEMP_LSB_PER_C + TEMP_OFFSET_C).tolist(),
            strict=True,
        )
    ]
