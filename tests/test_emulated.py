"""The real drivers (dynamixel-sdk, pyserial) against emulated devices on pseudo-terminals,
and what a sweep does when a device misbehaves."""

from __future__ import annotations

import os
import threading
import time
import tty
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from imulab.acquisition.memory import record
from imulab.calibration.fit import fit
from imulab.data.plans import PRESETS, GridAxis
from imulab.devices.description import BackendPorts
from imulab.devices.dynamixel import DynamixelBus
from imulab.devices.emulated import EMULATOR_LATENCY_MS, EMULATOR_STALL_S, EmulatedRig
from imulab.devices.emulators.ax12_emulator import Ax12Emulator
from imulab.devices.imu_protocol import CountsLine, LineError, decode, encode
from imulab.devices.imu_serial import SerialImu
from imulab.devices.interfaces import DeviceError
from imulab.devices.sim.rig import SimRig
from imulab.rig.config import RigConfig
from imulab.server.app import create_app
from imulab.server.settings import ServerSettings
from tests.conftest import HUNG_S, local_client

SPEED = 5.0
# Three poses of one joint, 60° apart.
THREE_POSES = PRESETS["quick"].model_copy(
    update={
        "q1": GridAxis(start_deg=0, stop_deg=0, step_deg=90),
        "q2": GridAxis(start_deg=0, stop_deg=120, step_deg=60),
        "speed_rpm": 60.0,
    }
)


def test_line_protocol_round_trips_and_rejects_damage() -> None:
    line = CountsLine(4294967295, (1, -2, 16384), (-32768, 0, 5), (100, -200, 300), 3000)
    raw = encode(line)
    assert raw.startswith(b"$IMU,") and raw.endswith(b"\r\n") and len(raw) <= 85
    assert decode(raw) == line
    with pytest.raises(LineError, match="checksum"):
        decode(raw.replace(b",5,", b",6,"))
    with pytest.raises(LineError):
        decode(raw[:20])


def test_driver_against_the_ax12_emulator(rig_config: RigConfig) -> None:
    sim = SimRig(rig_config, seed=0, speed=1.0)
    emulator = Ax12Emulator(sim.servos, [1, 2])
    bus = DynamixelBus(emulator.path)
    try:
        assert bus.ping(1) == 12
        bus.set_torque(2, True)
        bus.set_moving_speed(2, 300)
        start = bus.present_position(2)
        bus.set_goals({2: start + 50})
        assert bus.is_moving(2)
        assert bus.health(2)["voltage_v"] == pytest.approx(12.0)
        with pytest.raises(DeviceError, match="servo 9 does not answer"):
            bus.ping(9)
        emulator.faults.error_bits[1] = 0x04
        with pytest.raises(DeviceError, match="servo 1 reports: overheating"):
            bus.present_position(1)
        emulator.faults.error_bits.clear()
        emulator.faults.corrupt_probability = 0.3  # the driver's retries absorb these
        readings = []
        for _ in range(40):
            try:
                readings.append(bus.present_position(1))
            except DeviceError as exc:
                assert "corrupted packets" in str(exc) and "asked 4 times" in str(exc)
        assert len(readings) >= 38 and bus.retries(1) >= 5
        emulator.faults.corrupt_probability = 0.0
        # every other status packet late, past the driver's timeout: each is asked for again,
        # and the late answer is flushed, never read as the next question's
        before = bus.retries(2)
        emulator.faults.late_every = 2
        emulator.faults.late_by_s = 0.05  # past this bus's 34 ms timeout, within its backoff
        positions = [bus.present_position(2) for _ in range(6)]
        moving = [bus.is_moving(2) for _ in range(2)]
        assert bus.retries(2) - before >= 4
        # nothing advances the simulated clock here, so the arm is where it was, moving: every
        # answer is that of its own question (a stale 2-byte position taken for the 1-byte
        # moving flag, or the reverse, would differ)
        assert positions == [start] * 6 and moving == [True, True]
    finally:
        bus.close()
        emulator.close()


