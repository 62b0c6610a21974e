"""Rig back-ends by name: what `--rig NAME` and the server's connect call accept."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from imulab.devices.interfaces import RigBackend

if TYPE_CHECKING:  # the command line lists the back-ends without loading a config's types
    from imulab.rig.config import RigConfig


class UnknownRigError(ValueError):
    """A rig name that no back-end answers to."""


class RigSettingsError(ValueError):
    """Settings a back-end cannot run with."""


MAX_EMULATED_SPEED = 20.0  # serial lines at 20 × 68/s are about what one core parses


def _open_sim(config: RigConfig, seed: int, speed: float, run_seed: int | None) -> RigBackend:
    from imulab.devices.sim.rig import SimRig

    return SimRig(config, seed=seed, speed=speed, run_seed=run_seed)


def _open_emulated(config: RigConfig, seed: int, speed: float, run_seed: int | None) -> RigBackend:
    from imulab.devices.emulated import EmulatedRig

    if speed > MAX_EMULATED_SPEED and math.isfinite(speed):
        raise RigSettingsError(
            f"emulated devices run at most {MAX_EMULATED_SPEED:g}× real time (asked {speed:g}×)"
        )
    return EmulatedRig(config, seed=seed, speed=speed, run_seed=run_seed)


def _open_real(config: RigConfig, seed: int, speed: float, run_seed: int | None) -> RigBackend:
    from imulab.devices.real import RealRig

    return RealRig(config)


_BACKENDS: dict[str, tuple[str, Callable[[RigConfig, int, float, int | None], RigBackend]]] = {
    "sim": (
        "simulated rig in-process (AX-12A servos and an MPU-9250 with a known error model)",
        _open_sim,
    ),
    "emulated": (
        "the real drivers (dynamixel-sdk, pyserial) against emulated AX-12A servos and IMU "
        "stream on pseudo-terminals",
        _open_emulated,
    ),
    "real": (
        "AX-12A servos and the Teensy IMU on the serial ports the rig config names",
        _open_real,
    ),
}


def rig_kinds() -> dict[str, str]:
    """Available rig names and what each is."""
    return {name: text for name, (text, _) in _BACKENDS.items()}


def open_rig(
    name: str,
    config: RigConfig,
    seed: int = 0,
    speed: float = math.inf,
    run_seed: int | None = None,
) -> RigBackend:
    """Connect the named rig back-end."""
    try:
        _, factory = _BACKENDS[name]
    except KeyError:
        known = ", ".join(sorted(_BACKENDS))
        raise UnknownRigError(f"unknown rig {name!r}; available: {known}") from None
    return factory(config, seed, speed, run_seed)
