"""Each page of the operator console in a real browser (Debian's Chromium driven by
Playwright), in the order an operator uses them, against a server on the simulated rig.

Screenshots land in test-artifacts/ for a person to look at (and for the operator's guide).
"""

from __future__ import annotations

import json
import re
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from playwright.sync_api import Page, WebSocket, expect, sync_playwright

from imulab.calibration.contract import parse_calibration

from .conftest import ARTIFACTS, REPO, free_port, served_imulab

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
    db = tmp_path_factory.mktemp("browser") / "db.sqlite"
    ARTIFACTS.mkdir(exist_ok=True)
    args = ["--viser-port", str(free_port()), "--db", str(db), "--frontend", str(dist)]
    with served_imulab(*args, "--rig", "", log=ARTIFACTS / "browser-server.log") as (url, _):
        yield url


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


def open_page(page: Page, url: str, tab: str = "rig") -> None:
    page.goto(f"{url}/#{tab}")
    expect(page.locator("body")).to_have_attribute("data-ready", "true")
    expect(page.locator("body")).to_have_attribute("data-page", tab)


def get_json(url: str) -> Any:
    with urllib.request.urlopen(url, timeout=10) as response:
        return json.loads(response.read())


def shot(page: Page, name: str, full_page: bool = False) -> None:
    page.screenshot(path=str(ARTIFACTS / f"{name}.png"), full_page=full_page)


def test_rig_page_connects_reads_servo_health_jogs_and_frees_the_arm(
    server: str, page: Page
) -> None:
    viser_frames: list[str] = []  # what the 3D view's websocket receives, and from where

    def watch(ws: WebSocket) -> None:
        ws.on("framereceived", lambda _: viser_frames.append(ws.url))

    page.on("websocket", watch)
    open_page(page, server, "rig")
    expect(page.locator("#rig-status")).to_have_text("no rig")
    page.fill("#rig-seed", "5")
    page.fill("#rig-speed", "20")
    page.click("#connect")
    expect(page.locator("#rig-status")).to_contain_text("sim rig")
    expect(page.locator("#rig-info")).to_contain_text("device sim-imu-5")
    health = page.locator("#health tbody tr")
    expect(health).to_have_count(2)
    expect(health.first).to_contain_text("12.0 V")
    page.locator("#jog-q1").fill("60")
    page.locator("#jog-q2").fill("200")
    page.click("#jog")
    expect(page.locator("#jog-status")).to_contain_text("moving to q1 = 60°, q2 = 200°")
    # the servos get there: the health table reads the angles back
    expect(health.nth(0).locator("td").nth(2)).to_have_text(re.compile(r"^(59\.[5-9]|60\.[0-4])°$"))
    expect(health.nth(1).locator("td").nth(2)).to_have_text(
        re.compile(r"^(199\.[5-9]|200\.[0-4])°$")
    )
    expect(page.frame_locator("#viser").locator("canvas").first).to_be_attached()
    # the 3D view came through the app's own port (its token), not viser's
    assert page.locator("#viser").get_attribute("src") == "/viser/"
    assert server.replace("http", "ws") + "/viser" in viser_frames
    shot(page, "page-rig")
    page.click("#torque-off")
    expect(page.locator("#jog-status")).to_contain_text("torque off")
    expect(health.first.locator("td").nth(5)).to_have_text("0 %")
    # the operator declares a remount done by hand, and takes it back
    expect(page.locator("#mount-status")).to_contain_text("The IMU is on mount 0 (flat)")
    page.select_option("#mount-select", "1")
    page.click("#mount-declare")
    expect(page.locator("#mount-status")).to_contain_text("mount 1 (quarter turn about tool x)")
    page.select_option("#mount-select", "0")
    page.click("#mount-declare")
    expect(page.locator("#mount-status")).to_contain_text("mount 0 (flat)")
    # no sweep on this rig yet: nothing calibrated it
    expect(page.locator("#rig-health-status")).to_contain_text("Not calibrated yet")
    expect(page.locator("#rig-health-params tbody tr")).to_have_count(0)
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
    expect(page.locator("#plan-std tr.warn:not(.rig)")).to_have_count(0)
    expect(page.locator("#plan-notes")).to_contain_text("Every parameter")
    shot(page, "page-plan", full_page=True)
    page.fill("#q1-stop", "400")
    page.click("#plan-check")
    expect(page.locator("#plan-status")).to_contain_text("422")
    expect(page.locator("#plan-status")).to_have_attribute("data-kind", "error")
    page.fill("#q1-stop", "270")
    page.click("#plan-check")
    expect(page.locator("#plan-use")).to_be_enabled()
    page.click("#plan-use")
    expect(page.locator("body")).to_have_attribute("data-page", "sweep")
    expect(page.locator("#plan")).to_have_value("custom")
    expect(page.locator("#mounts")).to_have_value("2")


