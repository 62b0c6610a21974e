"""ROS bags (ROS 1 `.bag`, ROS 2 sqlite3 and mcap) to the sweep CSV, through `rosbags`.

Reads `sensor_msgs/Imu` (linear acceleration in m/s², angular velocity in rad/s),
`sensor_msgs/MagneticField` (tesla) and `sensor_msgs/Temperature` (°C) and converts them to
the contract's units (g, deg/s, µT). Every sample is stamped from its header; when the IMU's
header stamps are zero or do not advance the bag's receive times are used for all topics
instead, and the notes say so. The magnetometer and the thermometer are interpolated to the
IMU's sample times. The still intervals become poses (`static_detection.label_poses`, as the
imu_tk import does); joint columns stay empty.

The bag is streamed: each message is decoded, reduced to its few numbers (compact float64
columns) and dropped; rosbags' reading stays flat. What grows is the capture itself, about
0.6 kB a sample at the peak (the columns, the still-interval detection's windows and the
SweepData): a 20 min, 100 Hz bag (65 MB) peaks at 230 MB, a 2 min one at 165 MB.
"""

from __future__ import annotations

import array
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import Connection
from rosbags.rosbag1 import ReaderError as Ros1ReaderError
from rosbags.rosbag2 import ReaderError as Ros2ReaderError

from imulab.calibration.static_detection import label_poses
from imulab.data.sweep_csv import SweepCsvError, SweepData
from imulab.interop.rosbag_names import NO_TOPIC
from imulab.interop.units import G_MPS2, uniform_times

Arr = NDArray[np.float64]
IMU_TYPE = "sensor_msgs/msg/Imu"
MAG_TYPE = "sensor_msgs/msg/MagneticField"
TEMP_TYPE = "sensor_msgs/msg/Temperature"
TESLA_TO_UT = 1e6
MAX_FIELD_UT = 1000.0  # 20× Earth's field: beyond it the values are in another unit
# What can go wrong inside a damaged bag: rosbags' own errors, and those its storages raise
# before rosbags wraps them (a cut-off sqlite page, an mcap record past the end).
BAG_ERRORS: tuple[type[Exception], ...] = (
    AnyReaderError,
    Ros1ReaderError,
    Ros2ReaderError,
    EOFError,
    OSError,
    ValueError,
    KeyError,
    IndexError,
)
try:  # rosbags reads sqlite3 bags through apsw
    import apsw

    BAG_ERRORS += (apsw.Error,)
except ImportError:  # pragma: no cover - apsw ships with rosbags
    pass


class RosbagError(SweepCsvError):
    """A bag that cannot become a sweep CSV; the message names the bag, topic and problem."""


@dataclass(frozen=True)
class TopicInfo:
    """One topic of the bag: its message type (ROS 2 spelling), count and mean rate."""

    name: str
    msgtype: str
    count: int
    rate_hz: float

    def words(self) -> str:
        return f"{self.name} ({self.msgtype}, {self.count} messages, ≈{self.rate_hz:.4g} Hz)"


@dataclass(frozen=True)
class Topics:
    """The topics `read_rosbag` took, and every topic the bag has."""

    imu: str
    mag: str | None
    temp: str | None
    available: list[TopicInfo]


@dataclass(frozen=True)
class ImportedBag:
    data: SweepData
    topics: Topics
    notes: list[str]  # what the import found and did, for the operator


def bag_paths(path: str | Path) -> Path:
    """The path rosbags opens: a ROS 1 `.bag` file, or a ROS 2 bag's folder (the folder
    holding metadata.yaml, or given its `.db3`/`.mcap` file)."""
    bag = Path(path)
    if not bag.exists():
        raise RosbagError(f"{bag}: no such file or folder")
    if bag.is_file() and bag.suffix in (".db3", ".mcap"):
        if not (bag.parent / "metadata.yaml").is_file():
            raise RosbagError(
                f"{bag}: a ROS 2 bag is read with its metadata.yaml, which is not beside it "
                "(give the bag's folder as `ros2 bag record` wrote it)"
            )
        return bag.parent
    if bag.is_dir() and not (bag / "metadata.yaml").is_file():
        raise RosbagError(f"{bag}: a folder, but no ROS 2 bag (no metadata.yaml in it)")
    if bag.is_file() and bag.suffix != ".bag":
        raise RosbagError(f"{bag}: not a ROS bag (a ROS 1 .bag, or a ROS 2 bag's folder)")
    return bag


def list_topics(reader: AnyReader) -> list[TopicInfo]:
    """Every topic with its type, count and mean rate over the bag's span."""
    span_s = max(reader.duration, 1) / 1e9
    return [
        TopicInfo(name, info.msgtype or "?", info.msgcount, max(info.msgcount - 1, 0) / span_s)
        for name, info in reader.topics.items()
    ]


