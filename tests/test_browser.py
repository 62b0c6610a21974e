"""Each page of the operator console in a real browser (Debian's Chromium driven by
Playwright), against a server on the simulated rig.

Each test runs alone as well as in any order: it opens a fresh page, and what it needs (a
connected rig, a two-mount run and its fits) comes from module fixtures built through the
API, never from an earlier test. States are driven by pauses, remount prompts and a slow
simulated clock, never by waiting a while. Screenshots land in test-artifacts/ for a person
to look at (and for the operator's guide).
"""

from __future__ import annotations

import json
import re
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from playwright.sync_api import Browser, Page, WebSocket, WebSocketRoute, expect, sync_playwright

from imulab.calibration.contract import parse_calibration

from .conftest import ARTIFACTS, HUNG_S, REPO, free_port, served_imulab

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
pytestmark = [pytest.mark.browser, pytest.mark.xdist_group("browser")]  # one browser, one worker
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


def test_the_3d_view_comes_through_the_apps_own_port(page: Page, tmp_path: Path) -> None:
    """The rig in 3D (its own server: the one above has no 3D view), through the app's port
    and token rather than viser's; the rig is connected before the page opens, so the page
    is only watched while Chromium draws it in software."""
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
    open_page(page, server, "training")
    page.select_option("#train-run", two_mount_run)
    for cal_id in fitted.values():  # the run's calibrations are offered (and any others)
        expect(page.locator("#train-cal option").filter(has_text=cal_id)).to_have_count(1)
    page.select_option("#train-arch", "sincos")
    # 40 poses are far too few for a route that learns the angles alone: said before training
    expect(page.locator("#train-advice")).to_be_visible()
    expect(page.locator("#train-advice")).to_contain_text("too few for the sincos route")
    page.fill("#train-epochs", "200")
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