def test_sweep_page_runs_the_plan_through_a_remount_and_fills_the_pose_grid(
    server: str, page: Page
) -> None:
    # the page and its custom plan from the previous test
    expect(page.locator("#plan")).to_have_value("custom")
    page.click("#start")
    cells = page.locator("#pose-grid .cell")
    expect(cells).to_have_count(40)
    expect(page.locator("#remount")).to_be_visible(timeout=60_000)
    expect(page.locator("#remount-text")).to_contain_text("mount 1")
    expect(page.locator("#pose-grid .cell.done")).to_have_count(20)
    shot(page, "page-sweep-remount")
    page.click("#remounted")
    expect(page.locator("#sweep-status")).to_contain_text("success", timeout=60_000)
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
    # back to a fast clock for the pages that follow; the IMU is on mount 0 now
    open_page(page, server, "rig")
    page.fill("#rig-speed", "20")
    page.click("#connect")
    expect(page.locator("#rig-info")).to_contain_text("clock × 20")
    expect(page.locator("#mount-status")).to_contain_text("The IMU is on mount 0")


def test_live_page_plots_the_stream(server: str, page: Page) -> None:
    open_page(page, server, "live")
    expect(page.locator("#live-rate")).not_to_have_text(re.compile("^0 samples"), timeout=10_000)
    expect(page.locator("#q-readout")).to_contain_text("q1 =")
    expect(page.locator("#plot-acc canvas")).to_have_count(1)
    page.select_option("#live-window", "5")
    shot(page, "page-live")


