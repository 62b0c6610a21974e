"""Neural calibration: honest splits, the routes side by side, reproducibility, exports."""

from __future__ import annotations

import json
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from imulab.calibration.contract import Calibration
from imulab.calibration.fit import fit
from imulab.calibration.poses import FitError
from imulab.cli import main
from imulab.data.sweep_csv import SweepData, write_sweep_csv
from imulab.learning.dataset import split_by_pose, static_rows
from imulab.learning.geometric import geometric_angles
from imulab.learning.metrics import angle_metrics
from imulab.learning.model_file import ModelError, NetworkModel, parse_model
from imulab.learning.network_exports import c_header
from imulab.learning.train import TrainOptions, predict_angles, train
from imulab.rig.config import RigConfig
from imulab.server.app import create_app
from imulab.server.settings import ServerSettings

from .conftest import HUNG_S, local_client, run_sim_sweep, select_rows
from .test_full_fit import MEDIUM

# Its module-scoped fixtures are built once: all its tests on one worker.
pytestmark = pytest.mark.xdist_group("learning")

# Every route trained for the same few epochs: the comparisons are at one budget (the
# seed's network is not converged at 150; bench/bench_train.py trains them in full)
FAST = {"max_epochs": 150, "patience": 30}


@pytest.fixture(scope="module")
def part(rig_config: RigConfig) -> tuple[SweepData, SweepData, Calibration]:
    """A sweep, a second sweep of the same IMU (other noise), and the part's calibration."""
    _, data = run_sim_sweep(rig_config, MEDIUM, seed=51)
    _, again = run_sim_sweep(rig_config, MEDIUM, seed=51, run_seed=77)
    return data, again, fit([data], "full", rig=rig_config)


def _separate_rmse(model: NetworkModel, other: SweepData, rig: RigConfig) -> np.ndarray:
    still = select_rows(other, other.pose >= 0)
    m = angle_metrics(predict_angles(model, still, rig), still.q_deg, rig).joints
    return np.array([m["q1"].rmse_deg, m["q2"].rmse_deg])


def test_split_is_by_pose(part: tuple[SweepData, SweepData, Calibration]) -> None:
    data = static_rows(part[0])
    split = split_by_pose(data, seed=0)
    sets = [set(data.pose[m].tolist()) for m in (split.train, split.validation, split.test)]
    assert not (sets[0] & sets[1]) and not (sets[0] & sets[2]) and not (sets[1] & sets[2])
    assert len(sets[1]) == len(sets[2]) == 24 and len(sets[0]) == 112


def test_routes_side_by_side_on_a_second_sweep(
    part: tuple[SweepData, SweepData, Calibration], rig_config: RigConfig
) -> None:
    data, other, cal = part
    seed_raw = train(data, rig_config, TrainOptions(arch="seed", inputs="raw", **FAST))
    sincos = train(data, rig_config, TrainOptions(arch="sincos", **FAST), cal)
    hybrid = train(data, rig_config, TrainOptions(arch="hybrid", **FAST), cal)
    still = select_rows(other, other.pose >= 0)
    g = angle_metrics(geometric_angles(cal, still, rig_config), still.q_deg, rig_config).joints
    geometric = np.array([g["q1"].rmse_deg, g["q2"].rmse_deg])
    seed_e, sincos_e, hybrid_e = (
        _separate_rmse(m, other, rig_config) for m in (seed_raw, sincos, hybrid)
    )
    # the geometric route is at the magnetometer's noise for q1 and the servos' for q2
    assert geometric[0] < 1.0 and geometric[1] < 0.3
    assert np.all(hybrid_e <= 1.1 * geometric)  # the network does not undo the geometry
    assert np.all(sincos_e < seed_e)  # the better network beats the seed's
    assert np.all(hybrid_e < seed_e)
    test = hybrid.model_dump()["metrics"]["test"]
    assert test["q1"]["rmse_deg"] == pytest.approx(hybrid_e[0], rel=0.25)  # held-out = new sweep


def test_training_is_reproducible(
    part: tuple[SweepData, SweepData, Calibration], rig_config: RigConfig
) -> None:
    data = part[0]
    a = train(data, rig_config, TrainOptions(arch="seed", inputs="raw", max_epochs=20, seed=3))
    b = train(data, rig_config, TrainOptions(arch="seed", inputs="raw", max_epochs=20, seed=3))
    c = train(data, rig_config, TrainOptions(arch="seed", inputs="raw", max_epochs=20, seed=4))
    assert a.layers[0].weight == b.layers[0].weight
    assert a.layers[0].weight != c.layers[0].weight


