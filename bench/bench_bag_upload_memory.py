"""The server's peak memory while a ROS bag is uploaded on the Results page and imported as
a run (issue 28: a multi-hour bag must not fill the server's memory).

A static capture is written as a ROS 2 mcap bag (bench_rosbag_memory's writer), zipped as a
browser would send its folder, at 1× and 4× a base length. For each, a fresh `imulab serve`
is started, the zip is streamed to POST /api/runs/rosbag, the import is followed to its run
(a 201 with the run, as the route answered before it was a job, or a 202 with the job), and
the server process's peak RSS (VmHWM) is printed with the growth per sample over the 1×.

Figures, not pass/fail: a shared machine's RSS varies by a few MB between runs. Point
PYTHONPATH at another checkout's backend to measure its server.

    python bench/bench_bag_upload_memory.py [--base 10000]
"""

from __future__ import annotations

import argparse
import socket
import subprocess
import sys
import tempfile
import time
import zipfile
from collections.abc import Iterator
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).parent))
from bench_rosbag_memory import write_static_bag

HUNG_S = 600.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def blocks(path: Path, size: int = 1 << 20) -> Iterator[bytes]:
    with path.open("rb") as f:
        while block := f.read(size):
            yield block


def peak_kb(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1])
    raise RuntimeError("no VmHWM")


def upload(zipped: Path, folder: Path) -> tuple[int, int, float]:
    """(server peak RSS kB before the upload, after the run is stored, seconds)."""
    port = free_port()
    db = str(folder / f"db-{port}.sqlite")
    server = subprocess.Popen(
        [sys.executable, "-m", "imulab.cli", "serve", "--port", str(port), "--no-3d", "--db", db],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    url = f"http://127.0.0.1:{port}"
    try:
        with httpx.Client(base_url=url, timeout=HUNG_S) as client:
            deadline = time.monotonic() + HUNG_S
            while True:
                try:
                    client.get("/api/runs")
                    break
                except httpx.TransportError:
                    if time.monotonic() > deadline:
                        raise
                    time.sleep(0.2)
            before = peak_kb(server.pid)
            start = time.perf_counter()
            answer = client.post("/api/runs/rosbag?filename=static", content=blocks(zipped))
            if answer.status_code == 202:
                job = answer.json()
                while job["status"] in ("queued", "running"):
                    time.sleep(0.2)
                    job = client.get(f"/api/runs/rosbag/{job['id']}").json()
                if job["status"] != "completed":
                    raise SystemExit(f"import {job['status']}: {job.get('error')}")
            elif answer.status_code != 201:
                raise SystemExit(f"upload refused: {answer.status_code} {answer.text}")
            return before, peak_kb(server.pid), time.perf_counter() - start
    finally:
        server.terminate()
        server.wait(HUNG_S)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", type=int, default=10_000, help="1× bag's IMU samples")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="imulab-upload-bench-") as name:
        folder = Path(name)
        figures = {}
        for k in (1, 4):
            bag = write_static_bag(folder / f"static-{k}", k * args.base, "mcap")
            zipped = folder / f"static-{k}.zip"
            with zipfile.ZipFile(zipped, "w", zipfile.ZIP_STORED) as archive:
                for file in bag.iterdir():
                    archive.write(file, f"{bag.name}/{file.name}")
            before, after, seconds = upload(zipped, folder)
            figures[k] = after
            print(
                f"{k}× {k * args.base} samples ({zipped.stat().st_size / 1e6:.1f} MB zip): "
                f"server peak RSS {before / 1024:.0f} MB idle, {after / 1024:.0f} MB by the "
                f"run's end, {seconds:.1f} s",
                flush=True,
            )
        grown = (figures[4] - figures[1]) * 1024 / (3 * args.base)
        print(f"growth: {grown:.0f} bytes a sample")


if __name__ == "__main__":
    main()
