"""`imulab import rosbag`'s peak memory against the bag's length (issue 28: flat on a
multi-hour bag).

A simulated static capture (the IMU held level, its error model drawn, a warming part) is
written with rosbags' writer as a ROS 2 bag (mcap by default) or a ROS 1 bag of
sensor_msgs/Imu, MagneticField and Temperature, at 1×, 4× and 16× a base length; each is
imported by `imulab import rosbag` in a fresh process, and that process's peak RSS (its
VmHWM) is printed with the growth per sample and per message (three a sample) over the 1×
bag's. Flat: the growth is near zero. With `--rosbags` (ROS 1 only) the bag is also read
whole by rosbags' own ROS 1 reader, which the import used before `interop.rosbag1` (it holds
an index entry a message).

Figures, not pass/fail: a shared machine's RSS varies by a few MB between runs.

    python bench/bench_rosbag_memory.py [--base 10000] [--kind mcap|sqlite3|ros1] [--rosbags]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Ros2Writer
from rosbags.typesys import Stores, get_typestore

from imulab.devices.sim.error_model import ImuErrorModel
from imulab.devices.sim.handheld import handheld_capture
from imulab.interop.units import G_MPS2

EPOCH_NS = 1_734_000_000 * 10**9
RATE_HZ = 100.0
CHUNK_S = 600.0  # the capture is simulated and written ten minutes at a time

# The child's own peak: VmHWM, not ru_maxrss, which on Linux keeps the forked parent's RSS
# across exec (a parent that simulated a 16× bag set every child's figure to its own).
PEAK = """
def peak_kb():
    try:
        with open("/proc/self/status") as f:
            return next(int(l.split()[1]) for l in f if l.startswith("VmHWM:"))
    except OSError:
        import resource
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
"""
CHILD = f"""{PEAK}
import sys
from imulab.cli import main
rc = main(sys.argv[1:])
print(rc, peak_kb())
"""
ROSBAGS_CHILD = f"""{PEAK}
import sys
from rosbags.rosbag1 import Reader
with Reader(sys.argv[1]) as reader:
    n = sum(1 for _ in reader.messages())
