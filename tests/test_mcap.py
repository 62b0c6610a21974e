"""A run as MCAP for Foxglove (issue 28), read back with mcap's reader: Foxglove's schemas,
one channel per series with a message per sample at the sweep's timestamps, a transform tree
that composes to the DH chain with the fitted mount, and the fused orientation on it."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from scipy.spatial.transform import Rotation
from websockets.sync.client import connect
from websockets.typing import Subprotocol

from imulab.calibration.contract import Calibration
from imulab.calibration.fit import fit
from imulab.cli import main
from imulab.data.sweep_csv import SweepData, write_sweep_csv
from imulab.devices.sim.rig import SimRig
from imulab.rig.config import RigConfig
from imulab.rig.kinematics import RigKinematics
from imulab.server.app import create_app
from imulab.server.settings import ServerSettings

from .conftest import local_client

# Its module-scoped fixtures are built once: all its tests on one worker.
pytestmark = pytest.mark.xdist_group("mcap")

FOXGLOVE_TOPICS = {
    "/joints": "foxglove.JointStates",
    "/joints/commanded": "foxglove.JointStates",
    "/tf": "foxglove.FrameTransforms",
    "/orientation": "foxglove.PoseInFrame",
    "/orientation/odometry": "foxglove.Odometry",
    "/poses": "foxglove.Event",
    "/log": "foxglove.Log",
}


@pytest.fixture(scope="module")
def run(
    quick_sweep: tuple[SimRig, SweepData], tmp_path_factory: pytest.TempPathFactory
) -> tuple[SweepData, Calibration, Path]:
    """The quick sweep, its full-method calibration and `imulab mcap` of both."""
    data = quick_sweep[1]
    folder = tmp_path_factory.mktemp("mcap")
    csv, cal_path, out = folder / "run.csv", folder / "cal.json", folder / "run.mcap"
    write_sweep_csv(csv, data.rows())
    cal = fit([data], "full")
    cal_path.write_text(cal.to_json())
    assert main(["mcap", str(csv), "--calibration", str(cal_path), "--out", str(out)]) == 0
    return data, cal, out


def decoded(path: Path, topic: str) -> Iterator[tuple[int, Any]]:
    """(log time ns, message) on `topic`: protobuf decoded, JSON parsed."""
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        if topic.startswith("/imu/"):
            for _, _, message in reader.iter_messages(topics=[topic]):
                yield message.log_time, json.loads(message.data)
        else:
            for _, _, message, proto in reader.iter_decoded_messages(topics=[topic]):
                yield message.log_time, proto


def matrix(translation: Any, rotation: Any) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat([rotation.x, rotation.y, rotation.z, rotation.w]).as_matrix()
    T[:3, 3] = [translation.x, translation.y, translation.z]
    return T


def test_the_file_holds_foxglove_schemas_a_message_per_sample_and_the_sweeps_times(
    run: tuple[SweepData, Calibration, Path],
) -> None:
    data, _, path = run
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    channels = {c.topic: c for c in summary.channels.values()}
    schemas = {c.topic: summary.schemas[c.schema_id] for c in channels.values()}
    for topic, name in FOXGLOVE_TOPICS.items():
        assert schemas[topic].name == name and schemas[topic].encoding == "protobuf", topic
        assert channels[topic].message_encoding == "protobuf"
    for topic in ("/imu/raw", "/imu/calibrated"):
        assert (schemas[topic].name, schemas[topic].encoding) == ("imulab.ImuReading", "jsonschema")
        assert channels[topic].message_encoding == "json"
    counts = {channels_topic: 0 for channels_topic in channels}
    for cid, n in summary.statistics.channel_message_counts.items():
        counts[summary.channels[cid].topic] = n
    n, poses = len(data), len(set(data.pose[data.pose >= 0].tolist()))
    assert poses == 24
    assert counts == {
        "/imu/raw": n,
        "/imu/calibrated": n,
        "/joints": n,
        "/joints/commanded": n,
        "/tf": n,
        "/orientation": n,
        "/orientation/odometry": n,
        "/poses": poses,
        "/log": poses,
    }
    t_ns = np.round(data.t * 1e9).astype(np.int64)
    raw = list(decoded(path, "/imu/raw"))
    np.testing.assert_array_equal([t for t, _ in raw], t_ns)
    assert [m["timestamp"]["sec"] * 10**9 + m["timestamp"]["nsec"] for _, m in raw] == list(t_ns)
    np.testing.assert_allclose([[m["acc_g"][a] for a in "xyz"] for _, m in raw], data.acc_g)
    assert summary.statistics.message_start_time == t_ns[0]
    assert summary.statistics.message_end_time == t_ns[-1]


def test_calibrated_readings_joints_and_pose_events_match_the_run(
    run: tuple[SweepData, Calibration, Path],
) -> None:
    data, cal, path = run
    acc, gyro, mag = cal.apply(data.acc_g, data.gyro_dps, data.mag_uT, data.temp_c)
    messages = [m for _, m in decoded(path, "/imu/calibrated")]
    for name, want in (("acc_g", acc), ("gyro_dps", gyro), ("mag_uT", mag)):
        got = [[m[name][a] for a in "xyz"] for m in messages]
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    joints = [m for _, m in decoded(path, "/joints")]
    q = np.degrees([[j.position for j in m.joints] for m in joints])
    np.testing.assert_allclose(q, data.q_deg, atol=1e-9)
    events = [m for _, m in decoded(path, "/poses")]
    for event in events:
        meta = {kv.key: kv.value for kv in event.metadata}
        rows = data.pose == int(meta["pose"])
        start = event.start_time.seconds * 10**9 + event.start_time.nanos
        end = event.end_time.seconds * 10**9 + event.end_time.nanos
        assert start == round(data.t[rows][0] * 1e9) and end == round(data.t[rows][-1] * 1e9)
        assert float(meta["q1_cmd_deg"]) == pytest.approx(data.q_cmd_deg[rows][0, 0])


def test_the_transform_tree_composes_to_the_dh_chain_with_the_fitted_mount(
    run: tuple[SweepData, Calibration, Path], rig_config: RigConfig
) -> None:
    data, cal, path = run
    kinematics = RigKinematics(rig_config, cal.rig_geometry())
    T_tool_imu = np.eye(4)  # the fitted rotation, where the config places the box
    T_tool_imu[:3, :3] = cal.mount_rotations()[0]
    T_tool_imu[:3, 3] = rig_config.mounts[0].offset_m
    checked = 0
    for i, (t, message) in enumerate(decoded(path, "/tf")):
        if i % 97:
            continue
        assert t == round(data.t[i] * 1e9)
        frames = {tf.child_frame_id: tf for tf in message.transforms}
        chain = np.eye(4)
        for parent, child in (("world", "base"), ("base", "link1"), ("link1", "link2")):
            assert frames[child].parent_frame_id == parent
            chain = chain @ matrix(frames[child].translation, frames[child].rotation)
        chain = chain @ matrix(frames["imu"].translation, frames["imu"].rotation)
        want = kinematics.T_world_imu(*data.q_deg[i], T_tool_imu)
        want = np.block([[kinematics.R_level_base, np.zeros((3, 1))], [0, 0, 0, 1]]) @ want
        np.testing.assert_allclose(chain, want, atol=1e-9)
        checked += 1
    assert checked > 10


def test_the_fused_orientation_agrees_with_the_rig_at_rest_and_carries_its_sigma(
    run: tuple[SweepData, Calibration, Path],
) -> None:
    data, _, path = run
    tfs = [m for _, m in decoded(path, "/tf")]
    odometry = [m for _, m in decoded(path, "/orientation/odometry")]
    errors = []
    for i in np.flatnonzero(data.pose >= 0)[::10]:
        frames = {tf.child_frame_id: tf for tf in tfs[i].transforms}
        chain = np.eye(4)
        for child in ("base", "link1", "link2", "imu"):
            chain = chain @ matrix(frames[child].translation, frames[child].rotation)
        fused = matrix(frames["imu_fused"].translation, frames["imu_fused"].rotation)
        np.testing.assert_allclose(fused[:3, 3], chain[:3, 3], atol=1e-12)  # placed at the IMU
        turn = Rotation.from_matrix(chain[:3, :3].T @ fused[:3, :3])
        errors.append(np.degrees(turn.magnitude()))
        sigma = float({kv.key: kv.value for kv in odometry[i].metadata}["sigma_deg"])
        cov = np.reshape(odometry[i].pose_covariance, (6, 6))
        np.testing.assert_allclose(np.diag(cov)[3:], np.radians(sigma) ** 2 / 3, rtol=1e-5)
        assert 0 < sigma < 5
    assert np.median(errors) < 1.0, errors  # the rig's world frame is the fusion's


def test_the_live_stream_reaches_a_foxglove_client_on_loopback(tmp_path: Path) -> None:
    settings = ServerSettings(database=tmp_path / "db.sqlite", viser_port=None, foxglove_port=0)
    with local_client(create_app(settings)) as client:
        bridge = client.app.state.imulab.foxglove  # type: ignore[attr-defined]
        connected = client.post("/api/rig/connect", json={"kind": "sim", "seed": 0, "speed": 5})
        assert connected.status_code == 200, connected.text
        url = f"ws://127.0.0.1:{bridge.port}"
        with connect(url, subprotocols=[Subprotocol("foxglove.sdk.v1")], open_timeout=10) as ws:
            advertised: dict[str, int] = {}
            while not {"/imu/raw", "/joints", "/tf"} <= advertised.keys():
                message = json.loads(ws.recv(timeout=10))
                if message["op"] == "advertise":
                    advertised |= {c["topic"]: c["id"] for c in message["channels"]}
            subscribe = [{"id": 1, "channelId": advertised["/imu/raw"]}]
            ws.send(json.dumps({"op": "subscribe", "subscriptions": subscribe}))
            while isinstance(frame := ws.recv(timeout=10), str):
                pass  # control messages until the first sample
        assert isinstance(frame, bytes) and frame[0] == 1  # messageData
        assert int.from_bytes(frame[1:5], "little") == 1  # our subscription
        reading = json.loads(frame[13:])
        assert abs(np.linalg.norm([reading["acc_g"][a] for a in "xyz"]) - 1.0) < 0.2  # at rest
        assert int.from_bytes(frame[5:13], "little") == (
            reading["timestamp"]["sec"] * 10**9 + reading["timestamp"]["nsec"]
        )
    with pytest.raises(OSError):  # the server stops with the app
        connect(url, open_timeout=5)
