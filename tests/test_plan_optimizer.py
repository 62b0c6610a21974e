"""Time to accuracy (issue 12): explicit pose plans through every seam, the optimizer, and the
planner's predicted orientation error against the simulator's measured one."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from imulab.calibration.adaptive import adaptive_plan
from imulab.calibration.contract import NoiseModel
from imulab.calibration.fit import fit
from imulab.calibration.plan_check import assess_plan
from imulab.calibration.plan_optimizer import optimize
from imulab.cli import main
from imulab.data.documents import Replan
from imulab.data.plans import (
    PlanError,
    PlanPose,
    SweepPlan,
    expand,
    plan_toml,
    resolve_plan,
)
from imulab.data.sweep_csv import SweepData, read_sweep_csv
from imulab.devices.sim.error_model import ACC_NOISE_G, GYRO_NOISE_DPS, MAG_NOISE_UT
from imulab.devices.sim.rig import MEDELLIN_FIELD_WORLD_UT, SimRig
from imulab.devices.sim.truth import held_out_orientation_errors_deg
from imulab.rig.config import RigConfig
from tests.conftest import run_sim_sweep

EXPLICIT = """
name = "hand-made"
speed_rpm = 30
settle_s = 0.3
samples_per_pose = 12

[[poses]]
mount = 0
q1_deg = 0.0
q2_deg = 90.0
samples = 30

[[poses]]
mount = 0
q1_deg = 0.0
q2_deg = 150.0

