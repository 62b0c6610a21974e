"""Server settings, from the command line (or tests)."""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass
from pathlib import Path


class SettingsError(ValueError):
    """Server settings it cannot start with (the message names the option)."""


class UnsafeBindError(SettingsError):
    """Binding beyond this machine without an access token."""


@dataclass(frozen=True)
class ServerSettings:
    host: str = "127.0.0.1"
    port: int = 8000
    database: str | Path = Path("var/imulab.sqlite")  # a SQLite file or a database URL
    rig_config: Path | None = None
    frontend_dir: Path | None = None
    viser_port: int | None = 8081  # None: no 3D view
    foxglove_port: int | None = None  # the live stream for Foxglove (loopback); None: none
    token: str | None = None
    max_upload_bytes: int = 64 * 1024 * 1024
    max_bag_bytes: int = 8 * 1024**3  # a ROS bag upload (streamed to disk, imported as a job)
    connect_rig: str | None = None  # a rig back-end to connect at start-up
    sim_seed: int = 0
    sim_speed: float = 1.0
    servo_port: str | None = None  # override the rig config's [ports] (a container's devices)
    imu_port: str | None = None
    # Host names the server answers to besides loopback ones (its name on the lab network).
    allowed_hosts: tuple[str, ...] = ()
    # This server's rig, as its runs and jobs name it on a shared database (default: the
    # host's name and the rig config's).
    rig_name: str | None = None

    def check_safe(self) -> None:
        """Refuse a non-loopback bind without a token (a lab network is not a safe place)."""
        if is_loopback(self.host) or self.token:
            return
        raise UnsafeBindError(
            f"refusing to listen on {self.host} without an access token: pass --token or set "
            "IMULAB_TOKEN (or listen on 127.0.0.1)"
        )

    def host_policy(self) -> frozenset[str] | None:
        """Host names answered besides loopback ones, or None for any: a token-guarded
        server on every address with no names configured (the token protects it then)."""
        wildcard = self.host in WILDCARD_BINDS
        if wildcard and self.token and not self.allowed_hosts:
            return None
        names = {h.lower() for h in self.allowed_hosts}
        if not wildcard:
            names.add(self.host.lower())
        return frozenset(names)


WILDCARD_BINDS = frozenset({"0.0.0.0", "::", ""})


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False
