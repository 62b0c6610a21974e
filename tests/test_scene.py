"""The viser 3D view follows the rig's measured joint angles through the DH chain."""

from __future__ import annotations

import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from scipy.spatial.transform import Rotation
from starlette.testclient import WebSocketDenialResponse

from imulab.data.plans import PRESETS, expand
from imulab.rig.config import RigConfig
from imulab.rig.kinematics import RigKinematics, mount_transform
from imulab.server.app import create_app
from imulab.server.scene import RigScene
from imulab.server.settings import ServerSettings

from .conftest import HUNG_S, free_port, local_client

SceneClient = tuple[TestClient, RigScene]


@pytest.fixture
def scene_client(tmp_path: Path) -> Iterator[SceneClient]:
    """A served app with its 3D view on a free port, and that view's scene."""
    settings = ServerSettings(database=tmp_path / "db.sqlite", viser_port=free_port())
    with local_client(create_app(settings)) as client:
        yield client, client.app.state.imulab.scene  # type: ignore[attr-defined]


def test_scene_poses_the_tool_at_the_measured_angles(
    rig_config: RigConfig, scene_client: SceneClient
) -> None:
    client, scene = scene_client
    client.post("/api/rig/connect", json={"kind": "sim", "speed": 50})
    job = client.post("/api/sweeps", json={"plan": "quick"}).json()
    deadline = time.monotonic() + HUNG_S
    seen: set[tuple[float, float]] = set()
    while len(seen) < 4 and time.monotonic() < deadline:
        time.sleep(0.1)
        if scene.q_deg is not None:
            seen.add((round(scene.q_deg[0]), round(scene.q_deg[1])))
    assert len(seen) >= 4, "the 3D view did not follow the sweep"
    q, wxyz, position = scene.tool_pose()
    assert q is not None
    q1, q2 = q
    T = RigKinematics(rig_config).T_world_tool(q1, q2)
    R_scene = Rotation.from_quat([*wxyz[1:], wxyz[0]]).as_matrix()
    np.testing.assert_allclose(R_scene, T[:3, :3], atol=1e-6)
    np.testing.assert_allclose(position, T[:3, 3], atol=1e-9)
    assert client.get("/api/viz").json()["port"] == scene.port
    # with a calibration active, the fused IMU box stands beside the rig with its angle
    while client.get(f"/api/sweeps/{job['id']}").json()["exit_status"] is None:
        assert time.monotonic() < deadline + 20
        time.sleep(0.05)
    last = expand(PRESETS["quick"])[-1]  # the faint commanded box at the sweep's last goal
    assert scene.commanded == (last.q1_deg, last.q2_deg, 0)
    cal_id = client.post(f"/api/runs/{job['id']}/fit", json={}).json()["id"]
    client.post(f"/api/calibrations/{cal_id}/activate")
    deadline = time.monotonic() + HUNG_S
    while (
        "fused_label" not in scene._handles
        or "from the rig" not in scene._handles["fused_label"].text
    ):
        assert time.monotonic() < deadline
        time.sleep(0.05)
    with urllib.request.urlopen(f"http://127.0.0.1:{scene.port}/", timeout=5) as page:
        assert page.status == 200 and b"<html" in page.read().lower()


def test_plan_preview_puts_the_imu_at_every_planned_pose(
    rig_config: RigConfig, scene_client: SceneClient
) -> None:
    client, scene = scene_client
    preview = client.post("/api/plans/preview", json={"plan": "quick", "mounts": 2}).json()
    assert len(preview["poses"]) == 48 and preview["check"]["duration_s"] > 0
    assert scene.plan_poses == 24  # the first mount's poses are drawn
    positions = np.asarray(scene._handles["plan"].batched_positions)
    kin = RigKinematics(rig_config)
    for k, (mount, q1, q2) in enumerate(preview["poses"][:24]):
        T = kin.T_world_tool(q1, q2) @ mount_transform(rig_config.mounts[mount])
        np.testing.assert_allclose(positions[k], T[:3, 3], atol=1e-3)  # float16 on the wire
    assert client.delete("/api/plans/preview").json() == {"poses": 0}
    assert "plan" not in scene._handles
    bad = client.post(
        "/api/plans/preview",
        json={"plan": {**preview["plan"], "q1": {"start_deg": 0, "stop_deg": 400, "step_deg": 30}}},
    )
    assert bad.status_code == 422 and "limit" in bad.text


def test_the_3d_view_comes_through_the_apps_port_behind_its_token(tmp_path: Path) -> None:
    """viser binds 127.0.0.1 without a token: its page and websocket are relayed under /viser."""
    import viser

    settings = ServerSettings(
        host="0.0.0.0", database=tmp_path / "db.sqlite", viser_port=free_port(), token="s3cret"
    )
    bearer = {"Authorization": "Bearer s3cret"}
    with local_client(create_app(settings)) as client:
        assert client.get("/viser/").status_code == 401
        assert client.get("/api/viz", headers=bearer).json()["path"] == "/viser/"
        page = client.get("/viser/", headers=bearer)
        assert page.status_code == 200 and b"<html" in page.content.lower()
        protocol = f"viser-v{viser.__version__}"
        client.post("/api/rig/connect", json={"kind": "sim", "speed": 5}, headers=bearer)
        with client.websocket_connect("/viser", [protocol], headers=bearer) as ws:
            assert ws.accepted_subprotocol == protocol
            # viser's own server sends the scene it holds (a compressed batch of messages)
            assert len(ws.receive_bytes()) > 100
        with (
            pytest.raises(WebSocketDenialResponse) as refused,  # as HTTP, like every call
            client.websocket_connect("/viser", subprotocols=[protocol]) as ws,
        ):
            ws.receive_bytes()
        assert refused.value.status_code == 401


def test_the_commanded_pose_is_shown_before_the_rig_gets_there(
    rig_config: RigConfig, scene_client: SceneClient
) -> None:
    client, scene = scene_client
    # the slowest simulated clock: the move takes the arm minutes of real time, so it is
    # still on its way whenever this machine gets round to looking
    client.post("/api/rig/connect", json={"kind": "sim", "speed": 0.01})
    assert client.post("/api/rig/jog", json={"q1_deg": 60, "q2_deg": 200}).status_code == 200
    deadline = time.monotonic() + 5
    while scene.commanded != (60.0, 200.0, 0):
        assert time.monotonic() < deadline, scene.commanded
        time.sleep(0.02)
    shown = scene.commanded_pose()
    assert shown is not None
    wxyz, position = shown
    T = RigKinematics(rig_config).T_world_tool(60.0, 200.0) @ mount_transform(rig_config.mounts[0])
    np.testing.assert_allclose(position, T[:3, 3], atol=1e-9)
    R_shown = Rotation.from_quat([*wxyz[1:], wxyz[0]]).as_matrix()
    np.testing.assert_allclose(R_shown, T[:3, :3], atol=1e-6)
    q_measured = scene.q_deg
    assert q_measured is not None and abs(q_measured[0] - 60) > 5  # still moving