def test_emulated_sweep_fits_like_the_simulated_one(rig_config: RigConfig) -> None:
    rig = EmulatedRig(rig_config, seed=6, speed=SPEED)
    try:
        rig.imu_emulator.faults.garbage_probability = 0.02
        rig.imu_emulator.faults.truncate_probability = 0.02
        rig.inject_fault("servo-late")  # 1 status packet in 20 after the driver's timeout
        rig.inject_fault("imu-corrupt-line")  # 1 line in 50 garbled inside
        stop, data = record(rig, rig_config, PRESETS["quick"], "emulated")
    finally:
        rig.close()
    # the transient faults are ridden out through the real drivers, and counted
    assert stop.exit_status == "success" and stop.poses_done == 24
    status_packets = rig.servo_emulator.status_packets
    assert stop.servo_retries >= status_packets // 20 - 1 and stop.servo_retries > 10
    lines = rig.imu_emulator.lines_sent
    assert lines // 50 - 2 <= stop.imu_corrupt_lines <= lines // 50 + 1  # each garbled one
    # (a line cut short runs into the next and is lost unseen: counted as dropped)
    assert stop.imu_dropped_lines > 0
    cal = fit([data], "full", rig=rig_config)
    truth = rig.truth().calibration
    np.testing.assert_allclose(cal.gyroscope.bias, truth.gyroscope.bias, atol=0.05)
    np.testing.assert_allclose(cal.accelerometer.bias[:2], truth.accelerometer.bias[:2], atol=0.003)


def test_the_imu_reader_takes_every_line_already_waiting_in_one_read() -> None:
    """A slow servo adapter (an FTDI's default latency timer holds each status packet 16 ms,
    four of them per poll of the servos, while the IMU sends a line every 14.7 ms) leaves
    several lines waiting between two reads of the IMU. A reader taking one line per read
    would fall behind by the port's whole buffer; this one takes the next line and every line
    already waiting behind it. (On the emulated rig in real time: bench_emulated.py.)"""
    master, slave = os.openpty()
    tty.setraw(slave)
    imu = SerialImu(os.ttyname(slave), line_delay_s=0.0)
    try:
        lines = [
            encode(CountsLine(14_706 * k, (0, 0, 16384), (0, 0, 0), (0, 0, 0), 0))
            for k in range(12)
        ]
        os.write(master, b"".join(lines[:11]))
        deadline = time.monotonic() + HUNG_S  # a limit for a hang, not a pace
        while imu.backlog_mark() < sum(map(len, lines[:11])):
            assert time.monotonic() < deadline, "the pseudo-terminal did not pass the lines on"
            time.sleep(0.01)
        burst = imu.read_burst()
        assert [s.t_s for s in burst] == pytest.approx([0.014706 * k for k in range(11)])
        os.write(master, lines[11])
        assert len(imu.read_burst()) == 1  # nothing waits behind the one line sent since
        assert imu.corrupt_lines == imu.dropped_lines == 0
    finally:
        imu.close()
        os.close(master)
        os.close(slave)


def test_a_busy_thread_in_the_server_does_not_starve_the_serial_devices(
    rig_config: RigConfig,
) -> None:
    """Pure Python holds the GIL between switches, as a training job's loop does; every
    system call of the serial reader and the emulators then queues behind it."""
    done = threading.Event()

    def busy() -> None:
        while not done.is_set():
            pass

    hog = threading.Thread(target=busy, daemon=True)
    hog.start()
    rig = EmulatedRig(rig_config, seed=6, speed=SPEED)
    try:
        stop, _ = record(rig, rig_config, THREE_POSES, "emulated")
    finally:
        done.set()
        rig.close()
    assert stop.exit_status == "success" and stop.poses_done == 3
    # The reader kept up: no line was lost to a full port buffer (reading the port a byte
    # per system call, it lost thousands here and took 20× as long).
    assert rig.imu_emulator.overruns == 0


