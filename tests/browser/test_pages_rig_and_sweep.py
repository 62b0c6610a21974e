"""The operator console's rig, plan and sweep pages in a real browser (Debian's Chromium
driven by Playwright), against a server on the simulated rig: connecting and jogging, the
plan editor and optimizer, sweeps with a remount, a static hold, the live plots, the 3D view
through the app's own port.

Each test runs alone as well as in any order: it opens a fresh page, and what it needs comes
from fixtures built through the API (tests/browser/conftest.py), never from an earlier test.
States are driven by pauses, remount prompts and a slow simulated clock, never by waiting a
while. Screenshots land in test-artifacts/ for a person to look at (and the operator's guide).
"""

from __future__ import annotations

import re
import time
from pathlib import Path

import pytest
from playwright.sync_api import Page, WebSocket, expect

from tests.browser.console import (
    SEED,
    SPEED,
    call,
    open_page,
    plan_the_two_mount_grid,
    shot,
)
from tests.conftest import ARTIFACTS, HUNG_S, REPO, free_port, served_imulab

# its own server and browser on one worker, beside the other browser module
pytestmark = [pytest.mark.browser, pytest.mark.xdist_group("browser_rig")]


def test_rig_page_connects_reads_servo_health_jogs_and_frees_the_arm(
    server: str, page: Page
) -> None:
    call(f"{server}/api/rig/disconnect", "POST")
    open_page(page, server, "rig")
    expect(page.locator("#rig-status")).to_have_text("no rig")
    page.fill("#rig-seed", str(SEED))
    page.fill("#rig-speed", str(SPEED))
    page.click("#connect")
    expect(page.locator("#rig-status")).to_contain_text("sim rig")
    expect(page.locator("#rig-info")).to_contain_text(f"device sim-imu-{SEED}")
    health = page.locator("#health tbody tr")
    expect(health).to_have_count(2)
    expect(health.first).to_contain_text("12.0 V")
    page.locator("#jog-q1").fill("60")
    page.locator("#jog-q2").fill("200")
    page.click("#jog")
    # the status follows the move to its end: where the arm got to, not "moving to…"
    arrived = page.locator("#jog-status")
    expect(arrived).to_contain_text(
        re.compile(r"^at q1 = (59\.[5-9]|60\.[0-4])°, q2 = (199\.[5-9]|200\.[0-4])°")
    )
    expect(arrived).to_contain_text("asked for 60°, 200°")
    expect(health.nth(0).locator("td").nth(2)).to_have_text(re.compile(r"^(59\.[5-9]|60\.[0-4])°$"))
    shot(page, "page-rig")
    # a reloaded page: the sliders stand where the arm is, the form shows the connected rig
    open_page(page, server, "rig")
    expect(page.locator("#jog-q1")).to_have_value("60")
    expect(page.locator("#jog-q2")).to_have_value("200")
    expect(page.locator("#rig-speed")).to_have_value(str(SPEED))
    expect(page.locator("#rig-seed")).to_have_value(str(SEED))
    # a new clock speed applies when changed, without a Connect, and shows after a reload
    page.fill("#rig-speed", "3")
    page.locator("#rig-speed").dispatch_event("change")
    expect(page.locator("#rig-info")).to_contain_text("clock × 3")
    assert call(f"{server}/api/rigs")["connected"]["clock_speed"] == 3
    open_page(page, server, "rig")
    expect(page.locator("#rig-speed")).to_have_value("3")
    page.fill("#rig-speed", str(SPEED))
    page.locator("#rig-speed").dispatch_event("change")
    expect(page.locator("#rig-info")).to_contain_text(f"clock × {SPEED}")
    page.click("#torque-off")
    expect(page.locator("#jog-status")).to_contain_text("torque off")
    expect(health.first.locator("td").nth(5)).to_have_text("0 %")
    # the operator declares a remount done by hand, and takes it back
    page.select_option("#mount-select", "1")
    page.click("#mount-declare")
    expect(page.locator("#mount-status")).to_contain_text("mount 1 (quarter turn about tool x)")
    page.select_option("#mount-select", "0")
    page.click("#mount-declare")
    expect(page.locator("#mount-status")).to_contain_text("The IMU is on mount 0 (flat)")
    # a simulated rig offers its faults for rehearsal
    expect(page.locator("#panel-faults")).to_be_visible()
    expect(page.locator("#fault-status")).to_have_text("no fault injected")


