"""Shared fixtures: the seed rig, simulated sweeps, a running server, the shared data folder."""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any
from urllib.parse import urljoin

# One OpenBLAS thread, as the `imulab` command runs (see cli.py), set before numpy loads: two
# xdist workers with a thread per core each spin against one another (`make pytest` sets it too)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from starlette.testclient import WebSocketTestSession

from imulab.acquisition.memory import record
from imulab.data.plans import PRESETS, SweepPlan
from imulab.data.sweep_csv import SweepData
from imulab.devices.sim.rig import SimRig
from imulab.rig.config import RigConfig, load_rig_config

REPO = Path(__file__).resolve().parents[1]
# The server answers loopback host names only (DNS rebinding): clients call it by one.
LOCAL_URL = "http://127.0.0.1:8000"
SHARED_DATA = REPO.parent / "shared" / "data"
ARTIFACTS = REPO / "test-artifacts"
# How long a test waits for something that should happen before it calls it hung: far past
# what a loaded CI machine needs, so only a hang fails (a test's pace is never asserted).
HUNG_S = 300.0


@pytest.fixture(scope="session")
def rig_config() -> RigConfig:
    return load_rig_config()


def run_sim_sweep(
    config: RigConfig, plan: SweepPlan, seed: int = 0, run_seed: int | None = None
) -> tuple[SimRig, SweepData]:
    """Run `plan` on a fast simulated rig; returns the rig (its truth) and the sweep."""
    rig = SimRig(config, seed=seed, run_seed=run_seed)
    stop, data = record(rig, config, plan, f"sim seed {seed}")
    assert stop.exit_status == "success", stop.reason
    return rig, data


@pytest.fixture(scope="session")
def seed_sweep(rig_config: RigConfig) -> tuple[SimRig, SweepData]:
    """One mount of the thesis's full plan (868 poses × 20 samples)."""
    return run_sim_sweep(rig_config, PRESETS["seed"], seed=7)


@pytest.fixture(scope="session")
def quick_sweep(rig_config: RigConfig) -> tuple[SimRig, SweepData]:
    return run_sim_sweep(rig_config, PRESETS["quick"], seed=3)


def select_rows(data: SweepData, keep: np.ndarray) -> SweepData:
    """The sweep's rows where `keep` is true (every per-row array filtered alike)."""
    return data.select(keep)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real-sensor data folder {SHARED_DATA} is absent (only beside the repo)")
    return SHARED_DATA


@pytest.fixture(autouse=True)
def no_leaked_threads() -> Iterator[None]:
    """Fail a test that leaves imulab's device threads running."""
    before = set(threading.enumerate())
    yield
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        leaked = [
            t
            for t in threading.enumerate()
            if t not in before and t.name.startswith("rig-") and t.is_alive()
        ]
        if not leaked:
            return
        time.sleep(0.05)
    pytest.fail(f"device threads left running: {[t.name for t in leaked]}")


@pytest.fixture(scope="session")
def postgres_url() -> Iterator[str]:
    """A real PostgreSQL server, started for the session; yields its SQLAlchemy URL."""
    from tests.postgres import PostgresServer

    # Not under pytest's tmp folder: that is private to root, and the server may run as postgres.
    folder = Path(tempfile.mkdtemp(prefix="imulab-postgres-"))
    server = PostgresServer(folder, free_port())
    server.start()
    try:
        yield server.url
    finally:
        server.stop()
        shutil.rmtree(folder, ignore_errors=True)


@contextlib.contextmanager
def served_imulab(
    *args: str,
    log: Path | None = None,
    env: dict[str, str] | None = None,
    cwd: Path | None = None,
) -> Iterator[tuple[str, subprocess.Popen[bytes]]]:
    """`imulab serve --port P ARGS…` as its own process, as an operator starts it; yields
    (its URL, the process) once it answers, and stops it afterwards."""
    port = free_port()
    exe = Path(sys.executable).with_name("imulab")
    out = log.open("w") if log is not None else subprocess.DEVNULL
    proc = subprocess.Popen(
        [str(exe), "serve", "--port", str(port), *args],
        stdout=out,
        stderr=subprocess.STDOUT,
        env={**os.environ, "IMULAB_TOKEN": "", **(env or {})},
        cwd=cwd,
    )
    url = f"http://127.0.0.1:{port}"
    try:
        if not server_answers(url, proc):
            said = log.read_text() if log is not None else "(no log kept)"
            raise AssertionError(f"imulab serve {' '.join(args)} did not start: {said}")
        yield url, proc
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(10)
        if log is not None:
            out.close()  # type: ignore[union-attr]


def server_answers(url: str, proc: subprocess.Popen[bytes], timeout_s: float = HUNG_S) -> bool:
    """Wait until the imulab server at `url` answers /api/health; False if it died or the
    time ran out."""
    deadline = time.monotonic() + timeout_s
    while proc.poll() is None and time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(url + "/api/health", timeout=1):
                return True
        except urllib.error.HTTPError:
            return True  # it answers (with a token, 401)
        except OSError:
            time.sleep(0.2)
    return False


class LocalClient(TestClient):
    """An in-process client that calls the app by a loopback name, websockets included
    (starlette's own joins a websocket path onto ws://testserver whatever its base URL)."""

    def websocket_connect(
        self, url: str, subprotocols: Sequence[str] | None = None, **kwargs: Any
    ) -> WebSocketTestSession:
        return super().websocket_connect(
            urljoin(LOCAL_URL.replace("http", "ws"), url), subprotocols, **kwargs
        )


def local_client(app: FastAPI) -> LocalClient:
    """A client that calls the app as a browser on this machine would."""
    return LocalClient(app, base_url=LOCAL_URL)


def compile_and_run_c(tmp_path: Path, header: str, main_c: str) -> str:
    """Compile `main_c` (which includes "imulab_calibration.h", written from `header`) with
    gcc -std=c99 -Wall -Werror, run it, and return what it printed."""
    gcc = shutil.which("gcc")
    assert gcc is not None, "gcc is part of the lab machine's toolchain"
    (tmp_path / "imulab_calibration.h").write_text(header)
    (tmp_path / "main.c").write_text(main_c)
    exe = tmp_path / "cal"
    cmd = [gcc, "-std=c99", "-Wall", "-Werror", "-o", str(exe), str(tmp_path / "main.c")]
    subprocess.run(cmd, check=True)
    return subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout
