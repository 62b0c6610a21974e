"""The compose file: one service, the database on a volume, a token, a healthcheck."""

from __future__ import annotations

import yaml

from .conftest import REPO


def test_compose_file_structure() -> None:
    compose = yaml.safe_load((REPO / "docker-compose.yml").read_text())
    service = compose["services"]["imulab"]
    assert service["build"] == "."
    assert "IMULAB_TOKEN" in service["environment"]
    assert any(v.endswith(":/data") for v in service["volumes"])
    assert "imulab-data" in compose["volumes"]
    assert all(p.startswith("127.0.0.1:") for p in service["ports"])
    assert "/api/health" in " ".join(service["healthcheck"]["test"])
    dockerfile = (REPO / "Dockerfile").read_text()
    assert '--db", "/data/imulab.sqlite"' in dockerfile and "dialout" in dockerfile
