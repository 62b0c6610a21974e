"""A run as an MCAP file for Foxglove: every series on one timeline, the rig in 3D.

Channels (log time = the sweep CSV's `t`, in ns; message encodings in brackets):
- `/imu/raw`, `/imu/calibrated` [json, schema `imulab.ImuReading`]: acc_g, gyro_dps, mag_uT
  (the sensor frame), temp_c, pose, mount. Foxglove has no IMU schema of its own.
- `/joints`, `/joints/commanded` [foxglove.JointStates]: q1, q2 in radians (DH convention).
- `/tf` [foxglove.FrameTransforms]: world → base (the base's tilt), base → link1, link1 →
  link2 (DH), link2 → imu (the mount: the calibration's fitted R_tool_imu, else the rig
  config's nominal one), and world → imu_fused (the fused orientation, placed at the IMU).
- `/orientation` [foxglove.PoseInFrame] and `/orientation/odometry` [foxglove.Odometry]:
  the fused R_world_imu; the odometry's pose_covariance holds its 1σ, spread evenly over the
  three rotation axes (σ²/3 each, rad²), and its metadata sigma_deg.
- `/poses` [foxglove.Event] and `/log` [foxglove.Log]: each static pose's start and end.

Rows without joint angles (an imported capture) write no joints and no rig transforms.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from foxglove import messages as fg
from mcap.writer import CompressionType, Writer
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from imulab import __version__
from imulab.calibration.contract import Calibration, identity_calibration
from imulab.calibration.poses import FitError
from imulab.data.sweep_csv import SweepData
from imulab.fusion.scoring import fuse_track, servo_field_imu
from imulab.fusion.triad import north_frame_field
from imulab.rig.config import RigConfig
from imulab.rig.kinematics import RigKinematics, mount_transform

Arr = NDArray[np.float64]
FRAMES = ("world", "base", "link1", "link2", "imu", "imu_fused")
JOINTS = ("joint1", "joint2")
_VEC = {"type": "object", "properties": {a: {"type": "number"} for a in "xyz"}}
IMU_READING_SCHEMA = {
    "title": "imulab.ImuReading",
    "description": "One IMU sample in the sweep CSV's units (sensor frame)",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
        },
        "acc_g": _VEC,
        "gyro_dps": _VEC,
        "mag_uT": _VEC,
        "temp_c": {"type": "number"},
        "pose": {"type": "integer", "description": "static pose index, -1 while moving"},
        "mount": {"type": "integer"},
    },
}


@dataclass
class McapSummary:
    """What was written: messages per topic, and notes for the operator."""

    messages: dict[str, int] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


class _Channels:
    """The writer's channels, each registered with its schema on first use."""

    def __init__(self, writer: Writer, summary: McapSummary) -> None:
        self.writer = writer
        self.summary = summary
        self.ids: dict[str, int] = {}

    def _channel(self, topic: str, message: Any) -> int:
        if topic not in self.ids:
            if isinstance(message, dict):
                schema = self.writer.register_schema(
                    name="imulab.ImuReading",
                    encoding="jsonschema",
                    data=json.dumps(IMU_READING_SCHEMA).encode(),
                )
                encoding = "json"
            else:
                fox = type(message).get_schema()
                schema = self.writer.register_schema(fox.name, fox.encoding, fox.data)
                encoding = "protobuf"
            self.ids[topic] = self.writer.register_channel(topic, encoding, schema)
        return self.ids[topic]

    def write(self, topic: str, t_ns: int, message: Any) -> None:
        channel = self._channel(topic, message)
        data = json.dumps(message).encode() if isinstance(message, dict) else message.encode()
        self.writer.add_message(channel, log_time=t_ns, data=data, publish_time=t_ns)
        self.summary.messages[topic] = self.summary.messages.get(topic, 0) + 1


def _stamp(t_ns: int) -> fg.Timestamp:
    sec, nsec = divmod(t_ns, 1_000_000_000)
    return fg.Timestamp(sec=sec, nsec=nsec)


def _vec(v: Arr) -> dict[str, float]:
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


