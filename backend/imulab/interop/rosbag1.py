"""A streaming reader of ROS 1 bags (format 2.0), in memory bounded by one chunk.

rosbags' ROS 1 reader builds an index entry for every message when it opens a bag (~170 B a
message: ~550 MB for 3 h of IMU, magnetometer and thermometer at 100 Hz); this one holds the
bag's connections and one entry per chunk (its byte offset, time span and per-connection
counts, from the chunk info records at the end of the file) and reads the messages one chunk
at a time. Only the container is read here; messages are decoded by rosbags' typestore
(`decoder`).

The format (wiki.ros.org/Bags/Format/2.0): a `#ROSBAG V2.0` line, then records
`<u32 header_len><header><u32 data_len><data>`, a header being `<u32 len><name>=<value>`
fields, one of them `op`. Times are `<u32 sec><u32 nsec>`, integers little-endian.

Order: chunks in file order, each chunk's messages sorted by receive time (stable). A bag
whose index was never written (a recording that did not end cleanly: `index_pos` 0) is
scanned chunk by chunk instead, and its last bytes that hold no complete record are left out
(`tail_bytes`). A bag that is cut off or damaged otherwise raises Ros1BagError.
"""

from __future__ import annotations

import bz2
import struct
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import lz4.frame  # type: ignore[import-untyped]
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.msg import normalize_msgtype
from rosbags.typesys.store import Typestore

MAGIC = b"#ROSBAG V2.0\n"
OP_MESSAGE, OP_BAG_HEADER, OP_INDEX, OP_CHUNK, OP_CHUNK_INFO, OP_CONNECTION = 2, 3, 4, 5, 6, 7
Fields = dict[str, bytes]


class Ros1BagError(ValueError):
    """A ROS 1 bag that is cut off, damaged or not of format 2.0; the message says where."""


@dataclass(frozen=True)
class Connection:
    """One connection (a publisher's topic) of the bag; `msgtype` in ROS 2 spelling
    (`sensor_msgs/msg/Imu`), `msgdef` the full text ROS 1 stores with it."""

    id: int
    topic: str
    msgtype: str
    md5sum: str
    msgdef: str


@dataclass(frozen=True)
class Chunk:
    """Where a chunk record starts (bytes from the file's start), its messages' receive
    times (ns since the epoch) and how many messages each connection id has in it."""

    pos: int
    start_ns: int
    end_ns: int
    counts: dict[int, int]


def _u32(value: bytes) -> int:
    return int(struct.unpack("<I", value)[0])


def _time_ns(value: bytes) -> int:
    sec, nsec = struct.unpack("<II", value)
    return int(sec) * 1_000_000_000 + int(nsec)


def _fields(header: bytes | memoryview) -> Fields:
    """A record header's `name=value` fields."""
    fields: Fields = {}
    pos = 0
    while pos < len(header):
        if pos + 4 > len(header):
            raise Ros1BagError("a record header ends inside a field's length")
        (size,) = struct.unpack_from("<I", header, pos)
        field = bytes(header[pos + 4 : pos + 4 + size])
        if len(field) < size or b"=" not in field:
            raise Ros1BagError("a record header holds a field cut off or without '='")
        name, _, value = field.partition(b"=")
        fields[name.decode("ascii", "replace")] = value
        pos += 4 + size
    return fields


def _get(fields: Fields, name: str, size: int | None = None) -> bytes:
    """A field that must be there (of `size` bytes where given)."""
    value = fields.get(name)
    if value is None or (size is not None and len(value) != size):
        raise Ros1BagError(f"a record (op {fields.get('op', b'?')!r}) lacks a valid {name!r}")
    return value


def _op(fields: Fields) -> int:
    return _get(fields, "op", 1)[0]