def test_plan_page_predicts_what_a_grid_determines_and_previews_it(server: str, page: Page) -> None:
    open_page(page, server, "plan")
    page.select_option("#plan-preset", "quick")
    page.fill("#q2-step", "75")  # 0, 75, …, 300: five columns
    page.fill("#plan-mounts", "1")
    page.click("#plan-check")
    expect(page.locator("#plan-summary")).to_contain_text("20 poses")
    expect(page.locator("#plan-notes")).to_contain_text("Remount the IMU as mount 1")
    # acc M[·,z]: one mount; the rig's own parameters are listed too
    expect(page.locator("#plan-std tr.warn:not(.rig)")).to_have_count(3)
    expect(page.locator("#plan-std tr.rig").first).to_contain_text("rig base tilt x")
    expect(page.locator("#plan-grid-plot canvas")).to_have_count(1)
    # every pose is drawn, those that share a q1 column too (4 columns of 5)
    expect(page.locator("#plan-grid-plot")).to_have_attribute("data-points", "20")
    page.fill("#plan-mounts", "2")
    expect(page.locator("#plan-use")).to_be_disabled()  # an edit needs a new check
    page.click("#plan-check")
    expect(page.locator("#plan-summary")).to_contain_text("40 poses over 2 mounts")
    expect(page.locator("#plan-grid-plot")).to_have_attribute("data-points", "40")  # both mounts
    expect(page.locator("#plan-std tr.warn:not(.rig)")).to_have_count(0)
    expect(page.locator("#plan-notes")).to_contain_text("Every parameter")
    shot(page, "page-plan", full_page=True)
    # errors in words naming the field: the value typed, no status code, no JSON
    status = page.locator("#plan-status")
    page.fill("#q1-stop", "400")
    page.click("#plan-check")
    expect(status).to_have_text(
        "q1 stop 400° is outside the joint's limits 0–270° (its grid reaches 360°)"
    )
    expect(status).to_have_attribute("data-kind", "error")
    page.fill("#q1-stop", "270")
    page.fill("#q1-step", "0")
    page.click("#plan-check")
    expect(status).to_have_text("q1 step: must be greater than 0")
    page.fill("#q1-step", "90")
    page.click("#plan-check")
    expect(page.locator("#plan-use")).to_be_enabled()
    # the preview's small axes belong to the Plan page: leaving it clears them
    with page.expect_request(
        lambda r: r.method == "DELETE" and r.url.endswith("/api/plans/preview")
    ):
        page.click("#plan-use")
    expect(page.locator("body")).to_have_attribute("data-page", "sweep")
    expect(page.locator("#plan")).to_have_value("custom")
    expect(page.locator("#mounts")).to_have_value("2")
    expect(page.locator("#hold-row")).to_be_hidden()  # a grid, not a hold


def test_sweep_page_runs_the_plan_through_a_remount_and_fills_the_pose_grid(
    rig: str, page: Page
) -> None:
    server = rig
    plan_the_two_mount_grid(page, server)
    page.click("#plan-use")
    expect(page.locator("#plan")).to_have_value("custom")
    page.click("#start")
    cells = page.locator("#pose-grid .cell")
    expect(cells).to_have_count(40)
    expect(page.locator("#remount")).to_be_visible()
    # the sweep waits for the remount: a reloaded page shows it, its mounts and the prompt
    open_page(page, server, "sweep")
    expect(page.locator("#remount")).to_be_visible()
    expect(page.locator("#remount-text")).to_contain_text("mount 1")
    expect(page.locator("#mounts")).to_have_value("2")
    expect(page.locator("#hold-row")).to_be_hidden()
    expect(page.locator("#pose-grid .cell.done")).to_have_count(20)
    shot(page, "page-sweep-remount")
    page.click("#remounted")
    expect(page.locator("#sweep-status")).to_contain_text("success")
    expect(page.locator("#sweep-status")).to_contain_text("40 / 40")
    expect(page.locator("#pose-grid .cell.done")).to_have_count(40)

    # the server knows the IMU now sits on mount 1, across a reconnect too; a slow clock
    # (half real time) makes each pose's phases last seconds, so the page can be watched
    open_page(page, server, "rig")
    expect(page.locator("#mount-status")).to_contain_text("The IMU is on mount 1")
    page.fill("#rig-speed", "0.5")
    page.click("#connect")
    expect(page.locator("#rig-info")).to_contain_text("clock × 0.5")
    expect(page.locator("#mount-status")).to_contain_text("The IMU is on mount 1")

    open_page(page, server, "sweep")
    page.select_option("#plan", "seed")
    page.fill("#mounts", "1")
    page.click("#start")
    # a second sweep starts on mount 0: it asks for that remount before its first pose
    expect(page.locator("#remount")).to_be_visible()
    expect(page.locator("#remount-text")).to_contain_text("is on mount 1")
    expect(page.locator("#remount-text")).to_contain_text("as mount 0")
    expect(page.locator("#pose-grid .cell.done")).to_have_count(0)
    shot(page, "page-sweep-second-remount")
    page.click("#remounted")
    expect(page.locator("#sweep-phase")).to_contain_text(
        re.compile("moving|waiting to settle|recording")
    )
    expect(page.locator("#job-pill")).to_be_visible()
    page.click("#pause")
    expect(page.locator("#sweep-status")).to_contain_text("paused")
    done = page.locator("#pose-grid .cell.done").count()
    assert 0 < done < 868
    shot(page, "page-sweep-paused")
    page.click("#abort")
    expect(page.locator("#sweep-status")).to_contain_text("aborted")
    expect(page.locator("#job-pill")).to_be_hidden()