def imu_reading(
    t_ns: int, acc: Arr, gyro: Arr, mag: Arr, temp: float, pose: int, mount: int
) -> dict[str, Any]:
    sec, nsec = divmod(t_ns, 1_000_000_000)
    out: dict[str, Any] = {"timestamp": {"sec": sec, "nsec": nsec}, "pose": pose, "mount": mount}
    for name, v in (("acc_g", acc), ("gyro_dps", gyro), ("mag_uT", mag)):
        if np.isfinite(v).all():
            out[name] = _vec(v)
    if np.isfinite(temp):
        out["temp_c"] = float(temp)
    return out


def transform(t_ns: int, parent: str, child: str, p: Arr, q_xyzw: Arr) -> fg.FrameTransform:
    """A foxglove FrameTransform: the child's origin `p` and orientation `q_xyzw`
    (R_parent_child) in the parent."""
    return fg.FrameTransform(
        timestamp=_stamp(t_ns),
        parent_frame_id=parent,
        child_frame_id=child,
        translation=fg.Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
        rotation=_quaternion(q_xyzw),
    )


def _quaternion(q_xyzw: Arr) -> fg.Quaternion:
    x, y, z, w = (float(c) for c in q_xyzw)
    return fg.Quaternion(x=x, y=y, z=z, w=w)


def rig_chain(kinematics: RigKinematics, q_deg: Arr, T_tool_imu: Arr) -> list[tuple[str, Arr]]:
    """(child frame, T_parent_child) along world → base → link1 → link2 → imu for one pose."""
    T_world_base = np.eye(4)
    T_world_base[:3, :3] = kinematics.R_level_base
    T_base_1, T_base_tool = kinematics.link_transforms(float(q_deg[0]), float(q_deg[1]))
    T_1_tool = np.linalg.inv(T_base_1) @ T_base_tool
    return [("base", T_world_base), ("link1", T_base_1), ("link2", T_1_tool), ("imu", T_tool_imu)]


FRAME_TREE = (
    ("world", "base"),
    ("base", "link1"),
    ("link1", "link2"),
    ("link2", "imu"),
    ("world", "imu_fused"),
)


def frame_poses(
    data: SweepData,
    kinematics: RigKinematics,
    mounts: dict[int, Arr],
    R_world_fused: Arr | None,
) -> tuple[Arr, Arr]:
    """Per row, each FRAME_TREE edge's child origin (n, 5, 3) and orientation (n, 5, 4: x, y,
    z, w) in its parent; NaN where unknown (no joint angles, no fusion). The fused frame sits
    where the rig holds the IMU (at the origin without joints). One batched conversion to
    quaternions: scipy's per-matrix call costs a millisecond."""
    n = len(data)
    T = np.full((n, len(FRAME_TREE), 4, 4), np.nan)
    for i in np.flatnonzero(np.isfinite(data.q_deg).all(axis=1)):
        chain = rig_chain(kinematics, data.q_deg[i], mounts[int(data.mount[i])])
        T[i, :4] = [T_parent_child for _, T_parent_child in chain]
    if R_world_fused is not None:
        T_world_imu = T[:, 0] @ T[:, 1] @ T[:, 2] @ T[:, 3]
        T[:, 4] = np.eye(4)
        T[:, 4, :3, :3] = R_world_fused
        T[:, 4, :3, 3] = np.nan_to_num(T_world_imu[:, :3, 3], nan=0.0)
    known = np.isfinite(T[:, :, 0, 0])
    quat = np.full((n, len(FRAME_TREE), 4), np.nan)
    if known.any():
        quat[known] = Rotation.from_matrix(T[known][:, :3, :3]).as_quat()
    return T[:, :, :3, 3], quat


def _mounts(cal: Calibration | None, rig: RigConfig, data: SweepData) -> dict[int, Arr]:
    """T_tool_imu per mount: the calibration's fitted rotations, else the config's mounts."""
    fitted = cal.mount_rotations() if cal is not None else {}
    out = {}
    for m in np.unique(data.mount).tolist():
        T = mount_transform(rig.mounts[min(m, len(rig.mounts) - 1)])
        if m in fitted:
            T[:3, :3] = fitted[m]
        out[int(m)] = T
    return out


