"""Our ROS 1 bag reader (issue 28: memory flat on a multi-hour bag): it reads what rosbags'
own reader reads, from plain, bz2 and lz4 chunks; a bag cut off or damaged inside a chunk gets
one line and exit 2; a bag whose index was never written is read up to its last whole chunk."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np
import pytest
from rosbags.rosbag1 import Reader

from imulab.cli import main
from imulab.data.sweep_csv import SweepData
from imulab.interop.rosbag import read_rosbag
from imulab.interop.rosbag1 import Ros1Bag

from .test_rosbag import _one_error_line, static_capture, write_bag

CHUNK_BYTES = 32 << 10  # ~70 IMU and magnetometer messages a chunk: 1 500 samples in ~40


@pytest.fixture(scope="module")
def capture() -> SweepData:
    return static_capture(1500)


def test_it_reads_the_messages_rosbags_reads(capture: SweepData, tmp_path: Path) -> None:
    source = write_bag(capture, tmp_path, "ros1", compression="lz4", chunk_bytes=CHUNK_BYTES)
    with Reader(source) as theirs:
        expected = [(c.topic, c.msgtype, t, bytes(raw)) for c, t, raw in theirs.messages()]
    with Ros1Bag(source) as ours:
        assert len(ours.chunks) > 20 and ours.indexed
        got = [(c.topic, c.msgtype, t, bytes(raw)) for c, t, raw in ours.messages(ours.connections)]
        assert {c.topic for c in ours.connections.values()} == {"/imu/data_raw", "/imu/mag"}
    assert len(got) == 2 * len(capture) and got == expected


@pytest.mark.parametrize("compression", ["bz2", "lz4"])
def test_compressed_chunks_import_as_plain_ones(
    compression: Literal["bz2", "lz4"], capture: SweepData, tmp_path: Path
) -> None:
    plain = read_rosbag(write_bag(capture, tmp_path / "a", "ros1", chunk_bytes=CHUNK_BYTES))
    packed = write_bag(
        capture, tmp_path / "b", "ros1", compression=compression, chunk_bytes=CHUNK_BYTES
    )
    assert f"compression={compression}".encode() in packed.read_bytes()
    got = read_rosbag(packed)
    assert got.notes == plain.notes and len(got.data) == len(capture)
    for column in ("t", "acc_g", "gyro_dps", "mag_uT"):
        np.testing.assert_array_equal(getattr(got.data, column), getattr(plain.data, column))
    np.testing.assert_allclose(got.data.acc_g, capture.acc_g, rtol=1e-12)


def test_a_bag_cut_or_damaged_inside_a_chunk_gets_one_line_and_exit_2(
    capture: SweepData, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    source = write_bag(capture, tmp_path, "ros1", compression="bz2", chunk_bytes=CHUNK_BYTES)
    with Ros1Bag(source) as bag:
        at = bag.chunks[3].pos + 200  # inside the fourth chunk's bz2 stream
    content = source.read_bytes()
    out = str(tmp_path / "o.csv")
    cut = tmp_path / "cut.bag"
    cut.write_bytes(content[:at])
    assert main(["import", "rosbag", str(cut), "--out", out]) == 2
    _one_error_line(capsys, "truncated or damaged", "index")
    damaged = tmp_path / "damaged.bag"  # its index whole, a chunk's bytes overwritten
    damaged.write_bytes(content[:at] + bytes(64) + content[at + 64 :])
    assert main(["import", "rosbag", str(damaged), "--out", out]) == 2
    _one_error_line(capsys, "truncated or damaged", "bz2 chunk", "does not decompress")
    size = content.index(b"size=", at - 200) + len(b"size=")  # the size the chunk states
    inflated = tmp_path / "inflated.bag"  # unpacks past it: never read past it
    inflated.write_bytes(content[:size] + (1000).to_bytes(4, "little") + content[size + 4 :])
    assert main(["import", "rosbag", str(inflated), "--out", out]) == 2
    _one_error_line(capsys, "truncated or damaged", "does not unpack to its size (1000 bytes)")
    assert not Path(out).exists()


def test_a_bag_without_its_index_is_read_up_to_its_last_whole_chunk(
    capture: SweepData, tmp_path: Path
) -> None:
    # as a recording killed mid-chunk leaves it: index_pos 0, no index, a chunk cut off
    source = write_bag(capture, tmp_path, "ros1", chunk_bytes=CHUNK_BYTES)
    whole = read_rosbag(source)
    with Ros1Bag(source) as bag:
        imu = next(c.id for c in bag.connections.values() if c.topic == "/imu/data_raw")
        kept = sum(chunk.counts.get(imu, 0) for chunk in bag.chunks[:-3])
        cut = bag.chunks[-3].pos + 100
    content = bytearray(source.read_bytes())
    field = content.index(b"index_pos=") + len(b"index_pos=")
    content[field : field + 8] = bytes(8)
    source.write_bytes(bytes(content[:cut]))
    part = read_rosbag(source)
    with Ros1Bag(source) as bag:
        assert not bag.indexed and bag.tail_bytes == 100
    assert any("no index" in n and "last 100 bytes" in n for n in part.notes), part.notes
    # or the chunk left open, its data length still 0 as rosbag record first writes it
    start = cut - 100
    data_len = start + 4 + int.from_bytes(content[start : start + 4], "little")
    content[data_len : data_len + 4] = bytes(4)
    source.write_bytes(bytes(content))
    left_open = read_rosbag(source)
    with Ros1Bag(source) as bag:
        assert bag.tail_bytes == len(content) - start
    np.testing.assert_array_equal(left_open.data.acc_g, part.data.acc_g)
    n = len(part.data)
    assert 0.8 * len(capture) < kept - 2 <= n <= kept  # an IMU sample past the field may go
    for column in ("t", "acc_g", "gyro_dps"):
        np.testing.assert_array_equal(getattr(part.data, column), getattr(whole.data, column)[:n])
    # the last IMU sample's field may lie past the cut: it is matched from the one before
    np.testing.assert_array_equal(part.data.mag_uT[:-1], whole.data.mag_uT[: n - 1])
