"""The browser tests' fixtures: a server on the simulated rig, one Chromium per module, a
fresh page per test, the rig connected, and a two-mount run with its fits. Module-scoped,
so each test module (its own xdist group, its own worker) has its own server and browser."""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest
from playwright.sync_api import Browser, Page, sync_playwright

from tests.browser.console import (
    CHROMIUM,
    CHROMIUM_FLAGS,
    GRID_PLAN,
    HANG_S,
    SEED,
    SPEED,
    call,
    sweep_through,
)
from tests.conftest import ARTIFACTS, HUNG_S, REPO, served_imulab


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    dist = REPO / "frontend" / "dist"
    assert (dist / "index.html").is_file(), "frontend not built: run `make frontend`"
    db = tmp_path_factory.mktemp("browser") / "db.sqlite"
    ARTIFACTS.mkdir(exist_ok=True)
    # No 3D view here: Chromium draws it in software in the page's own process, and on two
    # loaded cores that can stall the page for longer than any wait (the 3D view has its
    # own test and server below).
    args = ["--no-3d", "--db", str(db), "--frontend", str(dist)]
    with served_imulab(*args, "--rig", "", log=ARTIFACTS / "browser-server.log") as (url, _):
        yield url


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    ARTIFACTS.mkdir(exist_ok=True)
    with sync_playwright() as p:
        chromium = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS)
        yield chromium
        chromium.close()


@pytest.fixture
def page(browser: Browser) -> Iterator[Page]:
    """A fresh page (its own context) for each test: nothing carries over in the browser."""
    context = browser.new_context(viewport={"width": 1400, "height": 1000}, accept_downloads=True)
    # every action (a click, a screenshot of the 3D view drawn in software) waits as long as an
    # expectation: Playwright's 30 s ran out for a screenshot with two busy loops on 2 cores
    context.set_default_timeout(HUNG_S * 1000)
    context.set_default_navigation_timeout(HUNG_S * 1000)
    yield context.new_page()
    context.close()


@pytest.fixture
def rig(server: str) -> str:
    """The simulated rig connected (part 5, clock × 20) with the IMU on mount 0, whatever a
    test before left (a sweep it left running is aborted first)."""
    for job in call(f"{server}/api/sweeps"):
        if job["exit_status"] is None:
            call(f"{server}/api/sweeps/{job['id']}", "DELETE")
    deadline = time.monotonic() + HANG_S
    while any(j["exit_status"] is None for j in call(f"{server}/api/sweeps")):
        assert time.monotonic() < deadline, "a sweep does not stop"
        time.sleep(0.2)
    call(f"{server}/api/rig/connect", "POST", {"kind": "sim", "seed": SEED, "speed": SPEED})
    call(f"{server}/api/rig/mount", "POST", {"mount": 0})  # the IMU flat, as a sweep starts
    return server


@pytest.fixture(scope="module")
def two_mount_run(server: str) -> str:
    """A completed sweep of the two-mount grid on part 5."""
    call(f"{server}/api/rig/connect", "POST", {"kind": "sim", "seed": SEED, "speed": SPEED})
    return sweep_through(server, {"plan": GRID_PLAN, "mounts": 2})


@pytest.fixture(scope="module")
def fitted(server: str, two_mount_run: str) -> dict[str, str]:
    """The two-mount run fitted by the seed and the full method: {method: calibration id}."""
    return {
        m: call(f"{server}/api/runs/{two_mount_run}/fit", "POST", {"method": m})["id"]
        for m in ("seed", "full")
    }