def _choose(
    topics: list[TopicInfo], msgtype: str, given: str | None, what: str, option: str, bag: Path
) -> str | None:
    """The topic to read for one sensor: the one named (checked), else the only candidate."""
    if given == NO_TOPIC and msgtype != IMU_TYPE:
        return None
    candidates = [t for t in topics if t.msgtype == msgtype]
    if given is not None:
        named = [t for t in topics if t.name == given]
        if not named:
            raise RosbagError(
                f"{bag}: no topic {given}; its topics: {', '.join(t.words() for t in topics)}"
            )
        if named[0].msgtype != msgtype:
            raise RosbagError(
                f"{bag}: {option} {given} carries {named[0].msgtype}, not {msgtype} ({what})"
            )
        return given
    if len(candidates) == 1:
        return candidates[0].name
    if len(candidates) > 1:
        extra = f", or {option} {NO_TOPIC}" if msgtype != IMU_TYPE else ""
        raise RosbagError(
            f"{bag}: several {what} topics, {'; '.join(t.words() for t in candidates)}: "
            f"name one with {option}{extra}"
        )
    if msgtype == IMU_TYPE:
        listed = ", ".join(t.words() for t in topics) or "none"
        raise RosbagError(f"{bag}: no {IMU_TYPE} topic; its topics: {listed}")
    return None


class _Stream:
    """One topic's samples as compact columns: header and bag times (ns) and values."""

    def __init__(self, width: int) -> None:
        self.stamp_ns = array.array("q")
        self.bag_ns = array.array("q")
        self.values = [array.array("d") for _ in range(width)]

    def add(self, stamp_ns: int, bag_ns: int, *values: float) -> None:
        self.stamp_ns.append(stamp_ns)
        self.bag_ns.append(bag_ns)
        for column, value in zip(self.values, values, strict=True):
            column.append(value)

    def __len__(self) -> int:
        return len(self.stamp_ns)

    def times(self, header: bool) -> NDArray[np.int64]:
        return np.frombuffer(self.stamp_ns if header else self.bag_ns, dtype=np.int64)

    def table(self) -> Arr:
        return np.column_stack([np.frombuffer(c, dtype=np.float64) for c in self.values])