def _records(buf: bytes) -> Iterator[tuple[Fields, memoryview]]:
    """The records of a chunk's uncompressed data, in order."""
    view, pos = memoryview(buf), 0
    while pos < len(view):
        if pos + 4 > len(view):
            raise Ros1BagError("a chunk ends inside a record")
        (hlen,) = struct.unpack_from("<I", view, pos)
        dpos = pos + 4 + hlen
        if dpos + 4 > len(view):
            raise Ros1BagError("a chunk ends inside a record")
        (dlen,) = struct.unpack_from("<I", view, dpos)
        end = dpos + 4 + dlen
        if end > len(view):
            raise Ros1BagError("a chunk ends inside a record")
        yield _fields(view[pos + 4 : dpos]), view[dpos + 4 : end]
        pos = end


def _connection(fields: Fields, data: bytes | memoryview) -> Connection:
    info = _fields(data)
    return Connection(
        id=_u32(_get(fields, "conn", 4)),
        topic=_get(fields, "topic").decode(),
        msgtype=normalize_msgtype(_get(info, "type").decode()),
        md5sum=_get(info, "md5sum").decode(),
        msgdef=info.get("message_definition", b"").decode(),
    )


DECOMPRESSORS: dict[str, Callable[[], Any]] = {
    "bz2": bz2.BZ2Decompressor,
    "lz4": lz4.frame.LZ4FrameDecompressor,
}


def _unpack(fields: Fields, data: bytes, pos: int) -> bytes:
    """A chunk record's uncompressed data, of its stated size: never unpacked past it (a
    damaged or hostile chunk cannot inflate without bound)."""
    how, size = _get(fields, "compression").decode(), _u32(_get(fields, "size", 4))
    if how == "none":
        out, complete = data, True
    elif how in DECOMPRESSORS:
        stream = DECOMPRESSORS[how]()
        try:
            out = stream.decompress(data, max_length=size)
        except (OSError, ValueError, RuntimeError, EOFError) as exc:
            raise Ros1BagError(
                f"the {how} chunk at byte {pos} does not decompress: {exc}"
            ) from None
        complete = bool(stream.eof)
    else:
        raise Ros1BagError(f"the chunk at byte {pos} is compressed by {how!r} (not none/bz2/lz4)")
    if len(out) != size or not complete:
        raise Ros1BagError(f"the chunk at byte {pos} does not unpack to its size ({size} bytes)")
    return bytes(out)


