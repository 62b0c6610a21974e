"""The rig's calibration is the rig's (issue 17.3): stored per rig with its history, shown
on /api/rig/calibration, the prior of the rig's next fit, the kinematics of the live view
and the 3D scene, and a drift between sweeps flagged — across a server restart too."""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from fastapi.testclient import TestClient

from imulab.rig.config import RigGeometry
from imulab.rig.kinematics import level_from_base
from imulab.server.app import create_app
from imulab.server.settings import ServerSettings
from imulab.so3 import wxyz_from_matrix

from .conftest import free_port, local_client
from .test_operator_flow import sweep_through_remounts
from .test_rig_calibration import CHECKED

BRACKET = Path("bracket-rig")  # the built-in config, by name


@contextmanager
def served(db: Path) -> Iterator[TestClient]:
    settings = ServerSettings(
        database=db, viser_port=free_port(), rig_config=BRACKET, rig_name="bench-a"
    )
    with local_client(create_app(settings)) as client:
        assert client.post("/api/rig/connect", json={"kind": "sim", "seed": 61, "speed": 1000})
        yield client


def state_of(client: TestClient) -> Any:
    return client.app.state.imulab  # type: ignore[attr-defined]


def fit_full(client: TestClient, run_id: str) -> dict[str, Any]:
    answer = client.post(f"/api/runs/{run_id}/fit", json={"method": "full"})
    assert answer.status_code == 201, answer.text
    return dict(answer.json())


def close_to(a: RigGeometry, b: dict[str, Any]) -> bool:
    return bool(
        np.allclose(a.servo2_axis_deg, b["servo2_axis_deg"])
        and np.allclose(a.base_tilt_deg, b["base_tilt_deg"])
    )


def test_the_rigs_calibration_is_kept_shown_used_and_watched(tmp_path: Path) -> None:
    db = tmp_path / "db.sqlite"
    with served(db) as client:
        health = client.get("/api/rig/calibration").json()
        assert health == {"rig": "bench-a/sim", "latest": None, "history": [], "drift": []}
        run_id, _ = sweep_through_remounts(client, {"plan": CHECKED.model_dump()})
        first = fit_full(client, run_id)
        health = client.get("/api/rig/calibration").json()
        latest = health["latest"]
        assert latest["run_id"] == run_id and latest["calibration_id"] == first["id"]
        rig_cal = latest["calibration"]
        assert rig_cal == first["calibration"]["report"]["rig"]  # the same fit's
        assert 0.45 < rig_cal["geometry"]["servo2_axis_deg"][0] < 0.55  # the build: 0.5°
        assert any("off square" in w for w in rig_cal["words"]) and health["drift"] == []
        # the 3D view draws the rig as calibrated: the base tilted, its chain bent
        scene = state_of(client).scene
        assert scene.geometry is not None and close_to(scene.geometry, rig_cal["geometry"])
        tilt = level_from_base(np.asarray(rig_cal["geometry"]["base_tilt_deg"]))
        world = scene._handles["world"].wxyz
        assert np.allclose(np.abs(np.dot(world, wxyz_from_matrix(tilt))), 1.0, atol=1e-6)
        # the live fusion compares with the rig as calibrated
        client.post(f"/api/calibrations/{first['id']}/activate")
        fusion = state_of(client).view.fusion
        assert close_to(fusion.kinematics.geometry, rig_cal["geometry"])

        # a bracket loosened since: the stored calibration says 1° less than the rig is
        storage = state_of(client).storage
        loosened = json.loads(json.dumps(rig_cal))
        loosened["geometry"]["servo2_axis_deg"][0] -= 1.0  # (the fit then drops that prior)
        storage.add_rig_calibration("bench-a/sim", run_id, None, json.dumps(loosened))
        again, _ = sweep_through_remounts(client, {"plan": "quick"})  # one mount this time
        second = fit_full(client, again)["calibration"]
        notes = second["report"]["notes"]
        assert any("loosened bracket" in n for n in notes), notes
        health = client.get("/api/rig/calibration").json()
        assert len(health["history"]) == 3 and health["latest"]["run_id"] == again
        assert any("servo2 axis deg[0]" in d for d in health["drift"])
        # the one-mount sweep held servo 2's axial field at the rig's last calibration
        axial = health["latest"]["calibration"]["geometry"]["servo2_field_uT"][2]
        assert axial == loosened["geometry"]["servo2_field_uT"][2]
        # another rig on the same database has its own (none yet)
        other = client.get("/api/rig/calibration", params={"rig": "bench-b/sim"}).json()
        assert other["latest"] is None and other["history"] == []
        latest = health["latest"]["calibration"]["geometry"]

    with served(db) as client:  # a restarted server draws the rig as last calibrated
        scene = state_of(client).scene
        assert scene.geometry is not None and close_to(scene.geometry, latest)
        assert len(client.get("/api/rig/calibration").json()["history"]) == 3


def test_the_rig_calibration_needs_a_rig(tmp_path: Path) -> None:
    settings = ServerSettings(database=tmp_path / "db.sqlite", viser_port=None)
    with local_client(create_app(settings)) as client:
        answer = client.get("/api/rig/calibration")
        assert answer.status_code == 409 and "no rig is connected" in answer.json()["detail"]
        long = client.get("/api/rig/calibration", params={"rig": "x" * 400})
        assert long.status_code == 422