def test_live_page_plots_the_stream_with_the_imus_temperature(rig: str, page: Page) -> None:
    open_page(page, rig, "live")
    expect(page.locator("#live-rate")).not_to_have_text(re.compile("^0 samples"))
    expect(page.locator("#q-readout")).to_contain_text("q1 =")
    expect(page.locator("#temp-readout")).to_contain_text(re.compile(r"IMU \d+\.\d °C"))
    for plot in ("acc", "gyro", "mag"):
        expect(page.locator(f"#plot-{plot} canvas")).to_have_count(1)
        # the y axis reads several values, not one "0" (a gyroscope at rest spans little)
        expect(page.locator(f"#plot-{plot} .uplot")).to_have_attribute(
            "data-y-ticks", re.compile(r"^\S+( \S+){2,}$")
        )
    page.select_option("#live-window", "5")
    shot(page, "page-live")


def test_a_bad_connect_shows_the_servers_message(rig: str, page: Page) -> None:
    open_page(page, rig, "rig")
    page.evaluate("""() => { const s = document.querySelector('#rig-kind');
                             s.add(new Option('robot', 'robot')); s.value = 'robot'; }""")
    page.click("#connect")
    expect(page.locator("#rig-info")).to_contain_text(re.compile(r"^unknown rig 'robot'"))


def test_a_static_hold_from_the_sweep_page_and_its_noise_on_the_results_page(
    rig: str, page: Page
) -> None:
    server = rig
    open_page(page, server, "sweep")
    expect(page.locator("#hold-row")).to_be_hidden()
    page.select_option("#plan", "static")
    expect(page.locator("#hold-row")).to_be_visible()
    expect(page.locator("#plan-info")).to_contain_text("a static hold")
    expect(page.locator("#plan-info")).to_contain_text(
        "a random walk shows once a ninth of the hold reaches twice the τ where it overtakes "
        "the white noise"
    )
    page.fill("#hold-min", "2")
    page.click("#start")
    # this hold's own end (an earlier sweep's "success" may still be on the page)
    expect(page.locator("#sweep-status")).to_contain_text("2.0 of 2 min held")
    expect(page.locator("#sweep-status")).to_contain_text("success")
    open_page(page, server, "results")
    held = page.locator("#runs tbody tr").first  # the newest run
    held.click()
    page.click("#noise-analyse")
    expect(page.locator("#noise-status")).to_contain_text("h at 67.76 Hz")
    expect(page.locator("#noise-table tbody tr")).to_have_count(9)  # three sensors × x, y, z
    # two minutes determine no random walk: the bound they allow and the capture it needs
    expect(page.locator("#noise-table")).to_contain_text(
        re.compile(r"not determined \(≤ \S+ g/√s; \d+\.\d h would show that\)")
    )
    for sensor in ("gyroscope", "accelerometer"):
        expect(page.locator(f"#plot-allan-{sensor} canvas")).to_have_count(1)
    expect(page.locator("#download-imu-yaml")).to_be_visible()
    page.locator("#panel-noise").screenshot(path=str(ARTIFACTS / "panel-noise.png"))