@pytest.fixture
def emulated_client(tmp_path: Path) -> Iterator[TestClient]:
    with local_client(
        create_app(ServerSettings(database=tmp_path / "db.sqlite", viser_port=None))
    ) as client:
        assert (
            client.post(
                "/api/rig/connect", json={"kind": "emulated", "seed": 1, "speed": SPEED}
            ).status_code
            == 200
        )
        yield client


def _wait(client: TestClient, job_id: str, until: Any, timeout: float = HUNG_S) -> dict[str, Any]:
    deadline = time.monotonic() + timeout
    while True:
        job = client.get(f"/api/sweeps/{job_id}").json()
        if until(job):
            return job
        seen = {k: job.get(k) for k in ("state", "phase", "pose", "poses_done", "fault")}
        assert time.monotonic() < deadline, f"still waiting after {timeout:g} s: {seen}"
        time.sleep(0.05)


@pytest.mark.parametrize(
    ("inject", "clear", "words"),
    [
        (
            lambda rig: rig.servo_emulator.faults.silent.add(2),
            lambda rig: rig.servo_emulator.faults.silent.clear(),
            "servo 2 does not answer",
        ),
        (
            lambda rig: rig.servo_emulator.faults.error_bits.update({1: 0x20}),
            lambda rig: rig.servo_emulator.faults.error_bits.clear(),
            "overload",
        ),
        (
            lambda rig: setattr(rig.imu_emulator.faults, "unplugged", True),
            lambda rig: setattr(rig.imu_emulator.faults, "unplugged", False),
            "IMU stream stalled",
        ),
        (
            lambda rig: setattr(rig.imu_emulator.faults, "stalled", True),
            lambda rig: setattr(rig.imu_emulator.faults, "stalled", False),
            "no complete line",
        ),
    ],
    ids=["silent servo", "overload", "IMU unplugged", "IMU stream stalled"],
)
def test_a_fault_pauses_the_sweep_and_resume_finishes_it(
    emulated_client: TestClient, inject: Any, clear: Any, words: str
) -> None:
    client = emulated_client
    rig = client.app.state.imulab.session.backend  # type: ignore[attr-defined]
    job = client.post("/api/sweeps", json={"plan": "quick"}).json()
    _wait(client, job["id"], lambda j: j["poses_done"] >= 3)
    inject(rig)
    paused = _wait(client, job["id"], lambda j: j["state"] == "fault")
    assert words in paused["fault"]
    kept = client.get(f"/api/runs/{job['id']}").json()["poses_done"]
    assert kept >= 3  # every completed pose is stored
    clear(rig)
    client.post(f"/api/sweeps/{job['id']}/resume")
    done = _wait(client, job["id"], lambda j: j["exit_status"] is not None)
    assert done["exit_status"] == "success" and done["poses_done"] == 24
    csv = client.get(f"/api/runs/{job['id']}/csv").text
    poses = {int(line.split(",")[2]) for line in csv.splitlines()[1:]} - {-1}
    assert poses == set(range(24))  # the interrupted pose was measured again, once


def test_the_real_backend_runs_on_the_ports_the_rig_config_names(rig_config: RigConfig) -> None:
    """A real rig whose ports happen to be emulators' pseudo-terminals: the whole real code
    path (port resolution, drivers, operator remount) without hardware."""
    from imulab.acquisition.executor import SweepControl, SweepExecutor
    from imulab.devices.emulators.imu_emulator import ImuEmulator
    from imulab.devices.real import RealRig
    from imulab.rig.config import PortsConfig

    physics = SimRig(rig_config, seed=8, speed=SPEED)
    servo_emulator = Ax12Emulator(physics.servos, [1, 2])
    imu_emulator = ImuEmulator(physics.imu)
    config = rig_config.model_copy(
        update={
            "ports": PortsConfig(
                servos=servo_emulator.path,
                imu=imu_emulator.path,
                # the emulators are threads of this process: the emulated rig's allowances
                servo_latency_ms=EMULATOR_LATENCY_MS,
                imu_stall_s=EMULATOR_STALL_S,
            )
        }
    )
    rig = RealRig(config)
    try:
        ports = BackendPorts(servos=servo_emulator.path, imu=imu_emulator.path)
        assert rig.describe().ports == ports
        docs: list[Any] = []
        stop = SweepExecutor(
            rig, config, PRESETS["quick"], "real", docs.append, SweepControl()
        ).run()
        assert stop.exit_status == "success" and stop.poses_done == 24, stop.reason
        assert rig.servos.latency_ms == EMULATOR_LATENCY_MS  # the config reached the driver
        assert rig.imu.stall_s == EMULATOR_STALL_S
    finally:
        rig.close()
        imu_emulator.close()
        servo_emulator.close()
    with pytest.raises(DeviceError, match="names no \\[ports\\]"):
        RealRig(rig_config)
    missing = rig_config.model_copy(
        update={"ports": PortsConfig(servos="/dev/ttyNOPE", imu="serial:XYZ")}
    )
    with pytest.raises(DeviceError, match="/dev/ttyNOPE does not exist"):
        RealRig(missing)


