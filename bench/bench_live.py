"""Live data at rate: a 1 kHz simulated stream to 10 websocket clients while a sweep runs.

The server runs as `imulab serve` on the simulated rig with its clock at 15× real time, so
the MPU-9250's 67.8 lines/s arrive at ~1,000 samples per wall-clock second. Nine clients take
every sample (max_hz=1000); a tenth reads one batch a second, to show a slow browser only
skips samples. Figures: samples/s delivered, latency from publication to receipt (of the
oldest sample in each batch: the worst case), the slow client's skips, and that every pose of
the sweep is stored whole. Target: p99 latency < 50 ms.
"""

from __future__ import annotations

import asyncio
import json
import os
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import numpy as np
import websockets

from imulab.storage import Storage

SPEED = 15.0
CLIENTS = int(os.environ.get("BENCH_CLIENTS", "10"))
DURATION_S = 20.0
PLAN = {
    "name": "bench-live",
    "q1": {"start_deg": 0, "stop_deg": 270, "step_deg": 15},  # 399 poses: ~25 s at 15×
    "q2": {"start_deg": 0, "stop_deg": 300, "step_deg": 15},
    "samples_per_pose": 20,
    "settle_s": 0.5,
}


def post(url: str, body: dict[str, object]) -> dict[str, object]:
    request = urllib.request.Request(
        url, data=json.dumps(body).encode(), headers={"Content-Type": "application/json"}
    )
    with urllib.request.urlopen(request, timeout=10) as response:
        return json.loads(response.read())  # type: ignore[no-any-return]


async def client(url: str, slow: bool, latencies: list[float], counts: list[float]) -> None:
    """Receive for DURATION_S; record each batch's worst latency (ms), sample counts and
    the seconds it received for."""
    max_hz = 100 if slow else 1000
    async with websockets.connect(f"{url}/ws/live?max_hz={max_hz}", max_size=None) as ws:
        start = time.time()
        deadline = start + DURATION_S
        while time.time() < deadline:
            batch = json.loads(await ws.recv())
            if not slow:
                latencies.append((time.time() - batch["published"][0]) * 1000)
            counts[0] += len(batch["samples"])
            counts[1] += batch["skipped"]
            if slow:
                await asyncio.sleep(1.0)  # a browser tab in the background
        counts[2] = time.time() - start


async def watch(url: str) -> tuple[list[float], list[list[float]]]:
    latencies: list[float] = []
    counts = [[0.0, 0.0, 0.0] for _ in range(CLIENTS)]
    await asyncio.gather(
        *(client(url, k == CLIENTS - 1, latencies, counts[k]) for k in range(CLIENTS))
    )
    return latencies, counts


def main() -> None:
    folder = Path(tempfile.mkdtemp(prefix="imulab-bench-live-"))
    db = folder / "db.sqlite"
    port = 8765
    exe = Path(sys.executable).with_name("imulab")
    args = ["serve", "--port", str(port), "--no-3d", "--db", str(db), "--rig", "sim"]
    proc = subprocess.Popen(
        [str(exe), *args, "--sim-speed", str(SPEED)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env={**os.environ, "IMULAB_TOKEN": ""},
    )
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                urllib.request.urlopen(url + "/api/health", timeout=1).close()
                break
            except OSError:
                assert time.monotonic() < deadline and proc.poll() is None, "server did not start"
                time.sleep(0.2)
        job = post(url + "/api/sweeps", {"plan": PLAN})
        latencies, counts = asyncio.run(watch(url.replace("http", "ws")))
        while True:
            with urllib.request.urlopen(f"{url}/api/sweeps/{job['id']}", timeout=10) as r:
                state = json.loads(r.read())
            if state["exit_status"] is not None:
                break
            time.sleep(0.5)
    finally:
        proc.terminate()
        proc.wait(15)
    storage = Storage(db)
    rows = list(storage.rows(str(job["id"])))
    poses = [r[2] for r in rows if r[2] >= 0]  # type: ignore[operator]
    whole = all(poses.count(p) == PLAN["samples_per_pose"] for p in set(poses))
    record = storage.run(str(job["id"]))
    storage.close()

    lat = np.array(latencies)
    rates = np.array([c[0] / c[2] for c in counts[:-1]])
    skipped = sum(c[1] for c in counts[:-1])
    print(f"live stream: {CLIENTS} clients, {DURATION_S:.0f} s each, while a sweep ran")
    print(
        f"  delivered per fast client: {rates.mean():.0f} samples/s (min {rates.min():.0f});"
        f" skipped: {skipped:.0f} samples in all"
    )
    print(
        f"  slow client (one batch a second): {counts[-1][0]:.0f} samples shown, "
        f"{counts[-1][1]:.0f} decimated or skipped; acquisition was not held up"
    )
    print(
        f"  latency publication→receipt (ms): p50 {np.percentile(lat, 50):.1f}, "
        f"p99 {np.percentile(lat, 99):.1f}, max {lat.max():.1f}  (target p99 < 50)"
    )
    print(
        f"  storage: run {record.status}, {record.poses_done}/{record.poses_total} poses, "
        f"every pose whole: {whole}"
    )


if __name__ == "__main__":
    main()