[[poses]]
mount = 1
q1_deg = 90.0
q2_deg = 150.0
samples = 5
"""


def sim_matched(rig: RigConfig) -> tuple[RigConfig, NoiseModel]:
    """The planner told the simulated site's field and the simulated part's noise (what a lab
    gives it: the World Magnetic Model's field, a static hold's noise model)."""
    field = np.array(MEDELLIN_FIELD_WORLD_UT)
    dip = float(np.degrees(np.arcsin(-field[2] / np.linalg.norm(field))))
    fit_config = rig.fit.model_copy(update={"earth_field_dip_deg": dip})
    rate = rig.imu.sample_rate_hz

    def sensor(unit: str, sigma: float) -> dict[str, object]:
        return {
            "unit": unit,
            "axes": {a: {"white_noise_density": sigma / np.sqrt(rate)} for a in "xyz"},
        }

    noise = NoiseModel.model_validate(
        {
            "rate_hz": rate,
            "sensors": {
                "accelerometer": sensor("g", float(ACC_NOISE_G)),
                "gyroscope": sensor("deg/s", float(GYRO_NOISE_DPS)),
                "magnetometer": sensor("uT", MAG_NOISE_UT),
            },
        }
    )
    return rig.model_copy(update={"fit": fit_config}), noise


def test_an_explicit_plan_reads_expands_and_runs(tmp_path: Path, rig_config: RigConfig) -> None:
    path = tmp_path / "hand.toml"
    path.write_text(EXPLICIT)
    plan = resolve_plan(str(path))
    assert plan.explicit and plan.mounts == 2 and plan.total_poses() == 3
    poses = expand(plan)
    assert [(p.mount, p.q1_deg, p.q2_deg, p.samples) for p in poses] == [
        (0, 0.0, 90.0, 30),
        (0, 0.0, 150.0, 12),
        (1, 90.0, 150.0, 5),
    ]
    # what it writes is what it reads
    again = tmp_path / "again.toml"
    again.write_text(plan_toml(plan))
    assert expand(resolve_plan(str(again))) == poses
    # the executor records each pose's own sample count
    _, data = run_sim_sweep(rig_config, plan, seed=2)
    counts = [int(np.sum(data.pose == p.index)) for p in poses]
    assert counts == [30, 12, 5]
    assert np.all(np.unique(data.mount) == [0, 1])
    # the plan check and the duration take it too
    report = assess_plan(plan, rig_config)
    assert report.poses == 3 and report.duration_s > 0


def test_bad_explicit_plans_are_refused_naming_the_problem(
    tmp_path: Path, rig_config: RigConfig
) -> None:
    outside = SweepPlan(
        name="far",
        poses=[PlanPose(q1_deg=0, q2_deg=90), PlanPose(q1_deg=400, q2_deg=90)],
        samples_per_pose=10,
    )
    with pytest.raises(PlanError, match=r"pose 1 \(mount 0, q1 = 400°"):
        outside.check_against(rig_config)
    with pytest.raises(ValueError, match="pose list is empty"):
        SweepPlan(name="none", poses=[], samples_per_pose=10)
    with pytest.raises(ValueError, match=r"a grid .* or a list of poses, not both"):
        SweepPlan.model_validate(
            {
                "q1": {"start_deg": 0, "stop_deg": 90, "step_deg": 90},
                "q2": {"start_deg": 0, "stop_deg": 90, "step_deg": 90},
                "poses": [{"q1_deg": 0, "q2_deg": 0}],
                "samples_per_pose": 10,
            }
        )
    with pytest.raises(ValueError, match="needs a grid"):
        SweepPlan.model_validate({"samples_per_pose": 10})
    path = tmp_path / "bad.toml"
    path.write_text(EXPLICIT.replace("q1_deg = 90.0", "q1_deg = 290.0"))
    out = tmp_path / "run.csv"
    assert main(["plan", "check", str(path)]) == 2
    assert main(["sweep", "--plan", str(path), "--out", str(out)]) == 2
    assert not out.exists()


def test_the_optimizer_keeps_to_its_budget_and_determines_what_the_grid_does(
    rig_config: RigConfig,
) -> None:
    result = optimize(rig_config, budget_s=150)
    report = assess_plan(result.plan, rig_config)
    grid = assess_plan(resolve_plan("seed", 2), rig_config)
    assert report.duration_s <= 150.0 and result.duration_s == pytest.approx(report.duration_s)
    for sensor in ("accelerometer", "magnetometer"):
        assert report.observability[sensor].undetermined == []
        assert grid.observability[sensor].undetermined == []
    gyro = np.diag(np.array(report.gyroscope.matrix_std))
    assert np.all(gyro < 0.005)  # the gyroscope's matrix from its single-joint moves
    poses = expand(result.plan)
    for a, b in itertools.pairwise(poses):
        if a.mount == b.mount:
            assert (a.q1_deg != b.q1_deg) + (a.q2_deg != b.q2_deg) <= 1, (a, b)
    # a tenth of the grid's time, at most ~2.5× its predicted error (datasheet noise)
    ratio = report.orientation_error_deg / grid.orientation_error_deg
    assert ratio < 2.7, ratio
    assert report.orientation_error_deg == pytest.approx(result.predicted_deg)


def test_the_optimizer_for_a_target_and_its_bad_input(rig_config: RigConfig) -> None:
    result = optimize(rig_config, target_deg=0.06)
    assert result.predicted_deg <= 0.06
    shorter = optimize(rig_config, target_deg=0.12)
    assert shorter.duration_s < result.duration_s
    with pytest.raises(
        PlanError, match=r"too short .* the shortest budget that does is about \d+ s"
    ):
        optimize(rig_config, budget_s=4)
    with pytest.raises(PlanError, match="one of them"):
        optimize(rig_config, budget_s=100, target_deg=0.1)
    with pytest.raises(PlanError, match="defines 2 mount"):
        optimize(rig_config, budget_s=100, mounts=3)


def test_the_cli_optimizes_and_the_plan_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    plan_path = tmp_path / "opt.toml"
    assert main(["plan", "optimize", "--budget-s", "60", "--out", str(plan_path)]) == 0
    said = capsys.readouterr().out
    assert "predicted held-out orientation error" in said and "seed grid:" in said
    assert "acc M[x,x]" in said and "gyro M[x,x]" in said
    out = tmp_path / "run.csv"
    assert main(["sweep", "--plan", str(plan_path), "--out", str(out), "--seed", "4"]) == 0
    assert main(["fit", str(out), "--out", str(tmp_path / "cal.json")]) == 0
    assert main(["plan", "optimize", "--budget-s", "3"]) == 2


@pytest.mark.parametrize("which", ["quick", "optimized 60 s", "optimized 150 s"])
def test_the_predicted_orientation_error_is_honest(rig_config: RigConfig, which: str) -> None:
    """Predicted against measured held-out error, RMS over simulated parts: within ×1.5."""
    rig, noise = sim_matched(rig_config)
    if which == "quick":
        plan = resolve_plan("quick", 2)
    else:
        plan = optimize(rig, budget_s=float(which.split()[1]), noise_model=noise).plan
    predicted = assess_plan(plan, rig, noise).orientation_error_deg
    measured = []
    for seed in range(3):
        sim = SimRig(rig_config, seed=40 + seed)
        _, data = run_sim_sweep(rig_config, plan, seed=40 + seed)
        cal = fit([data], "full", rig=rig_config)
        measured.append(float(np.sqrt(np.mean(held_out_orientation_errors_deg(sim, cal) ** 2))))
    rms = float(np.sqrt(np.mean(np.square(measured))))
    assert 1 / 1.5 < predicted / rms < 1.5, (predicted, measured)


def _run_adaptive(
    rig_config: RigConfig, budget_s: float, target: float | None, seed: int
) -> tuple[SimRig, list[object], SweepData]:
    from imulab.acquisition.memory import record

    sim = SimRig(rig_config, seed=seed)
    plan = adaptive_plan(rig_config, budget_s, target)
    docs: list[object] = []
    stop, data = record(sim, rig_config, plan, "adaptive", on_document=docs.append)
    assert stop.exit_status == "success", stop.reason
    return sim, docs, data


def test_an_adaptive_sweep_refits_replans_and_stops_at_its_budget(rig_config: RigConfig) -> None:
    sim, docs, data = _run_adaptive(rig_config, 120.0, None, seed=50)
    replans = [d for d in docs if isinstance(d, Replan)]
    assert len(replans) >= 5
    assert replans[-1].stop and replans[-1].reason.startswith("budget spent")
    assert replans[-1].predicted_deg < replans[0].predicted_deg / 10  # it learns as it goes
    assert replans[-1].spent_s <= 120.0 * 1.05
    # the re-plans visit new poses, both mounts, each move a single joint's
    seen = [(int(m), float(q1), float(q2)) for r in replans for _, m, q1, q2, _ in r.poses]
    assert {m for m, _, _ in seen} == {0, 1}
    poses = sorted(int(p) for p in np.unique(data.pose[data.pose >= 0]))
    assert poses == list(range(len(poses)))  # indices unique across the re-plans
    # what the last refit predicted is what the fit of the whole sweep measures (×1.5)
    cal = fit([data], "full", rig=rig_config)
    measured = float(np.sqrt(np.mean(held_out_orientation_errors_deg(sim, cal) ** 2)))
    assert 1 / 1.5 < replans[-1].predicted_deg / measured < 1.5, (replans[-1], measured)


def test_an_adaptive_sweep_stops_at_its_target(rig_config: RigConfig) -> None:
    _, docs, _ = _run_adaptive(rig_config, 600.0, 0.08, seed=51)
    last = [d for d in docs if isinstance(d, Replan)][-1]
    assert last.stop and last.reason.startswith("target met"), last.reason
    assert last.predicted_deg <= 0.08 and last.spent_s < 300.0


def test_the_cli_runs_an_adaptive_sweep(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    out = tmp_path / "adaptive.csv"
    args = ["sweep", "--adaptive", "--budget-s", "60", "--target-deg", "0.1", "--out", str(out)]
    assert main(args) == 0
    assert len(np.unique(read_sweep_csv(out).mount)) == 2
    assert main(["sweep", "--adaptive", "--out", str(out)]) == 2  # no budget
    assert main(["sweep", "--plan", "quick", "--target-deg", "0.1", "--out", str(out)]) == 2
