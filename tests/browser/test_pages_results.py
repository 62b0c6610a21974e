"""The operator console's results, training and history pages in a real browser
(Debian's Chromium driven by Playwright): fits side by side and their downloads, fits of
two runs together, a training, the rig's calibration and history, a warming IMU, a malformed
websocket message.

Each test runs alone as well as in any order (see test_pages_rig_and_sweep.py); this module
has its own server and browser, and its own xdist group, so it runs beside the other.
"""

from __future__ import annotations

import json
import re
import time
from pathlib import Path

import numpy as np
import pytest
from playwright.sync_api import Page, Route, WebSocketRoute, expect

from imulab.calibration.contract import parse_calibration
from tests.browser.console import (
    HANG_S,
    SEED,
    SPEED,
    call,
    get_json,
    open_page,
    shot,
    sweep_through,
)
from tests.conftest import ARTIFACTS, REPO, served_imulab

# its own server and browser on one worker, beside the other browser module
pytestmark = [pytest.mark.browser, pytest.mark.xdist_group("browser_results")]


def test_results_page_fits_seed_and_full_side_by_side_and_downloads(
    server: str, two_mount_run: str, page: Page, tmp_path: Path
) -> None:
    run_id = two_mount_run
    open_page(page, server, "results")
    runs = page.locator("#runs tbody tr")
    # runs of every rig sharing the database, filterable by rig and by device
    expect(page.locator("#runs-rig option")).to_have_count(2)  # every rig, and this one
    page.select_option("#runs-device", f"sim-imu-{SEED}")
    expect(runs.first.locator("td").nth(2)).to_have_text(f"sim-imu-{SEED}")
    page.locator(f"#runs tbody tr[data-key='{run_id}']").click()
    expect(page.locator("#noise-analyse")).to_be_disabled()  # a grid sweep is no noise capture
    page.click("#fit-compare")
    expect(page.locator("#fit-status")).to_contain_text("calibration cal-")
    columns = page.locator("#fit-result .cal-column")
    expect(columns).to_have_count(2)
    expect(columns.nth(0)).to_contain_text("full")
    expect(columns.nth(1)).to_contain_text("seed")
    expect(columns.nth(0).locator(".gate[data-sensor=accelerometer]")).to_contain_text("PASS")
    gyro_gate = columns.nth(0).locator(".gate[data-sensor=gyroscope]")  # each check listed
    expect(gyro_gate).to_contain_text("moves vs the rig")
    expect(gyro_gate.locator("li")).to_have_count(2)
    expect(page.locator("#fit-result")).to_contain_text("true b")  # a simulated run
    for plot in ("mag-xy", "mag-xz", "mag-yz", "norm", "gyro-bias", "coverage"):
        expect(page.locator(f"#plot-{plot} canvas")).to_have_count(1)
    # the coverage plot keeps the sphere's proportions: azimuth twice elevation's span
    box = page.locator("#plot-coverage canvas").bounding_box()
    assert box is not None and box["height"] > 0.33 * box["width"], box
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

    call(f"{server}/api/rig/connect", "POST", {"kind": "sim", "seed": SEED, "speed": SPEED})
    page.click("#activate-live")
    open_page(page, server, "live")
    expect(page.locator("#live-mode")).to_contain_text("calibrated, cal-")
    # on the mount the server knows the IMU is on, the fused orientation agrees with the rig
    expect(page.locator("#fused-readout")).to_contain_text(
        re.compile(r"fused orientation [01]\.\d\d° from the rig's")
    )
    detail = page.locator("#fused-detail")
    expect(detail).to_contain_text(re.compile(r"roll -?\d+\.\d°, pitch -?\d+\.\d°, yaw"))
    expect(detail).to_contain_text(re.compile(r"1σ inclination \d+\.\d\d°, heading \d"))
    shot(page, "page-live-calibrated")
    # the seed method's calibration has no mounts: the hand-held view, the fused box alone
    calibrations = get_json(f"{server}/api/runs/{run_id}")["calibrations"]
    seed_cal = next(c["id"] for c in calibrations if c["method"] == "seed")
    call(f"{server}/api/calibrations/{seed_cal}/activate", "POST", None)
    expect(page.locator("#fused-readout")).to_contain_text("no rig comparison")
    expect(detail).to_contain_text("gravity used")
    expect(detail).to_contain_text(re.compile(r"1σ inclination \d+\.\d\d°"))
    shot(page, "page-live-hand-held")


def test_results_page_fits_two_sweeps_of_one_mounting_together_and_says_so(
    rig: str, page: Page
) -> None:
    server = rig
    first = sweep_through(server, {"plan": "quick"})
    second = sweep_through(server, {"plan": "quick"})  # nobody touched the IMU in between
    open_page(page, server, "results")
    page.locator(f"#runs tbody tr[data-key='{first}']").click()
    expect(page.locator("#fit-with-row")).to_be_visible()
    page.select_option("#fit-with", [second])
    page.select_option("#method", "full")
    page.click("#fit")
    expect(page.locator("#fit-status")).to_contain_text("calibration cal-")
    notes = page.locator("#fit-result .cal-column .notes")
    expect(notes).to_contain_text(
        "joined as one mounting (their mounting names agree: the IMU stayed put): "
        f"run {first} mount 0, run {second} mount 0"
    )
    # told the IMU was remounted between them, the fit keeps them apart
    page.select_option("#fit-with", [second])
    page.select_option("#fit-mounts", "new")
    page.click("#fit")
    expect(notes).to_contain_text("mount 0 kept apart as 2 mountings (--new-mounts)")
    page.locator("#panel-results").screenshot(path=str(ARTIFACTS / "panel-fit-together.png"))