def test_results_page_fits_seed_and_full_side_by_side_and_downloads(
    server: str, page: Page, tmp_path: Path
) -> None:
    open_page(page, server, "results")
    runs = page.locator("#runs tbody tr")
    expect(runs).to_have_count(2)
    # runs of every rig sharing the database, filterable by rig and by device
    expect(page.locator("#runs-rig option")).to_have_count(2)  # every rig, and this one
    page.select_option("#runs-device", "sim-imu-5")
    expect(runs).to_have_count(2)
    expect(runs.first.locator("td").nth(2)).to_have_text("sim-imu-5")
    completed = runs.filter(has_text="completed")
    run_id = completed.get_attribute("data-key")
    completed.click()
    page.click("#fit-compare")
    expect(page.locator("#fit-status")).to_contain_text("calibration cal-", timeout=30_000)
    columns = page.locator("#fit-result .cal-column")
    expect(columns).to_have_count(2)
    expect(columns.nth(0)).to_contain_text("full")
    expect(columns.nth(1)).to_contain_text("seed")
    expect(columns.nth(0).locator(".gate[data-sensor=accelerometer]")).to_contain_text("PASS")
    expect(page.locator("#fit-result")).to_contain_text("true b")  # a simulated run
    for plot in ("mag-xy", "mag-xz", "mag-yz", "norm", "gyro-bias", "coverage"):
        expect(page.locator(f"#plot-{plot} canvas")).to_have_count(1)
    expect(page.locator("#diag-summary")).to_contain_text("40 poses")
    shot(page, "page-results", full_page=True)

    with page.expect_download() as info:
        page.click("#download-json")
    path = tmp_path / "calibration.json"
    info.value.save_as(path)
    cal = parse_calibration(path.read_text())
    truth = get_json(f"{server}/api/runs/{run_id}/truth")["calibration"]
    # two mounts: every acc parameter determined, the bias within a few σ of the truth
    bias_std = np.asarray(cal.accelerometer.bias_std)
    error = np.asarray(cal.accelerometer.bias) - truth["accelerometer"]["bias"]
    assert np.all(np.abs(error) < 4 * bias_std)
    with page.expect_download() as header_info:
        page.click("#download-header")
    assert "IMULAB_ACC_MATRIX" in Path(header_info.value.path()).read_text()
    with page.expect_download() as imucal_info:
        page.click("#download-imucal")
    assert "acc_unit" in Path(imucal_info.value.path()).read_text()

    page.click("#activate-live")
    open_page(page, server, "live")
    expect(page.locator("#live-mode")).to_contain_text("calibrated, cal-", timeout=10_000)
    # on the mount the server knows the IMU is on, the fused orientation agrees with the rig
    expect(page.locator("#fused-readout")).to_contain_text(
        re.compile(r"fused orientation [01]\.\d\d° from the rig's"), timeout=30_000
    )
    shot(page, "page-live-calibrated")


def test_training_page_trains_and_plots_predicted_against_true(server: str, page: Page) -> None:
    open_page(page, server, "training")
    expect(page.locator("#train-run option")).to_have_count(1)
    expect(page.locator("#train-cal option")).to_have_count(3)  # none (fit one), seed, full
    page.select_option("#train-arch", "sincos")
    # 40 poses are far too few for a route that learns the angles alone: said before training
    expect(page.locator("#train-advice")).to_be_visible()
    expect(page.locator("#train-advice")).to_contain_text("too few for the sincos route")
    page.fill("#train-epochs", "200")
    page.click("#train-start")
    expect(page.locator("#train-status")).to_contain_text("completed", timeout=60_000)
    expect(page.locator("#train-status")).to_contain_text("too few")  # stays with the job
    expect(page.locator("#plot-loss canvas")).to_have_count(1)
    expect(page.locator("#plot-pred-q1 canvas")).to_have_count(1)
    expect(page.locator("#train-metrics tbody tr")).to_have_count(3)
    expect(page.locator("#trainings tbody tr")).to_have_count(1)
    with page.expect_download() as info:
        page.click("#train-model")
    assert json.loads(Path(info.value.path()).read_text())["format"] == "imulab-model"
    shot(page, "page-training", full_page=True)


def test_rig_health_shows_the_rigs_calibration_from_the_full_fit(server: str, page: Page) -> None:
    health = get_json(f"{server}/api/rig/calibration")
    latest = health["latest"]
    assert latest is not None and len(health["history"]) == 1  # the Results page's full fit
    open_page(page, server, "rig")
    expect(page.locator("#rig-health-status")).to_contain_text(
        f"calibrated by the full fit of sweep {latest['run_id']}"
    )
    rows = page.locator("#rig-health-params tbody tr")
    expect(rows).to_have_count(8)
    geometry, std = latest["calibration"]["geometry"], latest["calibration"]["std"]
    square = rows.filter(has_text="servo 2 off square")
    expect(square.locator("td").nth(1)).to_have_text(f"{geometry['servo2_axis_deg'][0]:.3f}°")
    expect(square.locator("td").nth(2)).to_have_text(f"{std['servo2_axis_deg'][0]:.3f}°")
    expect(square.locator("td").nth(3)).to_have_text("—")  # no calibration before this one
    expect(page.locator("#rig-health-words li")).to_have_count(len(latest["calibration"]["words"]))
    expect(page.locator("#rig-health-history tbody tr")).to_have_count(1)
    expect(page.locator("#rig-health-drift")).to_be_hidden()
    page.locator("#panel-rig-health").screenshot(path=str(ARTIFACTS / "panel-rig-health.png"))


