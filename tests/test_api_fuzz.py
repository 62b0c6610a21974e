"""The OpenAPI schema fuzzed with schemathesis: whatever a client sends, no 5xx.

A simulated rig is connected and one quick run with a fit is stored first, so generated
calls reach real resources as well as missing ones. (schemathesis's own pytest plugin does
not run under this pytest, so each operation's strategy drives a hypothesis test here.)
"""

from __future__ import annotations

import threading
from collections.abc import Iterator

import pytest
import schemathesis
from fastapi import FastAPI
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from schemathesis.checks import not_a_server_error

from imulab.server.app import create_app
from imulab.server.settings import ServerSettings
from tests.test_api import connect, wait_for_sweep

EXAMPLES_PER_OPERATION = 15


@pytest.fixture(scope="module")
def app(tmp_path_factory: pytest.TempPathFactory) -> Iterator[FastAPI]:
    db = tmp_path_factory.mktemp("fuzz") / "db.sqlite"
    application = create_app(ServerSettings(database=db, viser_port=None))
    with TestClient(application) as client:  # runs the lifespan: the app's state exists
        connect(client, seed=3)
        job = client.post("/api/sweeps", json={"plan": "quick"}).json()
        wait_for_sweep(client, job["id"])
        client.post(f"/api/runs/{job['id']}/fit", json={"method": "seed"})
        yield application
    # whatever the fuzzing started (sweeps of any size included) stopped with the app
    assert not [t.name for t in threading.enumerate() if t.name.startswith("rig-")]


def test_no_request_gets_a_server_error(app: FastAPI) -> None:
    state = app.state.imulab
    schema = schemathesis.openapi.from_asgi("/openapi.json", app)
    operations = [result.ok() for result in schema.get_all_operations()]
    assert len(operations) > 40
    failures: list[str] = []
    for operation in operations:

        @given(case=operation.as_strategy())
        @settings(
            max_examples=EXAMPLES_PER_OPERATION,
            deadline=None,
            database=None,
            derandomize=True,  # the same cases every run: CI does not flake on a new find
            suppress_health_check=list(HealthCheck),
        )
        def fuzz(case: schemathesis.Case) -> None:
            case.call_and_validate(checks=[not_a_server_error])

        try:
            fuzz()
        except Exception as exc:
            failures.append(f"{operation.method.upper()} {operation.path}: {exc}")
    assert not failures, "\n\n".join(failures)
    assert app.state.imulab is state  # the calls reached the app the fixture set up
