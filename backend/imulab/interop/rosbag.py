"""ROS bags (ROS 1 `.bag`, ROS 2 sqlite3 and mcap) to the sweep CSV, through `rosbags`.

Reads `sensor_msgs/Imu` (linear acceleration in m/s², angular velocity in rad/s),
`sensor_msgs/MagneticField` (tesla) and `sensor_msgs/Temperature` (°C) and converts them to
the contract's units (g, deg/s, µT). Every sample is stamped from its header; when the IMU's
header stamps are zero or do not advance the bag's receive times are used for all topics
instead, and the notes say so. The magnetometer and the thermometer are interpolated to the
IMU's sample times. The still intervals become poses (`static_detection.label_poses`, as the
imu_tk import does); joint columns stay empty.

The bag is streamed, so memory stays flat however long it is: it is read once, each message
decoded, reduced to its few numbers and appended to its topic's spool file on disk
(`rosbag_spool`); the clock, the matching and the still intervals are then found from the
spools a chunk at a time (`rosbag_stream`, `rosbag_still`), and the rows come out a chunk at a
time (`stream_rosbag`). The spools take about 220 bytes of temporary disk a sample (IMU,
magnetometer and thermometer at one rate). The bag is opened by `rosbag_source`: ROS 2 bags
(sqlite3, mcap) by rosbags' reader (which holds one storage chunk), ROS 1 bags by our own
chunk-at-a-time reader (`rosbag1`, which holds one chunk: rosbags' holds an index entry per
message), whose messages rosbags' typestore decodes.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from imulab.data.sweep_csv import SweepCsvError, SweepData
from imulab.interop.rosbag_names import NO_TOPIC
from imulab.interop.rosbag_source import BAG_ERRORS, BagSource, TopicInfo, open_bag
from imulab.interop.rosbag_spool import Spool
from imulab.interop.rosbag_stream import (
    TESLA_TO_UT,
    Clock,
    Finished,
    finish_samples,
    median_norm,
    pose_runs,
    slack_s,
    sweep_chunks,
    uniform_grid,
)

Arr = NDArray[np.float64]
IMU_TYPE = "sensor_msgs/msg/Imu"
MAG_TYPE = "sensor_msgs/msg/MagneticField"
TEMP_TYPE = "sensor_msgs/msg/Temperature"
MAX_FIELD_UT = 1000.0  # 20× Earth's field: beyond it the values are in another unit


class RosbagError(SweepCsvError):
    """A bag that cannot become a sweep CSV; the message names the bag, topic and problem."""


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


def _checked(messages: Iterator[tuple[str, int, Any]], bag: Path) -> Iterator[tuple[str, int, Any]]:
    """`messages` whose errors from a cut-off or damaged bag become one RosbagError."""
    try:
        yield from messages
    except BAG_ERRORS as exc:
        raise RosbagError(f"{bag} is truncated or damaged: {exc}") from None


def _stamp_ns(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


@dataclass(frozen=True)
class StreamedBag:
    """An imported bag whose rows are read a chunk at a time (`chunks()`, while the
    `stream_rosbag` block is open): the topics taken, the notes, the row and pose counts."""

    topics: Topics
    notes: list[str]
    rows: int
    poses: int
    _done: Finished
    _runs: list[tuple[int, int]]
    _source: str

    def chunks(self) -> Iterator[SweepData]:
        """The sweep in order, CHUNK rows at a time (poses numbered over the whole bag)."""
        return sweep_chunks(self._done, self._runs, self._source, self.topics.mag is not None)


@contextmanager
def stream_rosbag(
    path: str | Path,
    imu_topic: str | None = None,
    mag_topic: str | None = None,
    temp_topic: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Iterator[StreamedBag]:
    """The bag's IMU (and magnetometer, thermometer) as a sweep without a rig, in bounded
    memory: the bag is read once into spool files in a temporary folder, which the rows are
    then read from. A topic not named is taken when it is the only one of its type.
    `progress(read, total)` is called every ~1 % of the messages read."""
    bag = bag_paths(path)
    with tempfile.TemporaryDirectory(prefix="imulab-bag-") as folder:
        spools = {
            name: Spool(Path(folder) / f"{name}.rec", width)
            for name, width in (("imu", 7), ("mag", 3), ("temp", 1))
        }
        try:
            with open_bag(bag) as source:
                topics = source.topics
                chosen = Topics(
                    imu=_choose(topics, IMU_TYPE, imu_topic, "IMU", "--imu-topic", bag) or "",
                    mag=_choose(topics, MAG_TYPE, mag_topic, "magnetometer", "--mag-topic", bag),
                    temp=_choose(topics, TEMP_TYPE, temp_topic, "temperature", "--temp-topic", bag),
                    available=topics,
                )
                _spool(source, chosen, bag, spools, progress)
        except BAG_ERRORS as exc:
            raise RosbagError(
                f"{bag} cannot be read as a ROS bag (truncated or damaged?): {exc}"
            ) from None
        finally:
            for spool in spools.values():
                spool.close()
        notes = source.notes
        done = _finish(spools, chosen, str(path), Path(folder) / "samples.rec", notes)
        runs = pose_runs(done)
        yield StreamedBag(chosen, notes, done.count, len(runs), done, runs, str(path))


def read_rosbag(
    path: str | Path,
    imu_topic: str | None = None,
    mag_topic: str | None = None,
    temp_topic: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> ImportedBag:
    """The bag as one SweepData in memory (for a bag that fits; `stream_rosbag` for one
    that need not)."""
    with stream_rosbag(path, imu_topic, mag_topic, temp_topic, progress) as streamed:
        parts = list(streamed.chunks())
    joined = {
        f.name: np.concatenate([getattr(p, f.name) for p in parts])
        for f in fields(SweepData)
        if isinstance(getattr(parts[0], f.name), np.ndarray)
    }
    data = SweepData(**joined, source=str(path))
    return ImportedBag(data, streamed.topics, streamed.notes)


def _spool(
    source: BagSource,
    chosen: Topics,
    bag: Path,
    spools: dict[str, Spool],
    progress: Callable[[int, int], None] | None,
) -> None:
    """Every chosen message decoded once and appended, as its few numbers, to its spool."""
    names = [n for n in (chosen.imu, chosen.mag, chosen.temp) if n]
    total = sum(t.count for t in chosen.available if t.name in names)
    step = max(total // 100, 1)
    imu, mag, temp = spools["imu"], spools["mag"], spools["temp"]
    for n, (topic, bag_ns, msg) in enumerate(_checked(source.messages(names), bag), start=1):
        if topic == chosen.imu:
            a, w = msg.linear_acceleration, msg.angular_velocity
            no_gyro = float(msg.angular_velocity_covariance[0] == -1.0)
            imu.add(_stamp_ns(msg), bag_ns, (a.x, a.y, a.z, w.x, w.y, w.z, no_gyro))
        elif topic == chosen.mag:
            f = msg.magnetic_field
            mag.add(_stamp_ns(msg), bag_ns, (f.x, f.y, f.z))
        else:
            temp.add(_stamp_ns(msg), bag_ns, (msg.temperature,))
        if progress is not None and (n % step == 0 or n == total):
            progress(n, total)
    if len(imu) < 2:
        raise RosbagError(f"{bag}: {chosen.imu} holds {len(imu)} message(s); a capture needs more")


def _finish(
    spools: dict[str, Spool], chosen: Topics, source: str, path: Path, notes: list[str]
) -> Finished:
    """The clock chosen, the other topics checked and matched: the finished samples."""
    imu = spools["imu"]
    notes.append(f"IMU from {chosen.imu} ({len(imu)} samples)")
    others = {k: spools[k] for k, name in (("mag", chosen.mag), ("temp", chosen.temp)) if name}
    for key, spool in others.items():
        if len(spool) == 0:
            raise RosbagError(f"{source}: {getattr(chosen, key)} holds no messages")
    problems = {chosen.imu: imu.header.problem(strictly=True)}
    for key, spool in others.items():
        problems[getattr(chosen, key)] = spool.header.problem(strictly=False)
    bad = {name: why for name, why in problems.items() if why is not None}
    if bad:
        said = "; ".join(f"{name}'s are {why}" for name, why in bad.items())
        notes.append(f"header stamps not used ({said}): timed by the bag's receive times")
    else:
        notes.append("timed by the messages' header stamps")
    stats = imu.stats(header=not bad)
    try:
        grid, timing = uniform_grid(stats)
    except ValueError as exc:
        raise RosbagError(f"{source}: {exc}") from None
    notes += [timing] if timing else []
    clock = Clock(header=not bad, first_ns=stats.first, grid=grid)
    if "mag" in others:
        _check_field(others["mag"], chosen.mag or "")
    slack = slack_s(imu, clock) if others else 0.0
    spans = {}
    for key, spool in others.items():
        times = spool.stats(clock.header)
        spans[key] = (
            (times.first - clock.first_ns) / 1e9 - slack,
            (times.last - clock.first_ns) / 1e9 + slack,
        )
    done, dropped = finish_samples(imu, others, clock, spans, path)
    words = {"mag": "magnetometer", "temp": "thermometer"}
    for key, n in dropped.items():
        topic = getattr(chosen, key)
        if n == len(imu):
            raise RosbagError(
                f"{topic}: the {words[key]}'s samples do not overlap the IMU's in time"
            )
        if n:
            notes.append(f"{n} IMU samples outside {topic}'s span dropped")
    if not done.gyro:
        notes.append("the IMU reports no angular velocity (covariance −1): gyroscope empty")
    for key, what in (("mag", "magnetometer"), ("temp", "temperature")):
        if key in others:
            topic, n = getattr(chosen, key), len(others[key])
            notes.append(f"{what} from {topic} ({n} samples, matched by time)")
    return done


def _check_field(mag: Spool, topic: str) -> None:
    """A field whose median norm is no Earth field in tesla is refused (gauss, milligauss
    or µT written where ROS wants tesla)."""
    norm = median_norm(mag, TESLA_TO_UT)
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
