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


# Control table (Protocol 1.0): address → (name, size in bytes).
ADDR_MODEL_NUMBER = 0
ADDR_ID = 3
ADDR_BAUD_RATE = 4
ADDR_TORQUE_ENABLE = 24
ADDR_GOAL_POSITION = 30
ADDR_MOVING_SPEED = 32
ADDR_PRESENT_POSITION = 36
ADDR_PRESENT_SPEED = 38
ADDR_PRESENT_LOAD = 40
ADDR_PRESENT_VOLTAGE = 42
ADDR_PRESENT_TEMPERATURE = 43
ADDR_MOVING = 46
CONTROL_TABLE_SIZE = 50

# Status packet error bits, in an operator's words.
ERROR_BITS = {
    0x01: "input voltage out of range",
    0x02: "goal outside the angle limits",
    0x04: "overheating",
    0x08: "command out of range",
    0x10: "checksum error in the instruction",
    0x20: "overload: the load exceeds the torque limit",
    0x40: "undefined instruction",
}


NO_ANSWER = "does not answer (no status packet): check its power, cable and ID"


def describe_error(error: int) -> str:
    """The status packet's error byte as words."""
    words = [text for bit, text in ERROR_BITS.items() if error & bit]
    return ", ".join(words) if words else "no error"
