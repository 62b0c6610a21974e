"""The live stream over Foxglove's WebSocket protocol (`imulab serve --foxglove-port N`).

A thread takes what is new on the live hub every POLL_S and logs it, through foxglove-sdk's
server bound to 127.0.0.1 only (it has no access token), on the MCAP file's channels
(`interop.mcap_export`): `/imu/raw`, `/joints`, `/tf` (the DH chain with the config's nominal
mount) and, while a calibration is active, `/orientation`. Log times are the sensor's `t`.
"""

from __future__ import annotations

import threading
from typing import Any

import foxglove
import numpy as np
from foxglove import messages as fg

from imulab.interop.mcap_export import (
    IMU_READING_SCHEMA,
    imu_reading,
    joint_states,
    rig_chain,
    transform,
)
from imulab.rig.config import RigConfig
from imulab.rig.kinematics import RigKinematics, mount_transform
from imulab.server.hubs import Hub
from imulab.server.live_view import LiveSample
from imulab.so3 import wxyz_from_one_matrix

POLL_S = 0.05
HOST = "127.0.0.1"


class FoxgloveLive:
    """foxglove-sdk's WebSocket server fed from the live hub, in its own context."""

    def __init__(self, live: Hub[LiveSample], rig: RigConfig, port: int) -> None:
        self.live = live
        self.kinematics = RigKinematics(rig)
        self.T_tool_imu = mount_transform(rig.mounts[0])
        self.context = foxglove.Context()
        self.server = foxglove.start_server(
            name="imulab", host=HOST, port=port, context=self.context
        )
        self.port = self.server.port

        def channel(topic: str, message: Any) -> foxglove.Channel:  # a foxglove message class
            schema = message.get_schema()
            return foxglove.Channel(
                topic, schema=schema, message_encoding=schema.encoding, context=self.context
            )

        self.raw = foxglove.Channel("/imu/raw", schema=IMU_READING_SCHEMA, context=self.context)
        self.joints = channel("/joints", fg.JointStates)
        self.tf = channel("/tf", fg.FrameTransforms)
        self.orientation = channel("/orientation", fg.PoseInFrame)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="foxglove-live", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        cursor = self.live.seq
        while not self._stop.wait(POLL_S):
            cursor, items, _ = self.live.since(cursor)
            for item in items:
                self.publish(item)

    def publish(self, item: LiveSample) -> None:
        """One live sample on every channel it has data for."""
        s = item.sample
        t = round(s.t_s * 1e9)
        acc, gyro, mag = (np.asarray(v, dtype=float) for v in (s.acc_g, s.gyro_dps, s.mag_uT))
        self.raw.log(imu_reading(t, acc, gyro, mag, np.nan, -1, 0), log_time=t)
        if item.q_deg is not None:
            q = np.asarray(item.q_deg, dtype=float)
            self.joints.log(joint_states(t, q).encode(), log_time=t)
            chain = rig_chain(self.kinematics, q, self.T_tool_imu)
            quats = [np.roll(wxyz_from_one_matrix(T[:3, :3]), -1) for _, T in chain]  # xyzw
            parents = ("world", "base", "link1", "link2")
            tfs = [
                transform(t, parent, child, T[:3, 3], quat)
                for parent, (child, T), quat in zip(parents, chain, quats, strict=True)
            ]
            self.tf.log(fg.FrameTransforms(transforms=tfs).encode(), log_time=t)
        if item.fused is not None and item.fused.R_world_imu is not None:
            w, x, y, z = wxyz_from_one_matrix(item.fused.R_world_imu).tolist()
            pose = fg.Pose(
                position=fg.Vector3(x=0.0, y=0.0, z=0.0),
                orientation=fg.Quaternion(x=float(x), y=float(y), z=float(z), w=float(w)),
            )
            message = fg.PoseInFrame(
                timestamp=fg.Timestamp(sec=t // 10**9, nsec=t % 10**9), frame_id="world", pose=pose
            )
            self.orientation.log(message.encode(), log_time=t)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.server.stop()