print(0, peak_kb())
"""
MESSAGES_A_SAMPLE = 3  # IMU, magnetometer, thermometer


def write_static_bag(path: Path, samples: int, kind: str, seed: int = 28) -> Path:
    """`samples` IMU samples at 100 Hz held still, with the magnetometer and thermometer on
    every sample; returns what `imulab import rosbag` takes."""
    ts = get_typestore(Stores.ROS1_NOETIC if kind == "ros1" else Stores.ROS2_HUMBLE)
    T, H = ts.types["builtin_interfaces/msg/Time"], ts.types["std_msgs/msg/Header"]
    V, Q = ts.types["geometry_msgs/msg/Vector3"], ts.types["geometry_msgs/msg/Quaternion"]
    Imu, Mag = ts.types["sensor_msgs/msg/Imu"], ts.types["sensor_msgs/msg/MagneticField"]
    Temp = ts.types["sensor_msgs/msg/Temperature"]
    rng = np.random.default_rng(seed)
    model = ImuErrorModel.draw(rng)
    writer: Any
    if kind == "ros1":
        writer = Ros1Writer(path.with_suffix(".bag"))
    else:
        plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
        writer = Ros2Writer(path, version=9, storage_plugin=plugin)

    def header(ns: int) -> Any:
        sec, nanosec = divmod(ns, 10**9)
        if kind == "ros1":
            return H(seq=0, stamp=T(sec=sec, nanosec=nanosec), frame_id="imu_link")
        return H(T(sec=sec, nanosec=nanosec), "imu_link")

    def serialize(msg: Any) -> bytes:
        if kind == "ros1":
            return bytes(ts.serialize_ros1(msg, msg.__msgtype__))
        return bytes(ts.serialize_cdr(msg, msg.__msgtype__))

    cov, no_orientation = np.zeros(9), np.array([-1.0, *np.zeros(8)])
    quat = Q(x=0.0, y=0.0, z=0.0, w=1.0)
    with writer:
        imu = writer.add_connection("/imu/data_raw", Imu.__msgtype__, typestore=ts)
        mag = writer.add_connection("/imu/mag", Mag.__msgtype__, typestore=ts)
        temp = writer.add_connection("/imu/temperature", Temp.__msgtype__, typestore=ts)
        done = 0
        while done < samples:
            n = min(samples - done, int(CHUNK_S * RATE_HZ))
            cap = handheld_capture(model, rng, shots=1, hold_s=n / RATE_HZ, rate_hz=RATE_HZ)
            acc, gyro = cap.acc_g * G_MPS2, np.radians(cap.gyro_dps)
            field = cap.mag_uT * 1e-6
            for i in range(min(n, len(cap.t))):
                k = done + i
                ns = EPOCH_NS + round(k * 1e9 / RATE_HZ)
                msg = Imu(header(ns), quat, no_orientation, V(*gyro[i]), cov, V(*acc[i]), cov)
                writer.write(imu, ns, serialize(msg))
                writer.write(mag, ns, serialize(Mag(header(ns), V(*field[i]), cov)))
                celsius = 25.0 + 5.0 * k / samples
                writer.write(temp, ns, serialize(Temp(header(ns), celsius, 0.0)))
            done += n
    if kind == "ros1":
        return path.with_suffix(".bag")
    return path


def peak_rss(args: list[str], child: str = CHILD) -> tuple[float, float]:
    """(peak RSS in MB, seconds) of `imulab ARGS…` (or another `child`) in a fresh process."""
    start = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-c", child, *args],
        capture_output=True,
        text=True,
        check=True,
    )
    rc, kb = done.stdout.split()
    if rc != "0":
        raise SystemExit(f"imulab {' '.join(args)} failed: {done.stderr}")
    return int(kb) / 1024, time.perf_counter() - start


def per_sample(rss_mb: float, first_mb: float, samples: int, first: int) -> str:
    """The growth over the 1× bag's, in bytes per extra sample and per extra message."""
    if samples == first:
        return f"{'':>9} {'':>6}"
    grown = (rss_mb - first_mb) * 2**20 / (samples - first)
    return f"{grown:9.0f} {grown / MESSAGES_A_SAMPLE:6.0f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", type=int, default=10_000, help="1× bag's IMU samples")
    parser.add_argument("--kind", choices=["mcap", "sqlite3", "ros1"], default="mcap")
    parser.add_argument("--multiples", default="1,4,16")
    parser.add_argument("--noise", action="store_true", help="and `imulab noise` on each CSV")
    parser.add_argument("--rosbags", action="store_true", help="and rosbags' ROS 1 reader")
    args = parser.parse_args()
    if args.rosbags and args.kind != "ros1":
        parser.error("--rosbags compares ROS 1 readers: give --kind ros1")
    multiples = [int(m) for m in args.multiples.split(",")]
    print(f"{args.kind} bags, 100 Hz, IMU + magnetometer + thermometer on every sample")
    head = f"{'×':>3} {'samples':>8} {'bag MB':>7} {'peak RSS MB':>11} {'s':>6} {'B/sample':>9}"
    head += f" {'B/msg':>6}" + ("  noise: peak RSS MB, B/sample, B/msg" if args.noise else "")
    print(head + ("  rosbags' reader: peak RSS MB, B/sample, B/msg" if args.rosbags else ""))
    with tempfile.TemporaryDirectory() as folder:
        first: tuple[int, float, float, float] | None = None
        for m in multiples:
            samples = m * args.base
            bag = write_static_bag(Path(folder) / f"static-{m}", samples, args.kind)
            size = sum(f.stat().st_size for f in ([bag] if bag.is_file() else bag.iterdir()))
            csv = Path(folder) / f"static-{m}.csv"
            rss, seconds = peak_rss(["import", "rosbag", str(bag), "--out", str(csv)])
            noise_rss = peak_rss(["noise", str(csv)])[0] if args.noise else 0.0
            theirs = peak_rss([str(bag)], ROSBAGS_CHILD)[0] if args.rosbags else 0.0
            first = first or (samples, rss, noise_rss, theirs)
            line = f"{m:>3} {samples:>8} {size / 1e6:7.1f} {rss:11.1f} {seconds:6.1f} "
            line += per_sample(rss, first[1], samples, first[0])
            if args.noise:
                line += f"  {noise_rss:11.1f} {per_sample(noise_rss, first[2], samples, first[0])}"
            if args.rosbags:
                line += f"  {theirs:11.1f} {per_sample(theirs, first[3], samples, first[0])}"
            print(line, flush=True)
            csv.unlink()
            for f in [bag] if bag.is_file() else list(bag.iterdir()):
                f.unlink()


if __name__ == "__main__":
    main()
