"""The compose file: one service with the built frontend, serial devices passed through, the
database on a volume, a token and a healthcheck; `docker compose config` where docker is."""

from __future__ import annotations

import os
import shutil
import subprocess

import yaml

from .conftest import REPO


def _compose_command() -> list[str] | None:
    if shutil.which("docker"):
        probe = subprocess.run(["docker", "compose", "version"], capture_output=True, timeout=30)
        if probe.returncode == 0:
            return ["docker", "compose"]
    found = shutil.which("docker-compose")
    return [found] if found else None


def test_compose_file_structure() -> None:
    compose = yaml.safe_load((REPO / "docker-compose.yml").read_text())
    assert list(compose["services"]) == ["imulab"]
    service = compose["services"]["imulab"]
    assert service["build"] == "."
    env = service["environment"]
    assert "IMULAB_TOKEN" in env and "?" in env["IMULAB_TOKEN"]  # refuses to start without
    # each passed-through device is where the server is told to look for it
    targets = {d.rsplit(":", 1)[1] for d in service["devices"]}
    assert targets == {env["IMULAB_SERVO_PORT"], env["IMULAB_IMU_PORT"]}
    assert any("dialout" in g for g in service["group_add"])
    assert any(v.endswith(":/data") for v in service["volumes"])
    assert "imulab-data" in compose["volumes"]
    assert all(p.startswith("127.0.0.1:") for p in service["ports"])
    assert "/api/health" in " ".join(service["healthcheck"]["test"])
    dockerfile = (REPO / "Dockerfile").read_text()
    assert '--db", "/data/imulab.sqlite"' in dockerfile and "dialout" in dockerfile
    assert "npm run build" in dockerfile and "frontend/dist" in dockerfile
    compose_cli = _compose_command()
    if compose_cli:  # the Compose v2 plugin, or the v1 `docker-compose`, where installed
        out = subprocess.run(
            [*compose_cli, "config", "--quiet"],
            cwd=REPO,
            env={**os.environ, "IMULAB_TOKEN": "check"},
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert out.returncode == 0, out.stderr


def test_the_server_takes_the_containers_device_paths() -> None:
    from imulab.server.settings import ServerSettings
    from imulab.server.state import AppState

    state = AppState(
        ServerSettings(database=":memory:", viser_port=None, servo_port="/dev/ttyDXL",
                       imu_port="/dev/ttyIMU")
    )  # fmt: skip
    try:
        assert state.rig_config.ports.servos == "/dev/ttyDXL"
        assert state.rig_config.ports.imu == "/dev/ttyIMU"
    finally:
        state.close()
