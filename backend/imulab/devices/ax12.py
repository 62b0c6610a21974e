"""AX-12A facts shared by its simulator, emulator and driver (e-manual, Protocol 1.0)."""

from __future__ import annotations

AX12_MODEL_NUMBER = 12
MAX_SPEED_RPM = 59.0  # no load, 12 V
RPM_PER_SPEED_UNIT = 0.111  # moving speed register; 0 means the maximum


def speed_unit_from_rpm(rpm: float) -> int:
    """Moving-speed register value (1–1023) closest to `rpm`."""
    return max(1, min(1023, round(rpm / RPM_PER_SPEED_UNIT)))


def rpm_from_speed_unit(speed_unit: int) -> float:
    """Slew speed in rpm for a moving-speed register value (0 = maximum)."""
    if speed_unit == 0:
        return MAX_SPEED_RPM
    return min(speed_unit * RPM_PER_SPEED_UNIT, MAX_SPEED_RPM)