def test_the_plan_page_optimizes_and_the_sweep_page_runs_an_adaptive_sweep(
    rig: str, page: Page
) -> None:
    server = rig
    open_page(page, server, "plan")
    page.fill("#plan-mounts", "2")
    page.fill("#opt-minutes", "1")
    page.click("#opt-budget")
    status = page.locator("#plan-status")
    expect(status).to_contain_text("poses chosen by imulab")
    summary = page.locator("#plan-summary")
    expect(summary).to_contain_text("predicted held-out orientation error")
    expect(summary).to_contain_text("the seed grid: 1736 poses")
    expect(page.locator("#plan-std thead")).to_contain_text("seed grid σ")
    # the editor shows the optimized plan, not the grid it started from; both mounts plotted
    expect(page.locator("#plan-preset")).to_have_value("optimized")
    expect(page.locator("#q1-start")).to_be_disabled()
    expect(page.locator("#q1-start")).to_have_value("")
    chosen = re.search(r"(\d+) poses chosen", status.inner_text())
    assert chosen is not None
    expect(page.locator("#plan-grid-plot")).to_have_attribute("data-points", chosen.group(1))
    shot(page, "page-plan-optimized", full_page=True)
    page.fill("#opt-minutes", "0.05")  # 3 s: too short, the shortest that would do is named
    page.click("#opt-budget")
    expect(status).to_contain_text("shortest budget")
    # the adaptive sweep on the Sweep page: its refits' predicted error and why it stopped
    call(f"{server}/api/rig/connect", "POST", {"kind": "sim", "seed": SEED, "speed": 50})
    open_page(page, server, "sweep")
    page.select_option("#plan", "adaptive")
    expect(page.locator("#adaptive-row")).to_be_visible()
    page.fill("#mounts", "1")
    page.fill("#adaptive-budget", "0.5")
    page.fill("#adaptive-target", "0")
    page.click("#start")
    expect(page.locator("#sweep-status")).to_contain_text("success")
    expect(page.locator("#panel-adaptive")).to_be_visible()
    expect(page.locator("#adaptive-summary")).to_contain_text("stopped: budget spent")
    expect(page.locator("#plot-adaptive canvas")).to_have_count(1)
    assert page.locator("#adaptive-table tbody tr").count() >= 2
    page.locator("#panel-adaptive").screenshot(path=str(ARTIFACTS / "panel-adaptive.png"))


def test_the_3d_view_comes_through_the_apps_own_port(page: Page, tmp_path: Path) -> None:
    """The rig in 3D (its own server: the one above has no 3D view), through the app's port
    and token rather than viser's; the rig is connected before the page opens, so the page
    is only watched while Chromium draws it in software (in a smaller window: every frame
    of it is drawn by the CPU, and this test's other work waits on it)."""
    page.set_viewport_size({"width": 960, "height": 700})
    dist = REPO / "frontend" / "dist"
    args = ["--viser-port", str(free_port()), "--db", str(tmp_path / "db.sqlite")]
    log = ARTIFACTS / "browser-3d-server.log"
    with served_imulab(*args, "--frontend", str(dist), "--rig", "", log=log) as (url, _):
        call(f"{url}/api/rig/connect", "POST", {"kind": "sim", "seed": SEED, "speed": SPEED})
        viser_frames: list[str] = []  # what the 3D view's websocket receives, and from where

        def watch(ws: WebSocket) -> None:
            ws.on("framereceived", lambda _: viser_frames.append(ws.url))

        page.on("websocket", watch)
        open_page(page, url, "rig")
        expect(page.frame_locator("#viser").locator("canvas").first).to_be_attached()
        assert page.locator("#viser").get_attribute("src") == "/viser/"
        expect(page.locator("#rig-status")).to_contain_text("sim rig")
        viser_ws = url.replace("http", "ws") + "/viser"
        deadline = time.monotonic() + HUNG_S  # its first frame may come after the canvas
        while viser_ws not in viser_frames:
            assert time.monotonic() < deadline, f"no frame through {viser_ws}: {viser_frames}"
            page.wait_for_timeout(100)  # Playwright delivers the page's events meanwhile
        shot(page, "page-rig-3d")
