"""The IMU's noise from a static capture (issue 15): the simulator's bias random walk and
white noise recovered by the Allan deviation fit within the reported σ, Kalibr's imu.yaml in
Kalibr's units, and captures that cannot give a noise model refused with the reason."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from imulab.acquisition.executor import SweepControl, SweepExecutor
from imulab.calibration.contract import load_calibration
from imulab.cli import main
from imulab.data.documents import Document, PoseDone
from imulab.data.plans import PRESETS, parse_duration
from imulab.data.sweep_csv import COLUMNS, SweepData, read_sweep_csv, write_rows
from imulab.devices.sim.bias_drift import BiasDrift
from imulab.devices.sim.error_model import ACC_NOISE_G, GYRO_NOISE_DPS, MAG_NOISE_UT
from imulab.devices.sim.rig import SimRig
from imulab.fusion.filters import eskf_noise
from imulab.noise.allan import allan_deviation, capture_needed_s, fit_noise_terms
from imulab.noise.capture import NoiseError, analyse_capture
from imulab.rig.config import RigConfig, SimulatorConfig, load_rig_config
from imulab.server.app import create_app
from imulab.server.settings import ServerSettings

from .conftest import local_client
from .test_api import wait_for_job
from .test_operator_flow import sweep_through_remounts

# Its module-scoped fixtures are built once: all its tests on one worker.
pytestmark = pytest.mark.xdist_group("noise")

ACC_WALK_G = 2e-5  # g/√s: the walk overtakes the white noise near τ = 20 s
GYRO_WALK_DPS = 1e-3  # °/s/√s


def drifting(config: RigConfig, **simulator: Any) -> RigConfig:
    sim = config.simulator.model_copy(
        update={"acc_random_walk_g": ACC_WALK_G, "gyro_random_walk_dps": GYRO_WALK_DPS, **simulator}
    )
    return config.model_copy(update={"simulator": sim})


def record_static(
    config: RigConfig, path: Path, minutes: float, seed: int = 3, abort_after: int | None = None
) -> SweepData:
    """A static hold on the simulated rig written to `path` chunk by chunk, as the CLI does;
    `abort_after`: the operator stops it after that many chunks."""
    control = SweepControl()
    plan = PRESETS["static"].model_copy(update={"hold_s": minutes * 60})
    with path.open("w", newline="") as file:
        file.write(",".join(COLUMNS) + "\n")

        def write(doc: Document) -> None:
            if isinstance(doc, PoseDone):
                write_rows(file, doc.rows, header=False)
                if abort_after is not None and doc.poses_done == abort_after:
                    control.abort()

        SweepExecutor(SimRig(config, seed=seed), config, plan, "static", write, control).run()
    return read_sweep_csv(path)


@pytest.fixture(scope="module")
def capture(rig_config: RigConfig, tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("noise") / "static.csv"
    record_static(drifting(rig_config), path, minutes=20)
    return path


def test_the_simulated_noise_and_random_walk_are_recovered_within_three_sigma(
    capture: Path, rig_config: RigConfig
) -> None:
    report = analyse_capture(read_sweep_csv(capture))
    rate = rig_config.imu.sample_rate_hz
    assert report.rate_hz == pytest.approx(rate, rel=1e-3)
    assert 1200 <= report.duration_s < 1215  # the hold, its settling and its last chunk
    truth = {  # per-line noise is independent: its density is σ/√rate
        "accelerometer": (ACC_NOISE_G / np.sqrt(rate), ACC_WALK_G),
        "gyroscope": (GYRO_NOISE_DPS / np.sqrt(rate), GYRO_WALK_DPS),
    }
    z_walk = []
    for sensor, (white, walk) in truth.items():
        for term in report.sensors[sensor].terms:
            assert abs(term.white - white) < 3 * term.white_std, (sensor, term, white)
            assert term.random_walk_determined, (sensor, term)
            assert term.random_walk_std < 0.3 * walk  # 20 minutes see it this well
            z_walk.append((term.random_walk - walk) / term.random_walk_std)
    # six axes' random walks, each from the few long-τ clusters of a 20 min record
    assert max(np.abs(z_walk)) < 3.5 and np.sqrt(np.mean(np.square(z_walk))) < 2.0, z_walk
    mag = report.sensors["magnetometer"].terms
    assert all(abs(t.white - MAG_NOISE_UT / np.sqrt(rate)) < 3 * t.white_std for t in mag)
    assert not any("random walk" in w for w in report.warnings)
    # the rule the README and the Sweep page state agrees: these walks show within 20 min
    for sensor, (white, walk) in truth.items():
        assert capture_needed_s(white, walk) < report.duration_s, sensor


def test_kalibrs_imu_yaml_is_in_kalibrs_units(capture: Path, tmp_path: Path) -> None:
    yaml_path, json_path = tmp_path / "imu.yaml", tmp_path / "noise.json"
    assert main(["noise", str(capture), "--out", str(yaml_path), "--json", str(json_path)]) == 0
    kalibr = yaml.safe_load(yaml_path.read_text())
    report = analyse_capture(read_sweep_csv(capture))
    acc, gyro = report.sensors["accelerometer"].terms, report.sensors["gyroscope"].terms
    assert kalibr["rostopic"] == "/imu0"
    assert kalibr["update_rate"] == pytest.approx(report.rate_hz, rel=1e-4)
    assert kalibr["accelerometer_noise_density"] == pytest.approx(
        max(t.white for t in acc) * 9.80665, rel=1e-5
    )
    assert kalibr["accelerometer_random_walk"] == pytest.approx(
        max(t.random_walk for t in acc) * 9.80665, rel=1e-5
    )
    assert kalibr["gyroscope_noise_density"] == pytest.approx(
        np.radians(max(t.white for t in gyro)), rel=1e-5
    )
    assert kalibr["gyroscope_random_walk"] == pytest.approx(
        np.radians(max(t.random_walk for t in gyro)), rel=1e-5
    )
    # an MPU-9250's figures as Kalibr users report them: ~2e-3 m/s²/√Hz, ~1e-4 rad/s/√Hz
    assert 1e-3 < kalibr["accelerometer_noise_density"] < 5e-3
    assert 5e-5 < kalibr["gyroscope_noise_density"] < 5e-4
    full = json.loads(json_path.read_text())
    curve = full["sensors"]["gyroscope"]["allan"][0]
    assert len(curve["tau_s"]) == len(curve["adev"]) > 10
    assert all(
        lo < a < hi for lo, a, hi in zip(curve["lower"], curve["adev"], curve["upper"], strict=True)
    )


def test_a_short_capture_says_its_random_walk_needs_longer(
    rig_config: RigConfig, tmp_path: Path
) -> None:
    data = record_static(rig_config, tmp_path / "short.csv", minutes=3)  # no walk simulated
    report = analyse_capture(data)
    said = [w for w in report.warnings if "random walk is not determined" in w]
    assert len(said) == 2 and all("shows in a capture of" in w for w in said), said
    # one rule: the capture it asks for is longer than this one, and would see the bound
    for noise in report.sensors.values():
        for t in noise.terms:
            if not t.random_walk_determined:
                assert capture_needed_s(t.white, t.random_walk_upper) > report.duration_s
                assert t.random_walk_upper > t.random_walk
    # Kalibr's file holds no figure the capture did not determine: bounds, and says so
    path = tmp_path / "imu.yaml"
    assert main(["noise", str(tmp_path / "short.csv"), "--out", str(path)]) == 0
    kalibr = yaml.safe_load(path.read_text())
    acc = report.sensors["accelerometer"].terms
    assert kalibr["accelerometer_random_walk"] == pytest.approx(
        max(t.random_walk_upper for t in acc) * 9.80665, rel=1e-5
    )
    assert kalibr["accelerometer_random_walk"] > 0 and kalibr["gyroscope_random_walk"] > 0
    walks = [line for line in path.read_text().splitlines() if "_random_walk:" in line]
    assert all("an upper bound: not determined" in line for line in walks), walks
    # the white noise is measured all the same
    rate = rig_config.imu.sample_rate_hz
    gyro = report.sensors["gyroscope"].terms
    assert all(abs(t.white - GYRO_NOISE_DPS / np.sqrt(rate)) < 3 * t.white_std for t in gyro)


def test_a_capture_stopped_early_keeps_what_it_recorded(
    rig_config: RigConfig, tmp_path: Path
) -> None:
    data = record_static(rig_config, tmp_path / "stopped.csv", minutes=30, abort_after=7)
    assert 60 < data.t[-1] < 90  # seven 10 s chunks, not the 30 minutes asked for
    assert set(np.unique(data.pose[data.pose >= 0])) == set(range(7))  # one pose, in chunks
    assert analyse_capture(data).sensors["gyroscope"].terms[0].white > 0


def _static(minutes: float = 3.0, rate: float = 50.0, seed: int = 0) -> SweepData:
    rng = np.random.default_rng(seed)
    n = int(minutes * 60 * rate)
    t = np.arange(n) / rate
    acc = rng.normal(0, 1e-3, (n, 3)) + np.array([0.0, 0.0, 1.0])
    gyro = rng.normal(0, 0.05, (n, 3))
    mag = rng.normal(0, 0.3, (n, 3)) + np.array([20.0, 0.0, -10.0])
    zeros = np.zeros((n, 2))
    return SweepData(
        t,
        np.zeros(n, np.int64),
        np.zeros(n, np.int64),
        zeros,
        zeros,
        acc,
        gyro,
        mag,
        np.full(n, 30.0),
        "capture.csv",
    )


def test_captures_that_cannot_give_a_noise_model_are_refused_with_the_reason() -> None:
    good = _static()
    analyse_capture(good)  # the baseline passes
    tilted = good.acc_g.copy()
    tilted[3000:3600] += [0.05, 0.0, 0.0]  # picked up at t = 60–72 s
    with pytest.raises(NoiseError, match=r"not static: the accelerometer.*t = 60 s and 72 s"):
        analyse_capture(replace(good, acc_g=tilted))
    with pytest.raises(NoiseError, match="lasts 30 s; a noise analysis needs at least 60 s"):
        analyse_capture(_static(minutes=0.5))
    stuck = good.t.copy()
    stuck[100] = stuck[99]
    with pytest.raises(NoiseError, match="repeat or go back at row 100"):
        analyse_capture(replace(good, t=stuck))
    slower = np.concatenate([good.t[:4500], good.t[4500] + (good.t[4500:] - good.t[4500]) * 2])
    with pytest.raises(NoiseError, match=r"rate changes from 50.00 Hz .* to 25.00 Hz"):
        analyse_capture(replace(good, t=slower))
    gapped = good.t.copy()
    gapped[5000:] += 5.0  # 5 s lost of 180: too much
    with pytest.raises(NoiseError, match=r"gap\(s\) in the timestamps lose 5.0 s"):
        analyse_capture(replace(good, t=gapped))
    small_gap = good.t.copy()
    small_gap[5000:] += 0.5
    assert any("gap(s)" in w for w in analyse_capture(replace(good, t=small_gap)).warnings)
    no_gyro = replace(good, gyro_dps=np.full_like(good.gyro_dps, np.nan))
    report = analyse_capture(no_gyro)  # an e-compass: its noise without a gyroscope
    assert "gyroscope" not in report.sensors and any("no gyroscope" in w for w in report.warnings)


def test_a_sweep_is_not_a_static_capture(
    seed_sweep: Any, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _, data = seed_sweep
    path = tmp_path / "sweep.csv"
    with path.open("w", newline="") as file:
        write_rows(file, data.rows())
    assert main(["noise", str(path)]) == 2
    assert "is not static" in capsys.readouterr().err


def test_bad_durations_and_poses_are_refused(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    assert parse_duration("3h") == 10800 and parse_duration("90m") == 5400
    assert parse_duration("600") == parse_duration("600s") == 600
    out = str(tmp_path / "x.csv")
    for argv, words in (
        (["sweep", "--plan", "static", "--pose", "100", "--out", out], "give Q1,Q2"),
        (["sweep", "--plan", "static", "--duration", "forever", "--out", out], "give a length"),
        (["sweep", "--plan", "static", "--duration", "100h", "--out", out], "up to 48 h"),
        (
            ["sweep", "--plan", "static", "--duration", "1m", "--pose", "400,0", "--out", out],
            "outside the joint's limits",
        ),
        (["sweep", "--plan", "quick", "--duration", "1m", "--out", out], "for a static hold"),
        (["sweep", "--plan", "static", "--mounts", "2", "--out", out], "holds one pose on one"),
    ):
        assert main(argv) == 2
        assert words in capsys.readouterr().err
    assert not Path(out).exists()


def test_the_allan_fit_is_honest_about_its_sigma_over_simulated_parts() -> None:
    """White noise and random walk drawn directly, 20 parts: the errors in reported σ."""
    rate, n = 100.0, 100 * 1200
    z_white, z_walk = [], []
    for seed in range(20):
        rng = np.random.default_rng(seed)
        white, walk = 0.01, 0.002
        x = rng.normal(0, white * np.sqrt(rate), n) + np.cumsum(
            rng.normal(0, walk / np.sqrt(rate), n)
        )
        terms = fit_noise_terms(allan_deviation(x, rate))
        z_white.append((terms.white - white) / terms.white_std)
        z_walk.append((terms.random_walk - walk) / terms.random_walk_std)
    rms = [float(np.sqrt(np.mean(np.square(z)))) for z in (z_white, z_walk)]
    assert all(0.4 < r < 1.6 for r in rms), rms
    assert max(np.abs(z_white).max(), np.abs(z_walk).max()) < 4


def test_the_measured_noise_weights_the_fit_drives_the_planner_and_the_filter(
    capture: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    noise_json = tmp_path / "noise.json"
    assert main(["noise", str(capture), "--json", str(noise_json)]) == 0
    sweep, cal_path = tmp_path / "run.csv", tmp_path / "cal.json"
    assert (
        main(["sweep", "--plan", "quick", "--mounts", "2", "--seed", "9", "--out", str(sweep)]) == 0
    )
    capsys.readouterr()
    assert main(["fit", str(sweep), "--noise", str(noise_json), "--out", str(cal_path)]) == 0
    cal = load_calibration(cal_path)
    model = cal.noise_model
    assert model is not None and "allan" not in json.dumps(model.model_dump())
    rate = 1.0 / float(np.median(np.diff(read_sweep_csv(sweep).t)))
    assert cal.noise is not None and cal.noise.acc_g == pytest.approx(
        model.sensors["accelerometer"].white_noise_density * np.sqrt(rate)
    )
    notes = cal.report.notes if cal.report is not None else []
    assert any("weights from the measured noise model" in n for n in notes), notes
    assert not any("noisier than the IMU at rest" in n for n in notes)  # the same part's noise

    # a model that says the IMU is quieter than the sweep's poses are: said
    quiet = json.loads(noise_json.read_text())
    for axis in quiet["sensors"]["accelerometer"]["axes"].values():
        axis["white_noise_density"] /= 2
    quiet_json = tmp_path / "quiet.json"
    quiet_json.write_text(json.dumps(quiet))
    assert (
        main(["fit", str(sweep), "--noise", str(quiet_json), "--out", str(tmp_path / "q.json")])
        == 0
    )
    assert "noisier than the IMU at rest" in capsys.readouterr().err

    # the planner's bound follows the measured noise (twice the noise: about twice the σ)
    loud = json.loads(noise_json.read_text())
    for sensor in loud["sensors"].values():
        for axis in sensor["axes"].values():
            axis["white_noise_density"] *= 2
    loud_json = tmp_path / "loud.json"
    loud_json.write_text(json.dumps(loud))
    check = ["plan", "check", "seed", "--mounts", "2", "--json"]
    assert main(check) == 0
    datasheet = json.loads(capsys.readouterr().out)
    assert main([*check, "--noise", str(loud_json)]) == 0
    measured = json.loads(capsys.readouterr().out)
    assert measured["noise_source"].startswith("measured")
    assert datasheet["noise_source"].startswith("datasheet")
    noise_ratio = measured["noise_assumed"]["acc_g"] / datasheet["noise_assumed"]["acc_g"]
    assert 1.8 < noise_ratio < 2.2  # the simulated part is at the datasheet's noise
    ratio = measured["std"]["acc bias x"] / datasheet["std"]["acc bias x"]
    assert 0.8 * noise_ratio < ratio < 1.1 * noise_ratio, (ratio, noise_ratio)

    # the Kalman filter takes the gyro bias's random walk the capture determined
    noise = eskf_noise(cal.noise, load_rig_config().fusion, model)
    assert (
        noise.bias_walk_dps
        == model.sensors["gyroscope"].random_walk
        == pytest.approx(GYRO_WALK_DPS, rel=0.5)
    )

    # a file that is not a noise model: exit 2, the calibration already written kept
    before = cal_path.read_text()
    (tmp_path / "bad.json").write_text('{"rate_hz": "fast"}')
    assert (
        main(["fit", str(sweep), "--noise", str(tmp_path / "bad.json"), "--out", str(cal_path)])
        == 2
    )
    assert "is not an imulab noise model" in capsys.readouterr().err
    assert cal_path.read_text() == before


def test_the_server_holds_a_pose_and_analyses_its_noise(tmp_path: Path) -> None:
    settings = ServerSettings(database=tmp_path / "db.sqlite", viser_port=None)
    with local_client(create_app(settings)) as client:
        client.post("/api/rig/connect", json={"kind": "sim", "seed": 2, "speed": 1000})
        hold = PRESETS["static"].model_copy(update={"hold_s": 300.0}).model_dump()
        check = client.post("/api/plans/check", json={"plan": hold}).json()
        assert "static hold" in check["notes"][0] and check["duration_s"] > 300
        run_id, _ = sweep_through_remounts(client, {"plan": hold})
        answer = client.get(f"/api/runs/{run_id}/noise")
        assert answer.status_code == 200, answer.text
        report = answer.json()
        assert 300 <= report["duration_s"] < 315
        rate = load_rig_config().imu.sample_rate_hz
        for axis in report["sensors"]["gyroscope"]["axes"].values():
            white = GYRO_NOISE_DPS / np.sqrt(rate)
            assert abs(axis["white_noise_density"] - white) < 3 * axis["white_noise_density_std"]
        assert report["datasheet"]["gyroscope"] == 0.01
        assert len(report["sensors"]["accelerometer"]["allan"][2]["tau_s"]) > 5
        kalibr = yaml.safe_load(client.get(f"/api/runs/{run_id}/noise/imu.yaml").text)
        assert kalibr["update_rate"] == pytest.approx(rate, rel=1e-3)
        # the same analysis as a job (issue 25.2: a long hold holds no request)
        started = client.post(f"/api/runs/{run_id}/noise")
        assert started.status_code == 202 and started.json()["kind"] == "noise"
        assert wait_for_job(client, started.json()["id"])["status"] == "completed"
        done = client.get(f"/api/noise/{started.json()['id']}").json()
        assert done["progress"] == {"done": 3, "total": 3} and done["report"] == report
        # a sweep is not a static capture: a 422 that says so, or a failed job
        sweep_id, _ = sweep_through_remounts(client, {"plan": "quick"})
        refused = client.get(f"/api/runs/{sweep_id}/noise")
        assert refused.status_code == 422 and "is not static" in refused.json()["detail"]
        failed = wait_for_job(client, client.post(f"/api/runs/{sweep_id}/noise").json()["id"])
        assert failed["status"] == "failed" and "is not static" in failed["detail"]["error"]
        assert client.post("/api/runs/no-such-run/noise").status_code == 404
        # a hold is one pose on one mount
        bad = {**hold, "mounts": 2}
        assert client.post("/api/sweeps", json={"plan": bad}).status_code == 422


def test_a_gauss_markov_bias_instability_is_reported_at_its_size() -> None:
    """The simulator's bias instability (a Gauss–Markov bias of σ 0.003–0.01 °/s, τc 60 s)
    under the gyroscope's white noise: the fitted curve's floor reads it within a factor 2."""
    rate, n = 100.0, 100 * 2400
    for sigma_b in (0.003, 0.01):
        sim = SimulatorConfig(gyro_bias_instability_dps=sigma_b, bias_correlation_s=60.0)
        drift = BiasDrift(sim, rate, np.random.default_rng(0))
        offsets = drift.steps(n)[1][:, 0]
        x = offsets + np.random.default_rng(1).normal(0, 0.0078 * np.sqrt(rate), n)
        terms = fit_noise_terms(allan_deviation(x, rate))
        assert 0.5 * sigma_b < terms.bias_instability < 2 * sigma_b, (sigma_b, terms)
        assert 1 < terms.bias_instability_tau_s < 200


def test_the_bias_drift_carries_on_from_one_batch_to_the_next() -> None:
    """A batch starts from where the last one ended: one line's step apart, where the walk
    has wandered hundreds of steps from zero by then."""
    rate = 100.0
    sim = SimulatorConfig(gyro_random_walk_dps=0.01, gyro_bias_instability_dps=0.003)
    drift = BiasDrift(sim, rate, np.random.default_rng(2))
    first, second = drift.steps(40_000)[1], drift.steps(10)[1]
    one_step_dps = 0.01 / np.sqrt(rate) + 0.003 * np.sqrt(2 / (sim.bias_correlation_s * rate))
    assert np.all(np.abs(second[0] - first[-1]) < 5 * one_step_dps)
    assert np.all(np.abs(first[-1]) > 20 * one_step_dps)
