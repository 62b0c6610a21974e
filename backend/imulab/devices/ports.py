"""Serial ports with stable identities, so a rig keeps its configuration when Linux renames
/dev/ttyUSB0 to /dev/ttyUSB1: a port is named in the rig config by its USB serial number
(`serial:A50285BI`) or its /dev/serial/by-id path, and resolved to a device at connect time.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field
from serial.tools import list_ports

from imulab.devices.interfaces import DeviceError

BY_ID = Path("/dev/serial/by-id")


class PortNotOffered(ValueError):
    """A client named a port the server does not offer (only listed ports may be opened)."""


class PortInfo(BaseModel):
    """A serial port a rig may be connected on."""

    model_config = ConfigDict(frozen=True, json_schema_serialization_defaults_required=True)

    device: str = Field(description="its device path now")
    stable_name: str = Field(description="what to put in the rig config")
    description: str
    serial_number: str | None = Field(description="its USB serial number, where it has one")
    kind: Literal["usb", "emulated", "other", "configured"] = Field(
        description="configured: named by the rig config's [ports]"
    )

    def as_dict(self) -> dict[str, Any]:
        return self.model_dump()


def _by_id_links() -> dict[str, str]:
    if not BY_ID.is_dir():
        return {}
    return {os.path.realpath(link): str(link) for link in BY_ID.iterdir()}


def available_ports(emulated: dict[str, str] | None = None) -> list[PortInfo]:
    """The machine's serial ports, and any emulated ones (name → pty path) on top."""
    links = _by_id_links()
    ports = []
    for p in list_ports.comports():
        stable = (
            f"serial:{p.serial_number}"
            if p.serial_number
            else links.get(os.path.realpath(p.device), p.device)
        )
        ports.append(
            PortInfo(
                device=p.device,
                stable_name=stable,
                description=p.description or "",
                serial_number=p.serial_number,
                kind="usb" if p.vid is not None else "other",
            )
        )
    for name, path in (emulated or {}).items():
        ports.append(
            PortInfo(
                device=path,
                stable_name=path,
                description=f"emulated {name}",
                serial_number=None,
                kind="emulated",
            )
        )
    return ports


def resolve_port(spec: str) -> str:
    """A device path for a port named by path, by-id link, or `serial:<USB serial number>`."""
    if spec.startswith("serial:"):
        wanted = spec.removeprefix("serial:")
        for p in list_ports.comports():
            if p.serial_number == wanted:
                return str(p.device)
        known = (
            ", ".join(
                f"{p.device} (serial:{p.serial_number})"
                for p in list_ports.comports()
                if p.serial_number
            )
            or "none"
        )
        raise DeviceError(f"no serial port with USB serial number {wanted}; present: {known}")
    if not os.path.exists(spec):
        raise DeviceError(f"serial port {spec} does not exist (unplugged? see `imulab ports`)")
    return os.path.realpath(spec)
