"""ROS bags in (issue 28): ROS 1 and ROS 2 (sqlite3, mcap) bags written with rosbags' writer
from simulated captures import to the same sweep CSV the capture's own CSV is, so `noise`
gives the same figures and `fit --method ellipsoid` the same calibration; bad bags get one
line and exit 2."""

from __future__ import annotations

import json
import tracemalloc
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Ros2Writer
from rosbags.typesys import Stores, get_typestore

from imulab.calibration.contract import Calibration, load_calibration
from imulab.calibration.static_detection import label_poses
from imulab.cli import main
from imulab.data.sweep_csv import (
    SweepData,
    read_sweep_csv,
    write_sweep_csv,
)
from imulab.devices.sim.error_model import ImuErrorModel
from imulab.devices.sim.handheld import handheld_capture
from imulab.interop.rosbag import read_rosbag
from imulab.interop.units import G_MPS2
from imulab.rig.config import RigConfig

from .test_noise import record_static

# Its module-scoped fixtures are built once: all its tests on one worker.
pytestmark = pytest.mark.xdist_group("rosbag")

Kind = Literal["ros1", "sqlite3", "mcap"]
KINDS: tuple[Kind, ...] = ("ros1", "sqlite3", "mcap")
EPOCH_NS = 1_734_000_000 * 10**9  # the stamps of a bag recorded in December 2024
ROS1 = get_typestore(Stores.ROS1_NOETIC)
ROS2 = get_typestore(Stores.ROS2_HUMBLE)