def test_history_page_shows_the_devices_calibrations_over_time(server: str, page: Page) -> None:
    open_page(page, server, "history")
    expect(page.locator("#history-device option")).to_have_count(2)  # sim-imu-5: seed, full
    expect(page.locator("#history-table tbody tr")).to_have_count(1)
    expect(page.locator("#history-summary")).to_contain_text("One calibration of sim-imu-5")
    expect(page.locator("#plot-history-acc-bias canvas")).to_have_count(1)
    shot(page, "page-history", full_page=True)


def test_a_bad_connect_shows_the_servers_message(server: str, page: Page) -> None:
    open_page(page, server, "rig")
    page.evaluate("""() => { const s = document.querySelector('#rig-kind');
                             s.add(new Option('robot', 'robot')); s.value = 'robot'; }""")
    page.click("#connect")
    expect(page.locator("#rig-info")).to_contain_text("404: unknown rig 'robot'")


def test_a_static_hold_from_the_sweep_page_and_its_noise_on_the_results_page(
    server: str, page: Page
) -> None:
    open_page(page, server, "sweep")
    page.select_option("#plan", "static")
    expect(page.locator("#hold-row")).to_be_visible()
    expect(page.locator("#plan-info")).to_contain_text("a static hold")
    page.fill("#hold-min", "2")
    page.click("#start")
    expect(page.locator("#sweep-status")).to_contain_text("success", timeout=60_000)
    expect(page.locator("#sweep-status")).to_contain_text("2.0 of 2 min held")
    open_page(page, server, "results")
    held = page.locator("#runs tbody tr").first  # the newest run
    held.click()
    page.click("#noise-analyse")
    expect(page.locator("#noise-status")).to_contain_text("h at 67.76 Hz", timeout=30_000)
    expect(page.locator("#noise-table tbody tr")).to_have_count(9)  # three sensors × x, y, z
    for sensor in ("gyroscope", "accelerometer"):
        expect(page.locator(f"#plot-allan-{sensor} canvas")).to_have_count(1)
    expect(page.locator("#download-imu-yaml")).to_be_visible()
    page.locator("#panel-noise").screenshot(path=str(ARTIFACTS / "panel-noise.png"))
    # a sweep is not a static capture: the server's reason, on the page
    page.locator("#runs tbody tr").filter(has_text="completed").last.click()
    page.click("#noise-analyse")
    expect(page.locator("#noise-status")).to_contain_text("is not static")