def _fused(
    cal: Calibration, data: SweepData, rig: RigConfig, summary: McapSummary
) -> tuple[Arr, Arr] | None:
    """(R_world_imu, σ deg) per row from the fusion's public track, or None (and a note)."""
    if not (data.has_gyroscope and data.has_magnetometer):
        summary.notes.append("no fused orientation: fusion needs a gyroscope and magnetometer")
        return None
    kinematics = RigKinematics(rig, cal.rig_geometry())
    if cal.mounts and cal.earth_field is not None:
        mounts, field_world = cal.rig_frame("the fused orientation")
        rig_field = servo_field_imu(data, mounts, kinematics) if data.has_joint_angles else None
    else:  # no rig frame: x magnetic north, z up, from the first second or so
        n = min(100, len(data))
        acc, _, mag = cal.apply(data.acc_g[:n], data.gyro_dps[:n], data.mag_uT[:n], data.temp_c[:n])
        field_world, rig_field = north_frame_field(acc.mean(axis=0), mag.mean(axis=0)), None
        summary.notes.append("fused orientation in a magnetic-north frame (x north, z up)")
    try:
        return fuse_track(
            cal, data, field_world, rig_field_imu=rig_field, kind="eskf", fusion=rig.fusion
        )
    except FitError as exc:
        summary.notes.append(f"no fused orientation: {exc}")
        return None


