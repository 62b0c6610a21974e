"""A bag opened by the reader for its kind, as the import needs it: its topics (type, count,
rate), and its chosen topics' messages decoded, one at a time.

ROS 2 bags (a folder: sqlite3, mcap) are read by rosbags' AnyReader, which holds one storage
chunk. ROS 1 `.bag` files by our own reader (`rosbag1`), which holds one chunk where rosbags'
ROS 1 reader holds an index entry a message (~170 B); rosbags' typestore decodes them.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import Connection
from rosbags.rosbag2 import ReaderError as Ros2ReaderError
from rosbags.serde import SerdeError
from rosbags.typesys import TypesysError

from imulab.interop.rosbag1 import Ros1Bag, Ros1BagError, decoder

# What can go wrong inside a damaged bag: ours and rosbags' own errors, and those its
# storages raise before rosbags wraps them (a cut-off sqlite page, an mcap record past the end).
BAG_ERRORS: tuple[type[Exception], ...] = (
    AnyReaderError,
    Ros1BagError,
    Ros2ReaderError,
    SerdeError,
    TypesysError,
    struct.error,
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


@dataclass(frozen=True)
class TopicInfo:
    """One topic of the bag: its message type (ROS 2 spelling), count and mean rate."""

    name: str
    msgtype: str
    count: int
    rate_hz: float

    def words(self) -> str:
        return f"{self.name} ({self.msgtype}, {self.count} messages, ≈{self.rate_hz:.4g} Hz)"


def list_topics(reader: AnyReader) -> list[TopicInfo]:
    """Every topic with its type, count and mean rate over the bag's span."""
    span_s = max(reader.duration, 1) / 1e9
    return [
        TopicInfo(name, info.msgtype or "?", info.msgcount, max(info.msgcount - 1, 0) / span_s)
        for name, info in reader.topics.items()
    ]


Messages = Callable[[list[str]], Iterator[tuple[str, int, Any]]]


@dataclass(frozen=True)
class BagSource:
    """An open bag: its topics, and `messages(topics)` giving (topic, bag time in ns since
    the epoch, decoded message) for those topics; `notes` on how it was read."""

    topics: list[TopicInfo]
    messages: Messages
    notes: list[str]


@contextmanager
def open_bag(bag: Path) -> Iterator[BagSource]:
    """The bag opened by the reader for its kind: ours for a ROS 1 `.bag` file, rosbags'
    for a ROS 2 bag's folder."""
    if not bag.is_file():
        with AnyReader([bag]) as reader:

            def ros2(names: list[str]) -> Iterator[tuple[str, int, Any]]:
                conns: list[Connection] = [c for c in reader.connections if c.topic in names]
                for conn, bag_ns, raw in reader.messages(connections=conns):
                    yield conn.topic, bag_ns, reader.deserialize(raw, conn.msgtype)

            yield BagSource(list_topics(reader), ros2, [])
        return
    with Ros1Bag(bag) as ros1:

        def ros1_messages(names: list[str]) -> Iterator[tuple[str, int, Any]]:
            ids = [c.id for c in ros1.connections.values() if c.topic in names]
            decode = decoder(ros1.connections[i] for i in ids)
            for conn, bag_ns, raw in ros1.messages(ids):
                yield conn.topic, bag_ns, decode(raw, conn.msgtype)

        notes = []
        if not ros1.indexed:
            left = f"; its last {ros1.tail_bytes} bytes, no complete chunk, left out"
            notes.append(
                "the bag has no index (its recording did not end cleanly?): read chunk by "
                f"chunk{left if ros1.tail_bytes else ''}"
            )
        yield BagSource(_ros1_topics(ros1), ros1_messages, notes)


def _ros1_topics(ros1: Ros1Bag) -> list[TopicInfo]:
    """Every topic of a ROS 1 bag, with its type, count and mean rate (from the chunks)."""
    counts: dict[str, int] = {}
    types: dict[str, str] = {}
    for chunk in ros1.chunks:
        for cid, n in chunk.counts.items():
            conn = ros1.connections.get(cid)
            if conn is not None:
                counts[conn.topic] = counts.get(conn.topic, 0) + n
                types.setdefault(conn.topic, conn.msgtype)
    for conn in ros1.connections.values():
        counts.setdefault(conn.topic, 0)
        types.setdefault(conn.topic, conn.msgtype)
    start = min((c.start_ns for c in ros1.chunks), default=0)
    span_s = max(max((c.end_ns for c in ros1.chunks), default=0) - start, 1) / 1e9
    return [TopicInfo(t, types[t], n, max(n - 1, 0) / span_s) for t, n in counts.items()]
