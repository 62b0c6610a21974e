"""The operator flow in a real browser (Debian's Chromium driven by Playwright).

Screenshots land in test-artifacts/ for a person to look at.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from playwright.sync_api import Page, expect, sync_playwright

from imulab.calibration.contract import parse_calibration

from .conftest import ARTIFACTS, REPO, free_port

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
pytestmark = pytest.mark.browser
# Chromium renders the 3D view in software here, in the same process as the page: on two
# loaded cores that can hold the page's script up for seconds, so allow for it.
expect.set_options(timeout=20_000)


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    dist = REPO / "frontend" / "dist"
    assert (dist / "index.html").is_file(), "frontend not built: run `make frontend`"
    port, viser_port = free_port(), free_port()
    db = tmp_path_factory.mktemp("browser") / "db.sqlite"
    exe = Path(sys.executable).with_name("imulab")
    ARTIFACTS.mkdir(exist_ok=True)
    log = (ARTIFACTS / "browser-server.log").open("w")
    proc = subprocess.Popen(
        [
            str(exe),
            "serve",
            "--port",
            str(port),
            "--viser-port",
            str(viser_port),
            "--db",
            str(db),
            "--frontend",
            str(dist),
            "--rig",
            "",
        ],
        stdout=log,
        stderr=subprocess.STDOUT,
        env={**os.environ, "IMULAB_TOKEN": ""},
    )
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 30
    while True:
        try:
            with urllib.request.urlopen(url + "/api/health", timeout=1):
                break
        except OSError:
            if proc.poll() is not None or time.monotonic() > deadline:
                proc.kill()
                log.close()
                log_text = (ARTIFACTS / "browser-server.log").read_text()
                raise AssertionError(f"server did not start: {log_text}") from None
            time.sleep(0.2)
    yield url
    proc.terminate()
    proc.wait(15)
    log.close()


@pytest.fixture(scope="module")
def page() -> Iterator[Page]:
    ARTIFACTS.mkdir(exist_ok=True)
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS)
        context = browser.new_context(
            viewport={"width": 1400, "height": 1000}, accept_downloads=True
        )
        yield context.new_page()
        browser.close()


def open_page(page: Page, url: str) -> None:
    page.goto(url)
    expect(page.locator("body")).to_have_attribute("data-ready", "true")


def test_operator_flow_connect_sweep_watch_fit_download(
    server: str, page: Page, tmp_path: Path
) -> None:
    open_page(page, server)
    expect(page.locator("#rig-status")).to_have_text("no rig")
    page.fill("#rig-seed", "5")
    page.fill("#rig-speed", "20")
    page.click("#connect")
    expect(page.locator("#rig-status")).to_contain_text("sim rig")

    # live data flows before anything moves
    expect(page.locator("#live-rate")).not_to_have_text("0 samples/s shown", timeout=10000)
    expect(page.locator("#q-readout")).to_contain_text("q1 =")

    page.select_option("#plan", "quick")
    page.click("#start")
    expect(page.locator("#sweep-status")).to_contain_text("running", timeout=10000)
    page.screenshot(path=str(ARTIFACTS / "operator-sweep-running.png"))
    expect(page.locator("#sweep-status")).to_contain_text("success", timeout=60000)
    expect(page.locator("#sweep-status")).to_contain_text("24 / 24")

    # the 3D view is viser's client, served on its own port
    viser_src = page.locator("#viser").get_attribute("src")
    assert viser_src is not None and viser_src.startswith("http://127.0.0.1:")
    expect(page.frame_locator("#viser").locator("canvas").first).to_be_attached(timeout=20000)

    row = page.locator("#runs tbody tr").first
    expect(row).to_have_class("selected")
    page.click("#fit")
    expect(page.locator("#fit-status")).to_contain_text("calibration cal-", timeout=20000)
    # one mount: the full method says what it cannot determine and which remount fixes it
    result = page.locator("#fit-result")
    expect(result).to_contain_text("this sweep does not determine M[x,z], M[y,z], M[z,z]")
    expect(result).to_contain_text("Remount the IMU as mount 1")
    # 24 poses visit too few directions for the magnetometer's coverage gate
    mag_gate = page.locator(".gate[data-sensor=magnetometer]")
    expect(mag_gate).to_contain_text("FAIL")
    expect(mag_gate.locator("li.fail")).to_have_text(re.compile(r"^coverage percent"))
    expect(page.locator(".gate[data-sensor=accelerometer]")).to_contain_text("PASS")
    page.screenshot(path=str(ARTIFACTS / "operator-fit.png"), full_page=True)

    with page.expect_download() as info:
        page.click("#download-json")
    path = tmp_path / "calibration.json"
    info.value.save_as(path)
    cal = parse_calibration(path.read_text())

    with page.expect_download() as header_info:
        page.click("#download-header")
    assert "IMULAB_ACC_MATRIX" in Path(header_info.value.path()).read_text()

    page.click("#activate-live")
    expect(page.locator("#live-mode")).to_contain_text("calibrated, cal-", timeout=10000)
    # the fused orientation, with its angle to the rig's
    expect(page.locator("#fused-readout")).to_contain_text("from the rig's")
    page.screenshot(path=str(ARTIFACTS / "operator-fused.png"))

    run_id = row.get_attribute("data-run")
    with urllib.request.urlopen(f"{server}/api/runs/{run_id}/truth") as response:
        truth = json.loads(response.read())["calibration"]
    np.testing.assert_allclose(cal.gyroscope.bias, truth["gyroscope"]["bias"], atol=0.1)
    np.testing.assert_allclose(
        cal.accelerometer.bias[:2], truth["accelerometer"]["bias"][:2], atol=0.01
    )


def test_a_bad_connect_shows_the_servers_message(server: str, page: Page) -> None:
    open_page(page, server)
    page.evaluate("""() => { const s = document.querySelector('#rig-kind');
                             s.add(new Option('robot', 'robot')); s.value = 'robot'; }""")
    page.click("#connect")
    expect(page.locator("#rig-info")).to_contain_text("404: unknown rig 'robot'")
