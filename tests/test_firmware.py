"""The Teensy sketch, built on the host (g++ against a minimal Arduino core, tests/firmware/)
and run against simulated devices: what it sends is what imulab's reader parses — framing,
checksum, the mean of the 1 kHz readings since the previous line, micros() wrapping."""

from __future__ import annotations

import os
import pty
import shutil
import subprocess
import threading
from pathlib import Path

import numpy as np
import pytest

from imulab.devices.imu_format import ACC_LSB_PER_G, GYRO_LSB_PER_DPS
from imulab.devices.imu_protocol import WRAP_US, decode
from imulab.devices.imu_serial import SerialImu

from .conftest import REPO

# Its module-scoped fixtures are built once: all its tests on one worker.
pytestmark = pytest.mark.xdist_group("firmware")

SKETCH = REPO / "firmware" / "imulab_imu"
HARNESS = Path(__file__).parent / "firmware"
SECONDS = 1.0
START_US = WRAP_US - 400_000  # micros() wraps 0.4 s into the run


def accel(k: int, axis: int) -> int:  # host_main.cpp's sequences
    return (k * 37 + axis * 1000) % 4001 - 2000


def gyro(k: int, axis: int) -> int:
    return -((k * 13 + axis * 7) % 301)


def rounded_mean(values: list[int]) -> int:
    """The sketch's mean: to the nearest count, half away from zero (C's integer division)."""
    s, n = sum(values), len(values)
    return (s + n // 2) // n if s >= 0 else -((-s + n // 2) // n)


@pytest.fixture(scope="module")
def firmware_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[bytes, list[int]]:
    """(the bytes the sketch sent on Serial1, the count of readings before each line)."""
    gxx = shutil.which("g++")
    assert gxx is not None, "g++ is part of the lab machine's toolchain"
    exe = tmp_path_factory.mktemp("firmware") / "imulab_imu"
    subprocess.run(
        [
            gxx,
            "-std=c++17",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-I",
            str(HARNESS),
            "-I",
            str(SKETCH),
            "-o",
            str(exe),
            str(HARNESS / "host_main.cpp"),
        ],
        check=True,
        capture_output=True,
        text=True,
    )
    done = subprocess.run(
        [str(exe), str(SECONDS), str(START_US)], check=True, capture_output=True, timeout=60
    )
    reads = [int(line.split()[1]) for line in done.stderr.decode().splitlines()]
    return done.stdout, reads


def test_every_line_is_framed_checksummed_and_carries_the_mean_since_the_last(
    firmware_run: tuple[bytes, list[int]],
) -> None:
    stream, reads = firmware_run
    lines = stream.split(b"\r\n")
    assert lines[-1] == b"" and len(lines) - 1 == len(reads)
    assert 60 <= len(reads) <= 70  # the 57600-baud link's ~68 lines a second
    before = 0
    for i, (raw, upto) in enumerate(zip(lines[:-1], reads, strict=True)):
        line = decode(raw)  # framing and checksum, as the reader checks them
        ks = range(before, upto)
        # about 14.7 readings at 1 kHz between lines (the first goes after the first reading)
        assert i == 0 or 10 <= len(ks) <= 20
        assert line.acc == tuple(rounded_mean([accel(k, a) for k in ks]) for a in range(3))
        assert line.gyro == tuple(rounded_mean([gyro(k, a) for k in ks]) for a in range(3))
        assert line.temp == 1234
        before = upto
    assert max(len(line) for line in lines) <= 90  # what availableForWrite waits for


def test_the_reader_takes_the_sketchs_stream_across_the_micros_wrap(
    firmware_run: tuple[bytes, list[int]],
) -> None:
    stream, reads = firmware_run
    master, slave = pty.openpty()
    imu = SerialImu(os.ttyname(slave), 57600, 57600 / 850)  # raw mode before any byte
    writer = threading.Thread(target=os.write, args=(master, stream), daemon=True)
    writer.start()
    try:
        samples = [imu.read() for _ in reads]
    finally:
        imu.close()
        os.close(master)
        os.close(slave)
    t = np.array([s.t_s for s in samples])
    # unwrapped: time goes on past 2³² µs, a line every 14.7 ms (the link's pace)
    np.testing.assert_allclose(np.diff(t), 0.0147, atol=0.0011)
    assert imu.corrupt_lines == 0 and imu.dropped_lines == 0
    first = decode(stream.split(b"\r\n")[0])
    assert samples[0].acc_g[0] == pytest.approx(first.acc[0] / ACC_LSB_PER_G)
    assert samples[0].gyro_dps[2] == pytest.approx(first.gyro[2] / GYRO_LSB_PER_DPS)
