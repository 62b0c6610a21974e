"""The server's side of a connected rig: the session's listener. Each sample goes to the live
stream (with the fused orientation while a calibration is active) and poses the 3D view;
each document goes to the document stream; a remount moves the IMU box in the scene."""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING

from imulab.data.documents import Document, summary
from imulab.devices.interfaces import ImuSample
from imulab.server.hubs import Hub
from imulab.server.live_fusion import FusionStep, LiveFusion
from imulab.server.messages import DocumentMessage, FusedOrientation
from imulab.server.scene import RigScene

if TYPE_CHECKING:
    from imulab.service.session import RigSession


@dataclass(frozen=True)
class LiveSample:
    """What the live websocket sends: a raw sample, the measured joint angles and, while a
    calibration is active, the fused orientation."""

    sample: ImuSample
    q_deg: tuple[float, float] | None
    fused: FusionStep | None = None
    published_s: float = field(default_factory=time.time)  # wall clock, for latency

    @cached_property
    def row_json(self) -> str:
        """The raw sample as the live stream's JSON row, encoded once for every client."""
        s = self.sample
        values = [s.t_s, *s.acc_g, *s.gyro_dps, *s.mag_uT]
        return json.dumps([v if math.isfinite(v) else None for v in values])  # JSON has no NaN


class LiveView:
    """A SessionListener: runs on the device thread, so it only computes and publishes."""

    def __init__(
        self,
        live: Hub[LiveSample],
        documents: Hub[DocumentMessage],
        scene: RigScene | None,
    ) -> None:
        self.live, self.documents, self.scene = live, documents, scene
        self.fusion: LiveFusion | None = None  # set while a calibration is active
        self.session: RigSession | None = None  # the session it listens to

    def sample(self, sample: ImuSample, q_deg: tuple[float, float] | None) -> None:
        session = self.session
        mount = session.mount if session is not None else 0
        fusion = self.fusion
        fused = fusion.update(sample, q_deg, mount) if fusion is not None else None
        self.live.publish(LiveSample(sample, q_deg, fused))
        scene = self.scene
        if scene is None:
            return
        if q_deg is not None:
            scene.update(*q_deg)
        goal = session.commanded_deg if session is not None else None
        if goal is not None and scene.commanded != (*goal, mount):
            scene.update_commanded(*goal, mount)
        if fused is not None and fused.R_world_imu is not None:
            message = fused.message
            assert isinstance(message, FusedOrientation)  # an orientation, so a message of one
            scene.update_fused(fused.R_world_imu, message.error_deg, message.sigma_deg)

    def document(self, doc: Document) -> None:
        self.documents.publish(DocumentMessage.model_validate(summary(doc)))

    def mount_changed(self, mount: int) -> None:
        if self.scene is not None:
            self.scene.show_mount(mount)