def test_ports_list_shows_the_emulated_rigs_terminals(emulated_client: TestClient) -> None:
    ports = emulated_client.get("/api/ports").json()
    emulated = [p for p in ports if p["kind"] == "emulated"]
    assert {p["description"] for p in emulated} == {"emulated servos", "emulated imu"}
    assert all(p["device"].startswith("/dev/pts/") for p in emulated)


def test_a_stalled_servo_is_reported_as_not_reaching_its_pose(rig_config: RigConfig) -> None:
    from imulab.acquisition import executor

    rig = EmulatedRig(rig_config, seed=3, speed=SPEED)
    old = executor.MOVE_TIMEOUT_S
    executor.MOVE_TIMEOUT_S = 3.0
    try:
        rig.servo_emulator.faults.stalled.add(2)
        stop, _ = record(rig, rig_config, PRESETS["quick"], "stalled")
    finally:
        executor.MOVE_TIMEOUT_S = old
        rig.close()
    assert stop.exit_status == "failed"  # without an operator to resume, the run ends
    assert "did not reach pose" in stop.reason and "stalled or blocked" in stop.reason


def test_kill_9_of_the_server_mid_sweep_keeps_every_completed_pose(tmp_path: Path) -> None:
    import json
    import os
    import signal
    import sqlite3
    import urllib.request
    from contextlib import closing

    from imulab.storage import Storage

    from .conftest import served_imulab

    db = tmp_path / "db.sqlite"
    args = ["--no-3d", "--db", str(db), "--rig", "emulated", "--sim-speed", "4"]
    with served_imulab(*args) as (url, proc):
        deadline = time.monotonic() + HUNG_S
        request = urllib.request.Request(
            url + "/api/sweeps",
            method="POST",
            data=json.dumps({"plan": "seed"}).encode(),
            headers={"Content-Type": "application/json"},
        )
        with urllib.request.urlopen(request, timeout=5) as response:
            run_id = json.loads(response.read())["id"]
        while True:
            with closing(sqlite3.connect(db)) as conn:
                row = conn.execute("SELECT poses_done FROM runs").fetchone()
            if row and row[0] >= 4:
                break
            assert time.monotonic() < deadline + 30
            time.sleep(0.2)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    storage = Storage(db)  # a reader: the run still says 'running', but its server is gone
    assert storage.run(run_id).status == "running" and storage.run(run_id).stale
    poses = [r.pose for r in storage.rows(run_id) if r.pose >= 0]
    done = storage.run(run_id).poses_done
    assert done >= 4 and sorted(set(poses)) == list(range(done))
    assert all(poses.count(p) == 20 for p in set(poses))
    storage.close()
    with served_imulab(*args) as (url, _):  # the rig's server again: it says what happened
        with urllib.request.urlopen(f"{url}/api/runs/{run_id}", timeout=10) as response:
            record_ = json.loads(response.read())
        assert record_["status"] == "interrupted" and not record_["stale"]
        with urllib.request.urlopen(f"{url}/api/jobs/{run_id}", timeout=10) as response:
            job = json.loads(response.read())  # the sweep's job record says it too
        assert job["status"] == "failed" and "server stopped" in job["detail"]["reason"]