def test_training_page_trains_and_plots_predicted_against_true(
    server: str, two_mount_run: str, fitted: dict[str, str], page: Page
) -> None:
    # The advice for the default route (hybrid) is held back until the sincos route's has been
    # shown: the network does not keep order, and an older answer must not overwrite a newer one.
    held: list[Route] = []

    def hold_the_default_routes_advice(route: Route) -> None:
        if "arch=hybrid" in route.request.url:
            held.append(route)
        else:
            route.continue_()

    page.route("**/train/advice?*", hold_the_default_routes_advice)
    open_page(page, server, "training")
    with page.expect_request(lambda r: "arch=hybrid" in r.url, timeout=HANG_S * 1000):
        page.select_option("#train-run", two_mount_run)
    for cal_id in fitted.values():  # the run's calibrations are offered (and any others)
        expect(page.locator("#train-cal option").filter(has_text=cal_id)).to_have_count(1)
    page.select_option("#train-arch", "sincos")
    # 40 poses are far too few for a route that learns the angles alone: said before training
    advice = page.locator("#train-advice")
    expect(advice).to_contain_text("too few for the sincos route")
    assert held, "the default route's advice was asked for before the route changed"
    for route in held:
        with page.expect_response(lambda r: "arch=hybrid" in r.url) as late:
            route.continue_()
        late.value.finished()
    page.evaluate("fetch('/api/runs').then((r) => r.json())")  # the page has read the late answer
    expect(advice).to_be_visible()
    expect(advice).to_contain_text("too few for the sincos route")
    page.unroute("**/train/advice?*")
    page.fill("#train-epochs", "30")
    page.click("#train-start")
    expect(page.locator("#train-status")).to_contain_text("completed")
    expect(page.locator("#train-status")).to_contain_text("too few")  # stays with the job
    expect(page.locator("#plot-loss canvas")).to_have_count(1)
    expect(page.locator("#plot-pred-q1 canvas")).to_have_count(1)
    expect(page.locator("#train-metrics tbody tr")).to_have_count(3)
    expect(page.locator("#trainings tbody tr").filter(has_text=two_mount_run)).not_to_have_count(0)
    with page.expect_download() as info:
        page.click("#train-model")
    assert json.loads(Path(info.value.path()).read_text())["format"] == "imulab-model"
    shot(page, "page-training", full_page=True)


def test_rig_health_shows_the_rigs_calibration_from_the_full_fit(
    server: str, fitted: dict[str, str], page: Page
) -> None:
    health = get_json(f"{server}/api/rig/calibration")
    latest = health["latest"]
    assert latest is not None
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
    if len(health["history"]) == 1:
        expect(square.locator("td").nth(3)).to_have_text("—")  # nothing calibrated it before
    expect(page.locator("#rig-health-words li")).to_have_count(len(latest["calibration"]["words"]))
    expect(page.locator("#rig-health-history tbody tr")).to_have_count(len(health["history"]))
    page.locator("#panel-rig-health").screenshot(path=str(ARTIFACTS / "panel-rig-health.png"))


def test_history_page_opens_on_the_latest_full_calibration(
    server: str, fitted: dict[str, str], page: Page
) -> None:
    history = get_json(f"{server}/api/history")
    full = next(
        d for d in history["devices"] if d["device"] == f"sim-imu-{SEED}" and d["method"] == "full"
    )
    open_page(page, server, "history")
    expect(page.locator("#history-device")).to_have_value(f"sim-imu-{SEED}|full")
    expect(page.locator("#history-table tbody tr")).to_have_count(len(full["calibrations"]))
    expect(page.locator("#history-summary")).to_contain_text(f"of sim-imu-{SEED} (full)")
    expect(page.locator("#plot-history-acc-bias canvas")).to_have_count(1)
    expect(page.locator("#plot-history-mag-bias .uplot")).to_have_attribute(
        "data-y-ticks", re.compile(r"^\S+( \S+){2,}$")
    )
    shot(page, "page-history", full_page=True)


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
        expect(page.locator("#fit-status")).to_contain_text("calibration cal-")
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


def test_a_malformed_websocket_message_is_dropped_and_logged(server: str, page: Page) -> None:
    # the live socket answered by the test instead of the server: two bad messages, then a good
    # one, which the page still shows
    routes: list[WebSocketRoute] = []
    page.route_web_socket(re.compile(r"/ws/live"), routes.append)
    warnings: list[str] = []
    page.on("console", lambda m: warnings.append(m.text) if m.type == "warning" else None)
    open_page(page, server, "live")
    deadline = time.monotonic() + HANG_S
    while not routes and time.monotonic() < deadline:
        page.wait_for_timeout(50)  # the page opens the socket after it is ready
    assert routes, "the page opened no live socket"
    routes[0].send("{not json")
    routes[0].send(json.dumps({"samples": "none", "q": None, "skipped": 0}))
    row = [1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 20.0, 0.0, -40.0]
    routes[0].send(json.dumps({"samples": [row], "q": [12.5, 34.0], "skipped": 0}))
    expect(page.locator("#q-readout")).to_have_text("q1 = 12.5°, q2 = 34.0°")
    dropped = [w for w in warnings if "/ws/live" in w and "dropped" in w]
    assert len(dropped) == 2 and "not JSON" in dropped[0] and "malformed" in dropped[1], warnings
