"""What the server holds: storage, the hubs, the 3D scene and the connected rig session."""

from __future__ import annotations

import threading
from typing import Any

from imulab.acquisition.storage import Storage
from imulab.calibration.contract import Calibration
from imulab.devices.registry import UnknownRigError, open_rig, rig_kinds
from imulab.rig.config import RigConfig, load_rig_config
from imulab.server.hubs import Hub
from imulab.server.live_fusion import LiveFusion
from imulab.server.scene import RigScene
from imulab.server.session import BusyError, LiveSample, RigSession
from imulab.server.settings import ServerSettings
from imulab.server.training import TrainingJob

LIVE_BUFFER_SAMPLES = 20000
DOCUMENT_BUFFER = 5000


class NotConnectedError(RuntimeError):
    """No rig is connected."""


def with_ports(config: RigConfig, ports: dict[str, str]) -> RigConfig:
    """`config` with these ports (servos, imu) in place of its own."""
    if not ports:
        return config
    return config.model_copy(update={"ports": config.ports.model_copy(update=ports)})


class AppState:
    def __init__(self, settings: ServerSettings) -> None:
        self.settings = settings
        overrides = {
            name: port
            for name, port in (("servos", settings.servo_port), ("imu", settings.imu_port))
            if port
        }
        self.rig_config: RigConfig = with_ports(load_rig_config(settings.rig_config), overrides)
        self.storage = Storage(settings.database)
        self.live: Hub[LiveSample] = Hub(LIVE_BUFFER_SAMPLES)
        self.documents: Hub[dict[str, Any]] = Hub(DOCUMENT_BUFFER)
        self.scene = (
            # viser has no access token of its own: it stays on this machine whatever the
            # API binds to (a remote 3D view needs the proxy under the token-guarded app).
            RigScene("127.0.0.1", settings.viser_port) if settings.viser_port is not None else None
        )
        self.session: RigSession | None = None
        # The calibration the live stream applies (id, calibration), if one is active.
        self.active_calibration: tuple[str, Calibration] | None = None
        self.trainings: dict[str, TrainingJob] = {}
        self._connected: tuple[str, int, float, dict[str, str]] | None = None  # to reopen
        self._lock = threading.Lock()

    def connect(
        self, kind: str, seed: int, speed: float, ports: dict[str, str] | None = None
    ) -> RigSession:
        """Connect a rig back-end, replacing an idle one; `ports` (servos, imu) override the
        rig config's for a real rig."""
        if kind not in rig_kinds():
            raise UnknownRigError(f"unknown rig {kind!r}; available: {', '.join(rig_kinds())}")
        with self._lock:
            previous = self._connected
            if self.session is not None:
                if self.session.busy:
                    raise BusyError("the connected rig is running a sweep; abort it first")
                self.session.close()  # its ports are free for the new one
                self.session = None
            try:
                return self._open(kind, seed, speed, ports or {})
            except Exception as exc:
                if previous is None:
                    raise
                # A failed connect must not leave the lab without the rig it had.
                self._open(*previous)
                exc.args = (
                    f"{exc.args[0] if exc.args else exc} (the {previous[0]} rig that "
                    "was connected is connected again)",
                    *exc.args[1:],
                )
                raise

    def _open(self, kind: str, seed: int, speed: float, ports: dict[str, str]) -> RigSession:
        config = with_ports(self.rig_config, ports)
        backend = open_rig(kind, config, seed=seed, speed=speed)
        self.session = RigSession(
            backend, config, self.storage, self.live, self.documents, self.scene
        )
        self._connected = (kind, seed, speed, ports)
        if self.active_calibration is not None:
            cal_id, cal = self.active_calibration
            self.session.fusion = LiveFusion(cal_id, cal, self.rig_config)
        return self.session

    def disconnect(self) -> None:
        with self._lock:
            if self.session is not None:
                self.session.close()
                self.session = None
            self._connected = None

    def require_session(self) -> RigSession:
        session = self.session
        if session is None:
            raise NotConnectedError(
                "no rig is connected: connect one first (POST /api/rig/connect)"
            )
        return session

    def close(self) -> None:
        self.disconnect()
        if self.scene is not None:
            self.scene.close()
        self.storage.close()