def write_run_mcap(
    out: BinaryIO,
    data: SweepData,
    rig: RigConfig,
    cal: Calibration | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> McapSummary:
    """Write the run (and, with `cal`, its calibrated readings) to `out` as MCAP."""
    summary = McapSummary()
    writer = Writer(out, compression=CompressionType.ZSTD)
    writer.start(profile="", library=f"imulab {__version__}")
    writer.add_metadata(
        "imulab",
        {"source": data.source, "calibrated": str(cal is not None), "frames": " ".join(FRAMES)},
    )
    channels = _Channels(writer, summary)
    t_ns = np.round(data.t * 1e9).astype(np.int64)
    if cal is None:
        summary.notes.append("no calibration: the fused orientation is from raw readings")
    fusion_cal = cal or identity_calibration()
    calibrated = (
        fusion_cal.apply(data.acc_g, data.gyro_dps, data.mag_uT, data.temp_c) if cal else None
    )
    fused = _fused(fusion_cal, data, rig, summary)
    kinematics = RigKinematics(rig, fusion_cal.rig_geometry())
    has_joints = np.asarray(np.isfinite(data.q_deg).all(axis=1))
    has_cmd = np.asarray(np.isfinite(data.q_cmd_deg).all(axis=1))
    mounts = _mounts(cal, rig, data)
    starts = _pose_spans(data, t_ns)
    origin, quat = frame_poses(data, kinematics, mounts, None if fused is None else fused[0])
    for i in range(len(data)):
        t = int(t_ns[i])
        pose, mount, temp = int(data.pose[i]), int(data.mount[i]), float(data.temp_c[i])
        if i in starts:
            _write_pose(channels, data, starts[i], i)
        channels.write(
            "/imu/raw",
            t,
            imu_reading(t, data.acc_g[i], data.gyro_dps[i], data.mag_uT[i], temp, pose, mount),
        )
        if calibrated is not None:
            acc, gyro, mag = (c[i] for c in calibrated)
            channels.write("/imu/calibrated", t, imu_reading(t, acc, gyro, mag, temp, pose, mount))
        tfs = [
            transform(t, parent, child, origin[i, k], quat[i, k])
            for k, (parent, child) in enumerate(FRAME_TREE)
            if np.isfinite(quat[i, k, 0])
        ]
        if has_joints[i]:
            channels.write("/joints", t, joint_states(t, data.q_deg[i]))
        if has_cmd[i]:
            channels.write("/joints/commanded", t, joint_states(t, data.q_cmd_deg[i]))
        if fused is not None:
            _write_orientation(channels, t, origin[i, 4], quat[i, 4], float(fused[1][i]))
        if tfs:
            channels.write("/tf", t, fg.FrameTransforms(transforms=tfs))
        if progress is not None and (i + 1) % 10_000 == 0:
            progress(i + 1, len(data))
    writer.finish()  # type: ignore[no-untyped-call]
    return summary


def joint_states(t_ns: int, q_deg: Arr) -> fg.JointStates:
    joints = [
        fg.JointState(name=name, position=float(np.radians(q)))
        for name, q in zip(JOINTS, q_deg, strict=True)
    ]
    return fg.JointStates(timestamp=_stamp(t_ns), joints=joints)


def _write_orientation(
    channels: _Channels, t_ns: int, p: Arr, q_xyzw: Arr, sigma_deg: float
) -> None:
    pose = fg.Pose(
        position=fg.Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
        orientation=_quaternion(q_xyzw),
    )
    channels.write(
        "/orientation", t_ns, fg.PoseInFrame(timestamp=_stamp(t_ns), frame_id="world", pose=pose)
    )
    covariance = np.zeros((6, 6))
    if np.isfinite(sigma_deg):
        covariance[3:, 3:] = np.eye(3) * np.radians(sigma_deg) ** 2 / 3.0
    odometry = fg.Odometry(
        timestamp=_stamp(t_ns),
        frame_id="world",
        body_frame_id="imu_fused",
        pose=pose,
        pose_covariance=covariance.ravel().tolist(),
        metadata=[fg.KeyValuePair(key="sigma_deg", value=f"{sigma_deg:.6g}")],
    )
    channels.write("/orientation/odometry", t_ns, odometry)


@dataclass(frozen=True)
class _PoseSpan:
    pose: int
    start_ns: int
    end_ns: int
    samples: int


def _pose_spans(data: SweepData, t_ns: NDArray[np.int64]) -> dict[int, _PoseSpan]:
    """Each static pose's span, keyed by the row it starts at."""
    spans = {}
    for pose in np.unique(data.pose[data.pose >= 0]).tolist():
        rows = np.flatnonzero(data.pose == pose)
        first, last = int(rows[0]), int(rows[-1])
        spans[first] = _PoseSpan(int(pose), int(t_ns[first]), int(t_ns[last]), len(rows))
    return spans


def _write_pose(channels: _Channels, data: SweepData, span: _PoseSpan, row: int) -> None:
    q = data.q_cmd_deg[row]
    where = f" at q1 {q[0]:.1f}°, q2 {q[1]:.1f}°" if np.isfinite(q).all() else ""
    metadata = {
        "pose": str(span.pose),
        "mount": str(int(data.mount[row])),
        "samples": str(span.samples),
    }
    if np.isfinite(q).all():
        metadata |= {"q1_cmd_deg": f"{q[0]:.3f}", "q2_cmd_deg": f"{q[1]:.3f}"}
    event = fg.Event(
        start_time=_stamp(span.start_ns),
        end_time=_stamp(span.end_ns),
        metadata=[fg.KeyValuePair(key=k, value=v) for k, v in metadata.items()],
    )
    channels.write("/poses", span.start_ns, event)
    seconds = (span.end_ns - span.start_ns) / 1e9
    text = (
        f"pose {span.pose} (mount {int(data.mount[row])}){where}: "
        f"{span.samples} samples, {seconds:.2f} s"
    )
    log = fg.Log(
        timestamp=_stamp(span.start_ns), level=fg.LogLevel.Info, message=text, name="imulab"
    )
    channels.write("/log", span.start_ns, log)


def write_run_mcap_file(
    path: str | Path, data: SweepData, rig: RigConfig, cal: Calibration | None = None
) -> McapSummary:
    """`write_run_mcap` to a file, atomically (an error leaves no half file under the name)."""
    out = Path(path)
    tmp = out.with_name(out.name + ".partial")
    try:
        with tmp.open("wb") as f:
            summary = write_run_mcap(f, data, rig, cal)
        tmp.replace(out)
    finally:
        tmp.unlink(missing_ok=True)
    return summary
