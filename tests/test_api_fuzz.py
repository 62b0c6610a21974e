"""The OpenAPI schema fuzzed with schemathesis: whatever a client sends, no 5xx.

A simulated rig is connected and one quick run with a fit is stored first, so generated
calls reach real resources as well as missing ones. (schemathesis's own pytest plugin does
not run under this pytest, so each operation's strategy drives a hypothesis test here.)
"""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator
from typing import Any, get_args

import pytest
import schemathesis
from fastapi import FastAPI
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from schemathesis.checks import not_a_server_error

from imulab.jobs import JobKind
from imulab.server.app import create_app
from imulab.server.settings import ServerSettings
from tests.conftest import LocalClient, local_client
from tests.test_api import connect, wait_for_sweep

# Its module-scoped fixtures are built once: all its tests on one worker.
pytestmark = pytest.mark.xdist_group("api_fuzz")

EXAMPLES_PER_OPERATION = 15
FUZZ_CALL_TIMEOUT_S = 120.0
# Numbers JSON should not carry or no field can hold: NaN and infinity (Python's JSON reads
# them, and 1e400 as infinity), the largest and smallest doubles, integers past 64 bits.
EXTREMES = ["NaN", "Infinity", "-Infinity", "1e400", "1e308", "-1e308", "1e-320", "1" + "0" * 30]


@pytest.fixture(scope="module")
def app(tmp_path_factory: pytest.TempPathFactory) -> Iterator[FastAPI]:
    db = tmp_path_factory.mktemp("fuzz") / "db.sqlite"
    # schemathesis calls the app by the name "testserver": the server is told to answer it
    application = create_app(
        ServerSettings(database=db, viser_port=None, allowed_hosts=("testserver",))
    )
    with local_client(application) as client:  # runs the lifespan: the app's state exists
        connect(client, seed=3)
        job = client.post("/api/sweeps", json={"plan": "quick"}).json()
        wait_for_sweep(client, job["id"])
        client.post(f"/api/runs/{job['id']}/fit", json={"method": "seed"})
        yield application
    # whatever the fuzzing started (sweeps of any size included) stopped with the app
    assert not [t.name for t in threading.enumerate() if t.name.startswith("rig-")]


def cancel_what_it_started(app: FastAPI) -> None:
    """Cancel the jobs an operation's fuzzing started (sweeps of any size, optimizations,
    trainings): what they stored stays for the next operations to meet, but their work no
    longer runs on beside every later call (it took half the test's time)."""
    jobs = app.state.imulab.jobs
    for kind in get_args(JobKind):
        for job in jobs.running(kind):
            job.cancel()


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
            # what is asserted is the status; the time a loaded machine takes is not (long
            # work is a job, answered at once: test_plan_optimize_jobs, bench/)
            case.call_and_validate(checks=[not_a_server_error], timeout=FUZZ_CALL_TIMEOUT_S)

        try:
            fuzz()
        except Exception as exc:
            failures.append(f"{operation.method.upper()} {operation.path}: {exc}")
        cancel_what_it_started(app)
    assert not failures, "\n\n".join(failures)
    assert app.state.imulab is state  # the calls reached the app the fixture set up


def _numbers_to_markers(value: Any, picks: list[str], draw: Any) -> Any:
    """`value` with some of its numbers swapped for markers of EXTREMES (drawn)."""
    if isinstance(value, bool):
        return value
    if isinstance(value, int | float):
        choice = draw(st.sampled_from([None, *EXTREMES]))
        if choice is None:
            return value
        picks.append(choice)
        return f"@@{len(picks) - 1}@@"
    if isinstance(value, dict):
        return {k: _numbers_to_markers(v, picks, draw) for k, v in value.items()}
    if isinstance(value, list):
        return [_numbers_to_markers(v, picks, draw) for v in value]
    return value


def test_no_json_body_with_non_finite_or_huge_numbers_gets_a_server_error(app: FastAPI) -> None:
    schema = schemathesis.openapi.from_asgi("/openapi.json", app)
    operations = [
        op
        for op in (result.ok() for result in schema.get_all_operations())
        if op.body and op.method.upper() != "GET"
    ]
    assert len(operations) >= 8  # connect, jog, torque, plans, sweeps, fits, training
    failures: list[str] = []
    with LocalClient(app, base_url="http://testserver") as client:
        for operation in operations:

            @given(case=operation.as_strategy(), data=st.data())
            @settings(
                max_examples=EXAMPLES_PER_OPERATION,
                deadline=None,
                database=None,
                derandomize=True,
                suppress_health_check=list(HealthCheck),
            )
            def fuzz(case: schemathesis.Case, data: st.DataObject) -> None:
                if not isinstance(case.body, dict):
                    return
                picks: list[str] = []
                text = json.dumps(_numbers_to_markers(case.body, picks, data.draw))
                for i, literal in enumerate(picks):
                    text = text.replace(f'"@@{i}@@"', literal)
                response = client.request(
                    case.method,
                    case.formatted_path,
                    params=case.query,
                    content=text,
                    headers={"Content-Type": "application/json"},
                )
                assert response.status_code < 500, f"{response.status_code} for {text[:300]}"
                response.json()  # the answer itself is valid JSON (no NaN echoed back)

            try:
                fuzz()
            except Exception as exc:
                failures.append(f"{operation.method.upper()} {operation.path}: {exc}")
            cancel_what_it_started(app)
        client.post("/api/rig/disconnect")  # the rigs its connects started end here
    assert not failures, "\n\n".join(failures)