def write_bag(
    data: SweepData,
    folder: Path,
    kind: Kind,
    *,
    stamps: Literal["header", "zero", "coarse"] = "header",  # coarse: at 50 ms, repeating
    field_scale: float = 1e-6,  # µT → T; 1e-2 writes gauss by mistake
    imu_topic: str = "/imu/data_raw",
    extra_imu_topic: str | None = None,
    with_imu: bool = True,
    mag_every: int = 1,  # the magnetometer on every k-th IMU sample …
    mag_delay_ns: int = 0,  # … stamped this much later
    compression: Literal["none", "bz2", "lz4"] = "none",  # ROS 1 only: its chunks'
    chunk_bytes: int | None = None,  # ROS 1 only: a chunk's size (rosbags': 1 MiB)
) -> Path:
    """The capture as a bag of sensor_msgs/Imu, MagneticField and (where the capture has a
    temperature) Temperature messages, each stamped EPOCH + t; returns what to import."""
    ts = ROS1 if kind == "ros1" else ROS2
    T, H = ts.types["builtin_interfaces/msg/Time"], ts.types["std_msgs/msg/Header"]
    V, Q = ts.types["geometry_msgs/msg/Vector3"], ts.types["geometry_msgs/msg/Quaternion"]
    Imu, Mag = ts.types["sensor_msgs/msg/Imu"], ts.types["sensor_msgs/msg/MagneticField"]
    Temp = ts.types["sensor_msgs/msg/Temperature"]
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / ("capture.bag" if kind == "ros1" else f"capture-{kind}")
    if kind == "ros1":
        writer: Any = Ros1Writer(path)
        if compression != "none":
            writer.set_compression(Ros1Writer.CompressionFormat[compression.upper()])
        if chunk_bytes is not None:
            writer.chunk_threshold = chunk_bytes
    else:
        plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
        writer = Ros2Writer(path, version=9, storage_plugin=plugin)

    def header(ns: int, frame: str) -> Any:
        stamp_ns = {"header": ns, "zero": 0, "coarse": ns // 50_000_000 * 50_000_000}[stamps]
        sec, nanosec = divmod(stamp_ns, 10**9)
        stamp = T(sec=sec, nanosec=nanosec)
        return H(seq=0, stamp=stamp, frame_id=frame) if kind == "ros1" else H(stamp, frame)

    def serialize(msg: Any) -> bytes:
        if kind == "ros1":
            return bytes(ts.serialize_ros1(msg, msg.__msgtype__))
        return bytes(ts.serialize_cdr(msg, msg.__msgtype__))

    def connect(topic: str, msgtype: str) -> Any:
        return writer.add_connection(topic, msgtype, typestore=ts)

    cov = np.zeros(9)
    no_orientation = np.array([-1.0, *np.zeros(8)])
    with writer:
        imu_topics = [imu_topic] + ([extra_imu_topic] if extra_imu_topic else [])
        imus = [connect(t, Imu.__msgtype__) for t in imu_topics] if with_imu else []
        mag = connect("/imu/mag", Mag.__msgtype__)
        has_temp = bool(np.isfinite(data.temp_c).all())
        temp = connect("/imu/temperature", Temp.__msgtype__) if has_temp else None
        acc = data.acc_g * G_MPS2
        gyro = np.radians(data.gyro_dps)
        field = data.mag_uT * field_scale
        for i, t in enumerate(data.t):
            ns = EPOCH_NS + round(t * 1e9)
            for conn in imus:
                msg = Imu(
                    header(ns, "imu_link"),
                    Q(x=0.0, y=0.0, z=0.0, w=1.0),
                    no_orientation,
                    V(*gyro[i]),
                    cov,
                    V(*acc[i]),
                    cov,
                )
                writer.write(conn, ns, serialize(msg))
            if i % mag_every == 0:
                mag_ns = ns + mag_delay_ns
                msg = Mag(header(mag_ns, "imu_link"), V(*field[i]), cov)
                writer.write(mag, mag_ns, serialize(msg))
            if temp is not None:
                msg = Temp(header(ns, "imu_link"), float(data.temp_c[i]), 0.0)
                writer.write(temp, ns, serialize(msg))
    if kind == "ros1":
        return path
    return path / f"{path.name}.{'mcap' if kind == 'mcap' else 'db3'}"  # its storage file


def without_rig(data: SweepData) -> SweepData:
    """The capture as a ROS user has it: no joints, one mount, poses from still intervals."""
    pose = label_poses(data.t, data.acc_g, data.gyro_dps)
    capture = SweepData.without_rig(data.t, pose, data.acc_g, data.gyro_dps, "csv", data.mag_uT)
    return replace(capture, temp_c=data.temp_c)


@pytest.fixture(scope="module")
def static_csv(rig_config: RigConfig, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """90 s held still on the simulated rig (a noise analysis needs a minute)."""
    folder = tmp_path_factory.mktemp("static")
    data = record_static(rig_config, folder / "rig.csv", minutes=1.5)
    path = folder / "static.csv"
    write_sweep_csv(path, without_rig(data).rows())
    return path


@pytest.fixture(scope="module")
def handheld_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A simulated hand-held sweep: 14 orientations held 3 s, turned in 1.5 s, at 100 Hz,
    the part warming from 25 °C."""
    rng = np.random.default_rng(28)
    cap = handheld_capture(ImuErrorModel.draw(rng), rng, shots=14, hold_s=3.0, move_s=1.5)
    pose = label_poses(cap.t, cap.acc_g, cap.gyro_dps)
    data = SweepData.without_rig(cap.t, pose, cap.acc_g, cap.gyro_dps, "csv", cap.mag_uT)
    data = replace(data, temp_c=25.0 + 0.05 * cap.t)
    path = tmp_path_factory.mktemp("handheld") / "handheld.csv"
    write_sweep_csv(path, data.rows())
    return path


@pytest.fixture(scope="module")
def short(handheld_csv: Path) -> SweepData:
    """The hand-held sweep's first 6 s: enough for the checks that need no fit."""
    data = read_sweep_csv(handheld_csv)
    return data.select(data.t < 6.0)


def ellipsoid_fit(csv: Path) -> Calibration:
    """`imulab fit CSV --method ellipsoid`, read back."""
    out = csv.with_suffix(".cal.json")
    assert main(["fit", str(csv), "--method", "ellipsoid", "--out", str(out)]) == 0
    return load_calibration(out)


@pytest.fixture(scope="module")
def handheld_calibration(handheld_csv: Path) -> Calibration:
    return ellipsoid_fit(handheld_csv)


def imported(csv: Path, kind: Kind, tmp_path: Path, **bag: Any) -> Path:
    """The CSV's capture written as a bag of `kind` and imported back by the CLI."""
    source = write_bag(read_sweep_csv(csv), tmp_path, kind, **bag)
    out = tmp_path / f"{kind}.csv"
    assert main(["import", "rosbag", str(source), "--out", str(out)]) == 0
    return out


def noise_figures(csv: Path, tmp_path: Path) -> dict[str, Any]:
    out = tmp_path / f"{csv.stem}.noise.json"
    assert main(["noise", str(csv), "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    return {k: v for k, v in report.items() if k != "source"}


def assert_same_numbers(a: Any, b: Any, path: str = "") -> None:
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for key in a:
            assert_same_numbers(a[key], b[key], f"{path}.{key}")
    elif isinstance(a, list):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same_numbers(x, y, f"{path}[{i}]")
    elif isinstance(a, float):
        assert b == pytest.approx(a, rel=1e-6, abs=1e-12), path
    else:
        assert a == b, path


@pytest.mark.parametrize("kind", KINDS)
def test_a_static_bag_gives_the_same_noise_figures_as_its_csv(
    kind: Kind, static_csv: Path, tmp_path: Path
) -> None:
    out = imported(static_csv, kind, tmp_path)
    csv, bag = read_sweep_csv(static_csv), read_sweep_csv(out)
    np.testing.assert_allclose(bag.t, csv.t, atol=1e-9)  # the header stamps, to the ns
    np.testing.assert_allclose(bag.acc_g, csv.acc_g, rtol=1e-8)
    np.testing.assert_allclose(bag.mag_uT, csv.mag_uT, rtol=1e-8)
    np.testing.assert_allclose(bag.temp_c, csv.temp_c, rtol=1e-8)
    assert np.isnan(bag.q_deg).all() and (bag.mount == 0).all()
    figures = noise_figures(static_csv, tmp_path)
    assert figures["sensors"]  # the accelerometer's, gyroscope's and magnetometer's
    assert_same_numbers(figures, noise_figures(out, tmp_path))


@pytest.mark.parametrize("kind", KINDS)
def test_a_swept_bag_gives_the_same_ellipsoid_calibration_as_its_csv(
    kind: Kind, handheld_csv: Path, handheld_calibration: Calibration, tmp_path: Path
) -> None:
    out = imported(handheld_csv, kind, tmp_path)
    csv, bag = read_sweep_csv(handheld_csv), read_sweep_csv(out)
    np.testing.assert_array_equal(bag.pose, csv.pose)  # the same still intervals
    np.testing.assert_allclose(bag.gyro_dps, csv.gyro_dps, rtol=1e-8, atol=1e-9)
    from_bag = ellipsoid_fit(out)
    if kind == "mcap":  # and it feeds the fusion: every sample's orientation with its σ
        track = tmp_path / "track.csv"
        cal = str(out.with_suffix(".cal.json"))
        assert main(["orientation", str(out), "--calibration", cal, "--out", str(track)]) == 0
        table = np.loadtxt(track, delimiter=",", skiprows=1)
        assert len(table) == len(bag) and np.isfinite(table[:, 5]).all()
    for sensor in ("accelerometer", "gyroscope", "magnetometer"):
        a, b = getattr(handheld_calibration, sensor), getattr(from_bag, sensor)
        np.testing.assert_allclose(b.bias, a.bias, rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(b.matrix, a.matrix, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize(("stamps", "said"), [("zero", "zero"), ("coarse", "repeated")])
def test_zero_or_repeated_header_stamps_are_said_and_the_bag_time_used(
    stamps: Literal["zero", "coarse"], said: str, short: SweepData, tmp_path: Path
) -> None:
    source = write_bag(short, tmp_path, "mcap", stamps=stamps)
    result = read_rosbag(source)
    assert any("header stamps not used" in n and said in n for n in result.notes), result.notes
    np.testing.assert_allclose(result.data.t, short.t, atol=1e-9)


def test_the_magnetometer_is_matched_to_the_imu_samples_by_time(
    short: SweepData, tmp_path: Path
) -> None:
    # a field that changes linearly, f(t), on every other IMU sample, each stamped 3 ms late:
    # the magnetometer reads g(s) = f(s − 3 ms), and at the IMU's times the import gives that
    def f(t: np.ndarray) -> np.ndarray:
        return np.array([20.0, -5.0, 30.0]) + np.outer(t, [1.0, -2.0, 0.5])

    delay_s = 0.003
    data = replace(short, mag_uT=f(short.t))
    source = write_bag(data, tmp_path, "sqlite3", mag_every=2, mag_delay_ns=3_000_000)
    result = read_rosbag(source)
    got = result.data
    last_s = short.t[(len(short) - 1) // 2 * 2] + delay_s  # the last field sample
    # within a sample period outside the field's span the nearest field is held
    inside = (got.t >= delay_s) & (got.t <= last_s)
    assert inside.sum() >= len(short) - 3
    np.testing.assert_allclose(got.mag_uT[inside], f(got.t[inside] - delay_s), atol=1e-9)
    assert len(got) >= len(short) - 2  # at most the samples past the last field's span
    assert any("matched by time" in n for n in result.notes)


def test_with_no_topic_named_the_only_one_is_taken_and_several_are_listed(
    short: SweepData, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = short
    source = write_bag(data, tmp_path, "ros1", extra_imu_topic="/imu2/data")
    out = tmp_path / "o.csv"
    assert main(["import", "rosbag", str(source), "--out", str(out)]) == 2
    said = capsys.readouterr().err.strip().splitlines()
    assert len(said) == 1 and "several IMU topics" in said[0], said
    assert "/imu/data_raw (sensor_msgs/msg/Imu" in said[0] and "/imu2/data" in said[0]
    assert "--imu-topic" in said[0] and "Hz" in said[0]
    args = ["import", "rosbag", str(source), "--imu-topic", "/imu2/data", "--out", str(out)]
    assert main(args) == 0
    assert "topic /imu/mag (sensor_msgs/msg/MagneticField" in capsys.readouterr().err
    np.testing.assert_allclose(read_sweep_csv(out).mag_uT, data.mag_uT, rtol=1e-8)
    no_mag = [*args[:-2], "--mag-topic", "none", "--out", str(out)]
    assert main(no_mag) == 0
    assert np.isnan(read_sweep_csv(out).mag_uT).all()


def _one_error_line(capsys: pytest.CaptureFixture[str], *words: str) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    errors = [line for line in err if line.startswith("imulab: error:")]
    assert len(errors) == 1 and errors[0] == err[-1], err
    assert all(w in errors[0] for w in words), errors[0]
    return errors[0]


def test_bad_bags_get_one_line_and_exit_2(
    short: SweepData, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = short
    out = str(tmp_path / "o.csv")
    no_imu = write_bag(data, tmp_path / "a", "sqlite3", with_imu=False)
    assert main(["import", "rosbag", str(no_imu), "--out", out]) == 2
    _one_error_line(capsys, "no sensor_msgs/msg/Imu topic", "/imu/mag")

    bag = write_bag(data, tmp_path / "b", "ros1")
    assert main(["import", "rosbag", str(bag), "--imu-topic", "/imu/mag", "--out", out]) == 2
    _one_error_line(capsys, "/imu/mag carries sensor_msgs/msg/MagneticField, not")

    bare = tmp_path / "d" / "copied.mcap"  # a ROS 2 storage file without its metadata.yaml
    bare.parent.mkdir()
    bare.write_bytes(write_bag(data, tmp_path / "e", "mcap").read_bytes())
    assert main(["import", "rosbag", str(bare), "--out", out]) == 2
    _one_error_line(capsys, "metadata.yaml")

    gauss = write_bag(data, tmp_path / "c", "mcap", field_scale=1e-2)
    assert main(["import", "rosbag", str(gauss), "--out", out]) == 2
    _one_error_line(capsys, "written in gauss", "tesla")
    assert not Path(out).exists()


@pytest.mark.parametrize("kind", KINDS)
def test_a_truncated_bag_gets_one_line_and_exit_2(
    kind: Kind, short: SweepData, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    source = write_bag(short, tmp_path, kind)
    content = source.read_bytes()
    source.write_bytes(content[: len(content) // 2])
    assert main(["import", "rosbag", str(source), "--out", str(tmp_path / "o.csv")]) == 2
    _one_error_line(capsys, "truncated or damaged")


def static_capture(n: int, seed: int = 5) -> SweepData:
    """n samples at 100 Hz held level: white noise on gravity, the field and the gyroscope
    (no thermometer)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 100.0
    acc = np.array([0.0, 0.0, 1.0]) + 1e-3 * rng.standard_normal((n, 3))
    gyro = 0.05 * rng.standard_normal((n, 3))
    mag = np.array([20.0, 0.0, -40.0]) + 0.2 * rng.standard_normal((n, 3))
    return SweepData.without_rig(t, np.zeros(n, dtype=np.int64), acc, gyro, "sim", mag)


def small_chunks(monkeypatch: pytest.MonkeyPatch) -> int:
    """The import's chunks, spool buffers and in-memory sorts made small, so a bag of a few
    thousand samples crosses many chunk borders."""
    from imulab.interop import rosbag_spool, rosbag_still, rosbag_stream

    monkeypatch.setattr(rosbag_stream, "CHUNK", 256)
    monkeypatch.setattr(rosbag_spool, "FLUSH", 100)
    monkeypatch.setattr(rosbag_still, "COLLECT", 64)
    return 256


def test_chunk_borders_change_nothing(
    monkeypatch: pytest.MonkeyPatch, handheld_csv: Path, tmp_path: Path
) -> None:
    # the hand-held sweep (6 150 samples, 14 still intervals), its field on every third
    # sample 2 ms late, read whole and in 256-sample chunks: the same rows, poses and
    # magnetometer matching included
    csv = read_sweep_csv(handheld_csv)
    source = write_bag(csv, tmp_path, "mcap", mag_every=3, mag_delay_ns=2_000_000)
    whole = read_rosbag(source)
    chunk = small_chunks(monkeypatch)
    chunked = read_rosbag(source)
    assert len(csv) > 20 * chunk and chunked.notes == whole.notes
    np.testing.assert_array_equal(chunked.data.pose, whole.data.pose)
    assert len(set(whole.data.pose[whole.data.pose >= 0])) == 14
    for column in ("t", "acc_g", "gyro_dps", "mag_uT", "temp_c"):
        np.testing.assert_array_equal(getattr(chunked.data, column), getattr(whole.data, column))


@pytest.mark.parametrize("gyro", [True, False])
def test_the_streaming_still_detection_finds_label_poses_poses(
    gyro: bool, monkeypatch: pytest.MonkeyPatch, handheld_csv: Path, tmp_path: Path
) -> None:
    # one rule (static_detection's), two ways to run it: on arrays in memory, and over a
    # spool of samples a 256-sample chunk at a time
    from imulab.interop.rosbag_still import labels
    from imulab.interop.rosbag_stream import SAMPLE, Finished, pose_runs

    data = read_sweep_csv(handheld_csv)
    samples = np.empty(len(data), dtype=SAMPLE)
    samples["t"], samples["acc_g"], samples["gyro_dps"] = data.t, data.acc_g, data.gyro_dps
    samples["mag_uT"], samples["temp_c"] = data.mag_uT, data.temp_c
    samples.tofile(tmp_path / "samples.rec")
    done = Finished(tmp_path / "samples.rec", len(data), data.t[0], data.t[-1], gyro)
    chunk = small_chunks(monkeypatch)
    runs = pose_runs(done)
    batch = label_poses(data.t, data.acc_g, data.gyro_dps if gyro else None)
    assert len(data) > 20 * chunk and len(runs) == len(set(batch[batch >= 0])) >= 12
    np.testing.assert_array_equal(labels(runs, 0, len(data)), batch)


def test_the_bounded_order_statistic_is_numpys_percentile(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from imulab.interop import rosbag_still

    monkeypatch.setattr(rosbag_still, "COLLECT", 16)
    rng = np.random.default_rng(7)
    values = np.concatenate([rng.lognormal(size=5000), np.full(300, 2.5), [0.0, 1e9]])
    rng.shuffle(values)

    def chunks() -> Iterator[np.ndarray]:
        return iter(np.array_split(values, 13))

    for q in (0.0, 5.0, 50.0, 99.9, 100.0):
        got = rosbag_still.percentile(chunks, len(values), q)
        assert got == pytest.approx(np.percentile(values, q), rel=1e-12, abs=0), q


def traced_peak(bag: Path, out: Path) -> int:
    """The bytes the import allocates at its peak above what was allocated before it."""
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        assert main(["import", "rosbag", str(bag), "--out", str(out)]) == 0
        return tracemalloc.get_traced_memory()[1] - before
    finally:
        tracemalloc.stop()


@pytest.mark.parametrize("kind", ["sqlite3", "ros1"])
def test_the_import_streams_its_memory_does_not_grow_with_the_bag(
    kind: Kind, monkeypatch: pytest.MonkeyPatch, short: SweepData, tmp_path: Path
) -> None:
    # sqlite3: rosbags reads it in flat memory (its mcap reader holds a storage chunk, up to
    # ~6 MB, which would hide ours); ROS 1: our reader holds one chunk (64 KiB here), where
    # rosbags' held an index entry a message (~170 B, 1 MB for 3n)
    small_chunks(monkeypatch)
    n = 2000  # ~8 of the import's chunks; the old import held ~1 kB a sample, 6 MB for 3n
    size = 64 << 10 if kind == "ros1" else None
    bags = {
        k: write_bag(static_capture(k * n), tmp_path / f"x{k}", kind, chunk_bytes=size)
        for k in (1, 4)
    }
    warm = write_bag(short, tmp_path / "warm", "mcap")
    assert main(["import", "rosbag", str(warm), "--out", str(tmp_path / "warm.csv")]) == 0
    peaks = {k: traced_peak(bag, tmp_path / f"x{k}.csv") for k, bag in bags.items()}
    assert len(read_sweep_csv(tmp_path / "x4.csv")) == 4 * n
    # flat: three times the samples cost under 40 bytes a sample more at the peak
    assert peaks[4] - peaks[1] < 40 * 3 * n, peaks