def test_c_forward_pass_matches_python(
    part: tuple[SweepData, SweepData, Calibration], rig_config: RigConfig, tmp_path: Path
) -> None:
    data, _, cal = part
    model = train(data, rig_config, TrainOptions(arch="sincos", inputs="raw", max_epochs=60))
    gcc = shutil.which("gcc")
    assert gcc is not None
    (tmp_path / "net.h").write_text(c_header(model, rig_config))
    x = np.hstack([data.acc_g, data.gyro_dps, data.mag_uT])[data.pose >= 0][:50]
    rows = ",\n".join("{" + ", ".join(f"{v:.9e}f" for v in r) + "}" for r in x)
    (tmp_path / "main.c").write_text(f"""
#include <stdio.h>
#include "net.h"
static const float X[{len(x)}][9] = {{{rows}}};
int main(void) {{
  float q[2];
  for (int k = 0; k < {len(x)}; ++k) {{ imulab_net(X[k], q); printf("%.6f %.6f\\n", q[0], q[1]); }}
  return 0;
}}""")
    subprocess.run(
        [
            gcc,
            "-O2",
            "-std=c99",
            "-Wall",
            "-Werror",
            "-o",
            str(tmp_path / "net"),
            str(tmp_path / "main.c"),
            "-lm",
        ],
        check=True,
    )
    out = subprocess.run([str(tmp_path / "net")], capture_output=True, text=True, check=True)
    from_c = np.array([[float(v) for v in line.split()] for line in out.stdout.splitlines()])
    still = select_rows(data, data.pose >= 0)
    python = predict_angles(model, select_rows(still, np.arange(len(still)) < 50), rig_config)
    np.testing.assert_allclose(from_c, python, atol=1e-3)
    with pytest.raises(ModelError, match="hybrid route needs the calibration"):
        c_header(
            train(data, rig_config, TrainOptions(arch="hybrid", max_epochs=5), cal), rig_config
        )


def test_bad_input_gets_clear_errors(
    part: tuple[SweepData, SweepData, Calibration], rig_config: RigConfig
) -> None:
    data = part[0]
    with pytest.raises(ModelError, match="version 2 model"):
        parse_model(json.dumps({"format": "imulab-model", "version": 2}))
    with pytest.raises(ModelError, match="not an imulab model"):
        parse_model(json.dumps({"format": "imulab-calibration", "version": 1}))
    no_rig = SweepData.without_rig(
        data.t, data.pose, data.acc_g, data.gyro_dps, "hand", data.mag_uT
    )
    with pytest.raises(FitError, match="no joint angles"):
        train(no_rig, rig_config, TrainOptions(arch="seed", inputs="raw"))
    with pytest.raises(FitError, match="needs a calibration"):
        train(data, rig_config, TrainOptions(arch="hybrid"))


