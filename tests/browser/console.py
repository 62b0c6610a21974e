"""What the browser tests share: Chromium's flags, the console's plans and the helpers that
drive the server's API and the pages (the fixtures are in conftest.py)."""

from __future__ import annotations

import json
import time
import urllib.request
from typing import Any

from playwright.sync_api import Page, expect

from tests.conftest import ARTIFACTS, HUNG_S

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
# Chromium renders the 3D view in software here, in the same process as the page: on two
# loaded cores that can hold the page's script up for seconds, so allow for it.
# An expectation gives up only after HUNG_S: met, it returns at once; on a loaded CI machine
# the page is slower, never wrong.
expect.set_options(timeout=HUNG_S * 1000)
HANG_S = 120.0  # a limit for a hang in the fixtures' API loops, not a pace
SEED, SPEED = 5, 20
# the Plan page's two-mount grid: q1 0–270° in 90° steps, q2 0–300° in 75°: 20 poses a mount
GRID_PLAN = {
    "name": "custom",
    "q1": {"start_deg": 0, "stop_deg": 270, "step_deg": 90},
    "q2": {"start_deg": 0, "stop_deg": 300, "step_deg": 75},
    "samples_per_pose": 20,
    "settle_s": 0.3,
    "mounts": 2,
}


def call(url: str, method: str = "GET", body: Any = None) -> Any:
    data = None if body is None else json.dumps(body).encode()
    request = urllib.request.Request(
        url, data=data, method=method, headers={"Content-Type": "application/json"}
    )
    with urllib.request.urlopen(request, timeout=HUNG_S) as response:
        text = response.read()
    return json.loads(text) if text else None


def get_json(url: str) -> Any:
    return call(url)


def sweep_through(server: str, body: dict[str, Any]) -> str:
    """Run a sweep through the API, confirming each remount it asks for; its run id."""
    job = call(f"{server}/api/sweeps", "POST", body)
    deadline = time.monotonic() + HANG_S
    while job["exit_status"] is None:
        assert time.monotonic() < deadline, job
        time.sleep(0.2)
        job = call(f"{server}/api/sweeps/{job['id']}")
        if job["remount"]:
            call(f"{server}/api/sweeps/{job['id']}/remounted", "POST", {})
    assert job["exit_status"] == "success", job
    return str(job["run_id"])


def open_page(page: Page, url: str, tab: str = "rig") -> None:
    page.goto(f"{url}/#{tab}")
    expect(page.locator("body")).to_have_attribute("data-ready", "true")
    expect(page.locator("body")).to_have_attribute("data-page", tab)


def shot(page: Page, name: str, full_page: bool = False) -> None:
    page.screenshot(path=str(ARTIFACTS / f"{name}.png"), full_page=full_page)


def plan_the_two_mount_grid(page: Page, server: str) -> None:
    """The Plan page's editor set to GRID_PLAN and checked."""
    open_page(page, server, "plan")
    page.select_option("#plan-preset", "quick")
    page.fill("#q1-start", "0")
    page.fill("#q1-stop", "270")
    page.fill("#q1-step", "90")
    page.fill("#q2-step", "75")  # 0, 75, …, 300: five columns
    page.fill("#plan-mounts", "2")
    page.click("#plan-check")
    expect(page.locator("#plan-summary")).to_contain_text("40 poses over 2 mounts")