def _stamp_ns(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def _messages(
    reader: AnyReader, connections: list[Connection], bag: Path
) -> Iterator[tuple[str, int, Any]]:
    """(topic, bag time ns, decoded message), in bag-time order; RosbagError if cut off."""
    try:
        for connection, bag_ns, raw in reader.messages(connections=connections):
            yield connection.topic, bag_ns, reader.deserialize(raw, connection.msgtype)
    except BAG_ERRORS as exc:
        raise RosbagError(f"{bag} is truncated or damaged: {exc}") from None


def read_rosbag(
    path: str | Path,
    imu_topic: str | None = None,
    mag_topic: str | None = None,
    temp_topic: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> ImportedBag:
    """The bag's IMU (and magnetometer, thermometer) as a sweep without a rig; a topic not
    named is taken when it is the only one of its type. `progress(read, total)` is called
    every ~10 % of the messages."""
    bag = bag_paths(path)
    try:
        with AnyReader([bag]) as reader:
            topics = list_topics(reader)
            chosen = Topics(
                imu=_choose(topics, IMU_TYPE, imu_topic, "IMU", "--imu-topic", bag) or "",
                mag=_choose(topics, MAG_TYPE, mag_topic, "magnetometer", "--mag-topic", bag),
                temp=_choose(topics, TEMP_TYPE, temp_topic, "temperature", "--temp-topic", bag),
                available=topics,
            )
            streams = _read_streams(reader, chosen, bag, progress)
    except BAG_ERRORS as exc:
        raise RosbagError(
            f"{bag} cannot be read as a ROS bag (truncated or damaged?): {exc}"
        ) from None
    return _to_sweep(streams, chosen, str(path))


def _read_streams(
    reader: AnyReader,
    chosen: Topics,
    bag: Path,
    progress: Callable[[int, int], None] | None,
) -> dict[str, _Stream]:
    names = [n for n in (chosen.imu, chosen.mag, chosen.temp) if n]
    connections = [c for c in reader.connections if c.topic in names]
    total = sum(t.count for t in chosen.available if t.name in names)
    step = max(total // 10, 1)
    imu, mag, temp = _Stream(7), _Stream(3), _Stream(1)
    for n, (topic, bag_ns, msg) in enumerate(_messages(reader, connections, bag), start=1):
        if topic == chosen.imu:
            a, w = msg.linear_acceleration, msg.angular_velocity
            no_gyro = float(msg.angular_velocity_covariance[0] == -1.0)
            imu.add(_stamp_ns(msg), bag_ns, a.x, a.y, a.z, w.x, w.y, w.z, no_gyro)
        elif topic == chosen.mag:
            f = msg.magnetic_field
            mag.add(_stamp_ns(msg), bag_ns, f.x, f.y, f.z)
        else:
            temp.add(_stamp_ns(msg), bag_ns, msg.temperature)
        if progress is not None and (n % step == 0 or n == total):
            progress(n, total)
    if len(imu) < 2:
        raise RosbagError(f"{bag}: {chosen.imu} holds {len(imu)} message(s); a capture needs more")
    return {"imu": imu, "mag": mag, "temp": temp}


def _header_stamps_usable(stream: _Stream, strictly: bool) -> str | None:
    """None when the header stamps can time the samples, else why not (in words)."""
    stamps = stream.times(header=True)
    if not stamps.any():
        return "zero"
    steps = np.diff(stamps)
    bad = int(np.sum(steps <= 0)) if strictly else int(np.sum(steps < 0))
    return f"repeated or going back {bad} time(s)" if bad else None


def _to_sweep(streams: dict[str, _Stream], chosen: Topics, source: str) -> ImportedBag:
    imu, mag, temp = streams["imu"], streams["mag"], streams["temp"]
    notes = [f"IMU from {chosen.imu} ({len(imu)} samples)"]
    problems = {chosen.imu: _header_stamps_usable(imu, strictly=True)}
    for stream, name in ((mag, chosen.mag), (temp, chosen.temp)):
        if name and len(stream):
            problems[name] = _header_stamps_usable(stream, strictly=False)
    bad = {name: why for name, why in problems.items() if why is not None}
    header = not bad
    if bad:
        said = "; ".join(f"{name}'s are {why}" for name, why in bad.items())
        notes.append(f"header stamps not used ({said}): timed by the bag's receive times")
    else:
        notes.append("timed by the messages' header stamps")
    t_ns = imu.times(header)
    t_raw = (t_ns - t_ns[0]).astype(np.float64) / 1e9
    t, timing = uniform_times(t_raw)
    notes += [timing] if timing else []
    values = imu.table()
    acc_g = values[:, 0:3] / G_MPS2
    gyro_dps = np.degrees(values[:, 3:6])
    if values[:, 6].all():
        gyro_dps = np.full_like(gyro_dps, np.nan)
        notes.append("the IMU reports no angular velocity (covariance −1): gyroscope empty")
    keep = np.ones(len(t), dtype=bool)
    mag_uT = None
    if chosen.mag:
        field = _field_uT(mag, chosen.mag, source)
        mag_s = (mag.times(header) - t_ns[0]).astype(np.float64) / 1e9
        keep &= _within(t_raw, mag_s, chosen.mag, "magnetometer", notes)
        mag_uT = np.column_stack([np.interp(t_raw, mag_s, field[:, i]) for i in range(3)])
        notes.append(f"magnetometer from {chosen.mag} ({len(mag)} samples, matched by time)")
    temp_c = np.full(len(t), np.nan)
    if chosen.temp:
        temp_s = (temp.times(header) - t_ns[0]).astype(np.float64) / 1e9
        if len(temp) == 0:
            raise RosbagError(f"{source}: {chosen.temp} holds no messages")
        keep &= _within(t_raw, temp_s, chosen.temp, "thermometer", notes)
        temp_c = np.interp(t_raw, temp_s, temp.table()[:, 0])
        notes.append(f"temperature from {chosen.temp} ({len(temp)} samples, matched by time)")
    pose = label_poses(t, acc_g, gyro_dps if np.isfinite(gyro_dps).all() else None)
    data = SweepData.without_rig(t, pose, acc_g, gyro_dps, source, mag_uT)
    data = replace(data, temp_c=temp_c)
    if not keep.all():
        data = data.select(keep)
        data = replace(data, pose=label_poses(data.t, data.acc_g, _gyro_or_none(data.gyro_dps)))
    return ImportedBag(data, chosen, notes)


def _gyro_or_none(gyro_dps: Arr) -> Arr | None:
    return gyro_dps if np.isfinite(gyro_dps).all() else None


def _within(t: Arr, other_s: Arr, topic: str, what: str, notes: list[str]) -> NDArray[np.bool_]:
    """The IMU samples inside another topic's span (a sample's period of slack at each end)."""
    if len(other_s) == 0:
        raise RosbagError(f"{topic} holds no messages")
    slack = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    inside = (t >= other_s[0] - slack) & (t <= other_s[-1] + slack)
    if not inside.any():
        raise RosbagError(f"{topic}: the {what}'s samples do not overlap the IMU's in time")
    if not inside.all():
        notes.append(f"{int(np.sum(~inside))} IMU samples outside {topic}'s span dropped")
    return inside


def _field_uT(mag: _Stream, topic: str, source: str) -> Arr:
    """The field in µT; a field whose norm is no Earth field in tesla is refused (gauss,
    milligauss or µT written where ROS wants tesla)."""
    if len(mag) == 0:
        raise RosbagError(f"{source}: {topic} holds no messages")
    field = mag.table() * TESLA_TO_UT
    norm = float(np.median(np.linalg.norm(field, axis=1)))
    if not math.isfinite(norm) or norm > MAX_FIELD_UT:
        tesla = norm / TESLA_TO_UT
        guess = (
            "gauss"
            if 0.05 <= tesla < 5
            else "µT"
            if 5 <= tesla < 500
            else "milligauss"
            if 500 <= tesla < 5000
            else "not tesla"
        )
        raise RosbagError(
            f"{topic}: the magnetic field's median norm is {tesla:.4g} T, not an Earth field "
            f"(25–65 µT): it looks written in {guess}; sensor_msgs/MagneticField is in tesla"
        )
    return field