def test_train_and_predict_from_the_cli(
    part: tuple[SweepData, SweepData, Calibration],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    data, other, cal = part
    sweep, second = tmp_path / "s.csv", tmp_path / "o.csv"
    write_sweep_csv(sweep, data.rows())
    write_sweep_csv(second, other.rows())
    (tmp_path / "cal.json").write_text(cal.to_json())
    model = tmp_path / "m.json"
    assert (
        main(
            [
                "train",
                str(sweep),
                "--arch",
                "sincos",
                "--calibration",
                str(tmp_path / "cal.json"),
                "--eval",
                str(second),
                "--max-epochs",
                "100",
                "--out",
                str(model),
            ]
        )
        == 0
    )
    saved = json.loads(model.read_text())
    assert "separate_sweep" in saved["metrics"]
    # the defaults, as a new user types them: hybrid, calibrated, no calibration given
    capsys.readouterr()
    defaults = tmp_path / "defaults.json"
    assert main(["train", str(sweep), "--max-epochs", "50", "--out", str(defaults)]) == 0
    err = capsys.readouterr().err
    assert "no --calibration: fitted one with the full method" in err
    assert json.loads(defaults.read_text())["calibration"]["method"] == "full"
    # a route that needs far more poses than the run has is warned about before it trains
    args = ["train", str(sweep), "--arch", "seed", "--inputs", "raw", "--max-epochs", "5"]
    assert main([*args, "--out", str(tmp_path / "few.json")]) == 0
    assert "too few for the seed route" in capsys.readouterr().err
    for source in (model, tmp_path / "cal.json"):
        out = tmp_path / f"angles-{source.stem}.csv"
        assert main(["predict", str(source), str(second), "--out", str(out)]) == 0
        angles = np.loadtxt(out, delimiter=",", skiprows=1)
        assert angles.shape == (len(other), 2)
        still = other.pose >= 0
        assert np.sqrt(np.mean((angles[still, 1] - other.q_deg[still, 1]) ** 2)) < 1.0
    assert (
        main(
            ["predict", str(tmp_path / "nope.json"), str(second), "--out", str(tmp_path / "x.csv")]
        )
        == 2
    )


def test_training_job_over_the_api(tmp_path: Path) -> None:
    with local_client(
        create_app(ServerSettings(database=tmp_path / "db.sqlite", viser_port=None))
    ) as client:
        client.post("/api/rig/connect", json={"kind": "sim", "seed": 2, "speed": 200})
        job = client.post("/api/sweeps", json={"plan": "quick"}).json()
        deadline = time.monotonic() + HUNG_S
        while client.get(f"/api/sweeps/{job['id']}").json()["exit_status"] is None:
            assert time.monotonic() < deadline
            time.sleep(0.05)
        run = job["id"]
        # the defaults work: a hybrid with no calibration fits one from the run and says so
        advice = client.get(f"/api/runs/{run}/train/advice", params={"arch": "hybrid"}).json()
        assert advice["needs_calibration"] and advice["poses"] == 24
        assert "too few even for the hybrid route" in advice["warning"]
        hybrid = client.post(f"/api/runs/{run}/train", json={"max_epochs": 50}).json()
        deadline = time.monotonic() + HUNG_S
        while (h := client.get(f"/api/trainings/{hybrid['id']}").json())["state"] != "completed":
            assert h["state"] in ("queued", "running") and time.monotonic() < deadline, h
            time.sleep(0.05)
        assert any("fitted one with the full method" in n for n in h["notes"])
        assert any("too few" in n for n in h["notes"])  # the warning stays with the job
        stored = {c["id"]: c for c in client.get(f"/api/calibrations?run_id={run}").json()}
        assert stored[h["calibration_id"]]["method"] == "full"
        assert h["metrics"]["test"]["q2"]["rmse_deg"] < 2.0
        cal_id = client.post(f"/api/runs/{run}/fit", json={}).json()["id"]
        with client.websocket_connect("/ws/documents") as docs:
            started = client.post(
                f"/api/runs/{run}/train",
                json={"arch": "sincos", "calibration_id": cal_id, "max_epochs": 150},
            )
            assert started.status_code == 201
            kinds = set()
            while "train_stop" not in kinds:
                kinds.add(docs.receive_json()["kind"])
        assert "train" in kinds  # live progress: epoch, train and validation loss
        done = client.get(f"/api/trainings/{started.json()['id']}").json()
        assert done["state"] == "completed" and done["metrics"]["test"]["samples"] > 0
        model = client.get(f"/api/trainings/{done['id']}/model")
        assert parse_model(model.text).arch == "sincos"
        long = client.post(
            f"/api/runs/{run}/train", json={"arch": "seed", "inputs": "raw", "max_epochs": 100000}
        ).json()
        client.delete(f"/api/trainings/{long['id']}")
        deadline = time.monotonic() + HUNG_S
        while client.get(f"/api/trainings/{long['id']}").json()["state"] != "cancelled":
            assert time.monotonic() < deadline
            time.sleep(0.05)
        assert client.get(f"/api/trainings/{long['id']}/model").status_code == 404
        first = done["id"]
    # Another server process on the same database: the jobs and the trained model are kept.
    with local_client(
        create_app(ServerSettings(database=tmp_path / "db.sqlite", viser_port=None))
    ) as client:
        jobs = {j["id"]: j for j in client.get("/api/jobs", params={"kind": "train"}).json()}
        assert jobs[first]["status"] == "completed" and jobs[long["id"]]["status"] == "cancelled"
        assert parse_model(client.get(f"/api/trainings/{first}/model").text).arch == "sincos"
        epochs = client.get(f"/api/jobs/{first}/documents").json()
        assert epochs[0]["kind"] == "epoch" and len(epochs) == len(done["history"])
        # Figure 11's points: each held-out pose's true and predicted angles.
        stored = client.get(f"/api/trainings/{first}").json()
        poses = np.array(stored["test_poses"])
        assert len(poses) >= 3
        test = stored["metrics"]["test"]
        per_pose_error = np.abs(poses[:, 2:] - poses[:, :2]).max(axis=0)
        assert per_pose_error[0] <= test["q1"]["max_error_deg"] + 1e-9
        assert per_pose_error[1] <= test["q2"]["max_error_deg"] + 1e-9
        assert per_pose_error.min() < 4 * max(test["q1"]["rmse_deg"], test["q2"]["rmse_deg"])