def test_the_plan_page_optimizes_and_the_sweep_page_runs_an_adaptive_sweep(
    server: str, page: Page
) -> None:
    open_page(page, server, "plan")
    page.fill("#plan-mounts", "2")
    page.fill("#opt-minutes", "1")
    page.click("#opt-budget")
    expect(page.locator("#plan-status")).to_contain_text("poses chosen by imulab", timeout=60_000)
    summary = page.locator("#plan-summary")
    expect(summary).to_contain_text("predicted held-out orientation error")
    expect(summary).to_contain_text("the seed grid: 1736 poses")
    expect(page.locator("#plan-std thead")).to_contain_text("seed grid σ")
    expect(page.locator("#plan-grid-plot canvas")).to_have_count(1)
    shot(page, "page-plan-optimized", full_page=True)
    page.fill("#opt-minutes", "0.05")  # 3 s: too short, the shortest that would do is named
    page.click("#opt-budget")
    expect(page.locator("#plan-status")).to_contain_text("shortest budget", timeout=60_000)
    # the adaptive sweep on the Sweep page: its refits' predicted error and why it stopped
    open_page(page, server, "rig")  # a fresh page load: the rig form at its defaults
    page.select_option("#rig-kind", "sim")
    page.fill("#rig-speed", "50")
    page.click("#connect")
    expect(page.locator("#rig-info")).to_contain_text("clock × 50")
    open_page(page, server, "sweep")
    page.select_option("#plan", "adaptive")
    expect(page.locator("#adaptive-row")).to_be_visible()
    page.fill("#mounts", "1")
    page.fill("#adaptive-budget", "0.5")
    page.fill("#adaptive-target", "0")
    page.click("#start")
    expect(page.locator("#sweep-status")).to_contain_text("success", timeout=120_000)
    expect(page.locator("#panel-adaptive")).to_be_visible()
    expect(page.locator("#adaptive-summary")).to_contain_text("stopped: budget spent")
    expect(page.locator("#plot-adaptive canvas")).to_have_count(1)
    assert page.locator("#adaptive-table tbody tr").count() >= 2
    page.locator("#panel-adaptive").screenshot(path=str(ARTIFACTS / "panel-adaptive.png"))


def test_a_warming_imus_biases_against_temperature_on_the_results_page(
    page: Page, tmp_path: Path
) -> None:
    """A cold IMU on the warming rig (its own server): a cycled sweep, then the full fit's
    Temperature panel plots each bias against the die's temperature with the fitted curve."""
    dist = REPO / "frontend" / "dist"
    plan = {
        "name": "warm-browser",
        "q1": {"start_deg": 0, "stop_deg": 270, "step_deg": 90},
        "q2": {"start_deg": 0, "stop_deg": 300, "step_deg": 60},
        "samples_per_pose": 20,
        "settle_s": 0.3,
        "cycles": 5,
    }
    args = ["--no-3d", "--rig", "sim", "--rig-config", "warming-rig", "--sim-speed", "1000"]
    log = ARTIFACTS / "browser-warming-server.log"
    db = str(tmp_path / "warm.sqlite")
    with served_imulab(*args, "--db", db, "--frontend", str(dist), log=log) as (url, _):
        open_page(page, url, "sweep")
        job = page.evaluate(
            """async (plan) => {
                const post = (path, body) => fetch(path, {method: "POST",
                    headers: {"Content-Type": "application/json"}, body: JSON.stringify(body)});
                let job = await (await post("/api/sweeps", {plan, mounts: 2})).json();
                for (;;) {
                    await new Promise((r) => setTimeout(r, 200));
                    job = await (await fetch(`/api/sweeps/${job.id}`)).json();
                    if (job.remount) await post(`/api/sweeps/${job.id}/remounted`, {});
                    if (job.exit_status) return job;
                }
            }""",
            plan,
        )
        assert job["exit_status"] == "success", job
        assert job["temp_span_c"][1] - job["temp_span_c"][0] > 2.0
        open_page(page, url, "results")
        page.locator("#runs tbody tr").first.click()
        page.select_option("#method", "full")
        page.click("#fit")
        expect(page.locator("#fit-status")).to_contain_text("calibration cal-", timeout=60_000)
        panel = page.locator("#panel-thermal")
        expect(panel).to_be_visible()
        expect(page.locator("#thermal-summary")).to_contain_text("polynomials about")
        expect(page.locator("#thermal-summary")).to_contain_text("mg/°C")
        for sensor in ("accelerometer", "gyroscope"):
            expect(page.locator(f"#plot-thermal-{sensor} canvas")).to_have_count(1)
        expect(page.locator("#fit-result caption").first).to_contain_text("°C)")
        expect(page.locator("#download-px4")).to_be_visible()
        with page.expect_download() as px4:
            page.click("#download-px4")
        assert "TC_A0_X1_0" in Path(px4.value.path()).read_text()
        panel.screenshot(path=str(ARTIFACTS / "panel-thermal.png"))
