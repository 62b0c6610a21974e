"""What the server holds: storage, the jobs, the hubs, the 3D scene and the connected rig."""

from __future__ import annotations

import socket
import threading
from typing import Any

from imulab.calibration.contract import Calibration
from imulab.devices.registry import UnknownRigError, open_rig, rig_kinds
from imulab.jobs import BusyError, JobRegistry
from imulab.rig.calibration import RigCalibration
from imulab.rig.config import RigConfig, RigGeometry, load_rig_config
from imulab.server.bag_import import BagImporter
from imulab.server.fitting import Fitter
from imulab.server.foxglove_live import FoxgloveLive
from imulab.server.hubs import Hub
from imulab.server.live_fusion import LiveFusion
from imulab.server.live_view import LiveSample, LiveView
from imulab.server.messages import DocumentMessage
from imulab.server.noise_jobs import NoiseAnalyst
from imulab.server.planning import Planner
from imulab.server.scene import RigScene
from imulab.server.settings import ServerSettings
from imulab.service.session import RigSession
from imulab.storage import Owner, Storage

LIVE_BUFFER_SAMPLES = 20000
DOCUMENT_BUFFER = 5000


class ConnectFailed(Exception):
    """A connect that failed, after which the rig connected before is connected again; the
    API answers with the status of `cause` (the original error, untouched)."""

    def __init__(self, cause: Exception, previous_kind: str) -> None:
        said = cause.args[0] if cause.args else cause
        super().__init__(f"{said} (the {previous_kind} rig that was connected is connected again)")
        self.cause = cause


class NotConnectedError(RuntimeError):
    """No rig is connected."""


def with_ports(config: RigConfig, ports: dict[str, str]) -> RigConfig:
    """`config` with these ports (servos, imu) in place of its own."""
    if not ports:
        return config
    return config.model_copy(update={"ports": config.ports.model_copy(update=ports)})


def default_rig_name(config: RigConfig) -> str:
    """This machine's rig, unless the server is given a name: host and rig config."""
    return f"{socket.gethostname()}/{config.name}"


class AppState:
    def __init__(self, settings: ServerSettings) -> None:
        self.settings = settings
        overrides = {
            name: port
            for name, port in (("servos", settings.servo_port), ("imu", settings.imu_port))
            if port
        }
        self.rig_config: RigConfig = with_ports(load_rig_config(settings.rig_config), overrides)
        self.rig_name = settings.rig_name or default_rig_name(self.rig_config)
        self.storage = Storage(settings.database, Owner(rig=self.rig_name))
        self.live: Hub[LiveSample] = Hub(LIVE_BUFFER_SAMPLES)
        self.documents: Hub[DocumentMessage] = Hub(DOCUMENT_BUFFER)
        self.jobs = JobRegistry(self.storage, self._publish_document)
        self.fitter = Fitter(self.storage, self.jobs, self.rig_config, self._rig_calibrated)
        self.planner = Planner(self.jobs)
        self.noise = NoiseAnalyst(self.storage, self.jobs)
        self.importer = BagImporter(
            self.storage, self.jobs, self.rig_config.model_dump(), settings.max_bag_bytes
        )
        self.scene = (
            # viser has no access token of its own: it stays on this machine whatever the
            # API binds to (a remote 3D view needs the proxy under the token-guarded app).
            RigScene("127.0.0.1", settings.viser_port) if settings.viser_port is not None else None
        )
        self.view = LiveView(self.live, self.documents, self.scene)
        self.foxglove = (
            FoxgloveLive(self.live, self.rig_config, settings.foxglove_port)
            if settings.foxglove_port is not None
            else None
        )
        self.session: RigSession | None = None
        # The calibration the live stream applies (id, calibration), if one is active.
        self.active_calibration: tuple[str, Calibration] | None = None
        self._connected: tuple[str, int, float, dict[str, str]] | None = None  # to reopen
        self._lock = threading.Lock()

    def _publish_document(self, document: dict[str, Any]) -> None:
        """A job's document (JSON data, as stored) onto the document stream."""
        self.documents.publish(DocumentMessage.model_validate(document))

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
                raise ConnectFailed(exc, previous[0]) from exc

    def _open(self, kind: str, seed: int, speed: float, ports: dict[str, str]) -> RigSession:
        config = with_ports(self.rig_config, ports)
        backend = open_rig(kind, config, seed=seed, speed=speed)
        session = RigSession(backend, config, self.storage, self.jobs, self.view, self.rig_name)
        self.view.session = self.session = session
        if self.scene is not None:
            self.scene.show_rig(config, session.mount, self.rig_geometry(session.rig_key))
        self._connected = (kind, seed, speed, ports)
        if self.active_calibration is not None:
            self.activate(*self.active_calibration)  # the fusion follows this rig's geometry
        return session

    def rig_geometry(self, rig_key: str | None) -> RigGeometry | None:
        """The rig as its latest calibration found it (None: not calibrated yet)."""
        latest = self.fitter.last_rig_calibration(rig_key)
        return latest.geometry if latest is not None else None

    def _rig_calibrated(self, rig_key: str, calibration: RigCalibration) -> None:
        """A fit calibrated a rig: the connected one's 3D view and fusion follow it."""
        session = self.session
        if session is None or session.rig_key != rig_key:
            return
        if self.scene is not None:
            self.scene.show_geometry(calibration.geometry)
        if self.active_calibration is not None:
            self.activate(*self.active_calibration)

    def activate(self, cal_id: str | None, cal: Calibration | None) -> None:
        """The calibration the live stream applies and fuses with (None: raw again), on
        the connected rig as calibrated."""
        self.active_calibration = (cal_id, cal) if cal_id is not None and cal is not None else None
        session = self.session
        geometry = self.rig_geometry(session.rig_key) if session is not None else None
        self.view.fusion = (
            LiveFusion(cal_id, cal, self.rig_config, geometry)
            if cal_id is not None and cal is not None
            else None
        )

    def disconnect(self) -> None:
        with self._lock:
            if self.session is not None:
                self.session.close()
                self.session = None
            self.view.session = None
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
        self.fitter.close()
        self.planner.close()
        self.importer.close()
        self.noise.close()
        if self.scene is not None:
            self.scene.close()
        if self.foxglove is not None:
            self.foxglove.close()
        self.storage.close()
