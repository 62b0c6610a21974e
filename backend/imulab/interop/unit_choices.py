"""The units an import can be told, and imu_tk's nominal count conversion: plain values the
command line shows in its help without importing the readers (numpy, scipy)."""

from __future__ import annotations

from dataclasses import dataclass

UNIT_CHOICES = ("auto", "counts", "g,deg/s", "g,rad/s", "m/s2,deg/s", "m/s2,rad/s")


@dataclass(frozen=True)
class CountsToUnits:
    """Nominal conversion of unsigned 16-bit counts."""

    zero_counts: float = 32768.0
    acc_counts_per_g: float = 4096.0  # an Xsens MTx: ±5 g over the ADC's 16 bits ≈ 4100
    gyro_counts_per_dps: float = 109.2  # ±300 °/s over 16 bits