class Ros1Bag:
    """An open ROS 1 bag: `connections` by id, `chunks` in file order, `tail_bytes` left
    out of an unindexed bag; `messages()` reads the chosen connections' messages."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.size = self.path.stat().st_size  # bytes
        self.connections: dict[int, Connection] = {}
        self.chunks: list[Chunk] = []
        self.indexed = True
        self.tail_bytes = 0
        self._file = self.path.open("rb")
        try:
            self._open()
        except BaseException:
            self._file.close()
            raise

    def __enter__(self) -> Ros1Bag:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self._file.close()

    def _exact(self, size: int) -> bytes:
        pos = self._file.tell()
        if pos + size > self.size:
            raise Ros1BagError(f"a record at byte {pos} runs past the end ({self.size} bytes)")
        return self._file.read(size)

    def _record(self) -> tuple[Fields, bytes]:
        """The record at the file's position, read whole."""
        header = self._exact(_u32(self._exact(4)))
        return _fields(header), self._exact(_u32(self._exact(4)))

    def _open(self) -> None:
        if self._file.read(len(MAGIC)) != MAGIC:
            raise Ros1BagError("no '#ROSBAG V2.0' line: not a ROS 1 bag of format 2.0")
        fields, _ = self._record()
        if _op(fields) != OP_BAG_HEADER:
            raise Ros1BagError("its first record is not the bag header")
        index_pos = struct.unpack("<Q", _get(fields, "index_pos", 8))[0]
        conns, chunks = _u32(_get(fields, "conn_count", 4)), _u32(_get(fields, "chunk_count", 4))
        if index_pos == 0:
            self.indexed = False
            self._scan()
            return
        if index_pos >= self.size:
            raise Ros1BagError(f"its index (at byte {index_pos}) lies past its end")
        self._file.seek(index_pos)
        while self._file.tell() < self.size:
            fields, data = self._record()
            if _op(fields) == OP_CONNECTION:
                conn = _connection(fields, data)
                self.connections[conn.id] = conn
            elif _op(fields) == OP_CHUNK_INFO:
                if len(data) % 8:
                    raise Ros1BagError("a chunk info record's counts are cut off")
                pairs = struct.iter_unpack("<II", data)
                self.chunks.append(
                    Chunk(
                        pos=struct.unpack("<Q", _get(fields, "chunk_pos", 8))[0],
                        start_ns=_time_ns(_get(fields, "start_time", 8)),
                        end_ns=_time_ns(_get(fields, "end_time", 8)),
                        counts=dict(pairs),
                    )
                )
        if (len(self.connections), len(self.chunks)) != (conns, chunks):
            raise Ros1BagError(
                f"its index holds {len(self.connections)} connections and {len(self.chunks)} "
                f"chunks, its header says {conns} and {chunks}"
            )
        self.chunks.sort(key=lambda c: c.pos)

    def _scan(self) -> None:
        """An unindexed bag's connections and chunks, read chunk by chunk; the bytes from
        the first record cut off, or the chunk left empty (rosbag record writes a chunk's
        sizes when it closes the chunk), are left out."""
        while (pos := self._file.tell()) < self.size:
            try:
                fields, data = self._record()
                if _op(fields) == OP_CONNECTION:
                    conn = _connection(fields, data)
                    self.connections[conn.id] = conn
                if _op(fields) != OP_CHUNK:
                    continue
                if not data:
                    raise Ros1BagError(f"the chunk at byte {pos} was never closed")
                counts: dict[int, int] = {}
                times: list[int] = []
                for inner, body in _records(_unpack(fields, data, pos)):
                    if _op(inner) == OP_CONNECTION:
                        conn = _connection(inner, body)
                        self.connections.setdefault(conn.id, conn)
                    elif _op(inner) == OP_MESSAGE:
                        cid = _u32(_get(inner, "conn", 4))
                        counts[cid] = counts.get(cid, 0) + 1
                        times.append(_time_ns(_get(inner, "time", 8)))
            except Ros1BagError:
                self.tail_bytes = self.size - pos
                return
            if times:
                self.chunks.append(Chunk(pos, min(times), max(times), counts))

    def messages(self, ids: Iterable[int]) -> Iterator[tuple[Connection, int, memoryview]]:
        """(connection, receive time in ns since the epoch, serialized message) of the
        connections `ids`, a chunk at a time: chunks in file order, each sorted by time."""
        wanted = set(ids)
        for chunk in self.chunks:
            if wanted.isdisjoint(chunk.counts):
                continue
            self._file.seek(chunk.pos)
            fields, data = self._record()
            if _op(fields) != OP_CHUNK:
                raise Ros1BagError(f"the index points at byte {chunk.pos}, which is no chunk")
            found = []
            for inner, body in _records(_unpack(fields, data, chunk.pos)):
                if _op(inner) == OP_MESSAGE:
                    cid = _u32(_get(inner, "conn", 4))
                    if cid in wanted:
                        found.append((_time_ns(_get(inner, "time", 8)), cid, body))
            found.sort(key=lambda m: m[0])
            for time_ns, cid, body in found:
                if cid not in self.connections:
                    raise Ros1BagError(f"a message of connection {cid}, which the bag lacks")
                yield self.connections[cid], time_ns, body


def decoder(connections: Iterable[Connection]) -> Callable[[memoryview, str], Any]:
    """`decode(raw, msgtype)` by rosbags' typestore, its types taken from the definitions
    the bag stores (ROS Noetic's where a connection stores none), checked by their md5sum."""
    conns = list(connections)
    types: dict[str, Any] = {}
    for conn in conns:
        if conn.msgdef.strip():
            types.update(get_types_from_msg(conn.msgdef, conn.msgtype))
        else:
            types.update(get_typestore(Stores.ROS1_NOETIC).fielddefs)
    store: Typestore = get_typestore(Stores.EMPTY)
    store.register(types)
    for conn in conns:
        if store.generate_msgdef(conn.msgtype)[1] != conn.md5sum:
            raise Ros1BagError(f"{conn.topic}: its {conn.msgtype} definition fails its md5sum")
    return lambda raw, msgtype: store.deserialize_ros1(raw, msgtype)
