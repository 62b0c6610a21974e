"""The plan check: its predictions against what a simulated sweep of the plan delivers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from imulab.calibration.fit import fit
from imulab.calibration.plan_check import assess_plan, plan_duration_s
from imulab.cli import main
from imulab.data.plans import PRESETS, GridAxis, PlanError, resolve_plan
from imulab.rig.config import RigConfig
from imulab.server.app import create_app
from imulab.server.settings import ServerSettings

from .conftest import local_client, run_sim_sweep
from .test_full_fit import MEDIUM


def test_predicted_duration_is_the_sweeps_physical_limit(rig_config: RigConfig) -> None:
    _, data = run_sim_sweep(rig_config, PRESETS["quick"], seed=3)
    predicted = plan_duration_s(PRESETS["quick"], rig_config)
    # the executor adds about a sample per pose noticing that the servos stopped
    assert predicted <= data.t[-1] <= 1.1 * predicted


def test_seed_plan_takes_about_twelve_minutes_a_mount(rig_config: RigConfig) -> None:
    assert 11 * 60 < plan_duration_s(PRESETS["seed"], rig_config) < 14 * 60


def test_predicted_uncertainty_matches_the_fit_of_a_simulated_sweep(
    rig_config: RigConfig,
) -> None:
    plan = MEDIUM.model_copy(update={"mounts": 2})
    predicted = assess_plan(plan, rig_config).std
    _, data = run_sim_sweep(rig_config, plan, seed=33)
    cal = fit([data], "full", rig=rig_config).model_dump()
    reported = {
        **{
            f"acc bias {a}": s for a, s in zip("xyz", cal["accelerometer"]["bias_std"], strict=True)
        },
        **{f"mag bias {a}": s for a, s in zip("xyz", cal["magnetometer"]["bias_std"], strict=True)},
        "acc M[x,x]": cal["accelerometer"]["matrix_std"][0][0],
        "acc M[z,z]": cal["accelerometer"]["matrix_std"][2][2],
        "mag M[x,x]": cal["magnetometer"]["matrix_std"][0][0],
        # the rig's own parameters are in the planner's information too
        "rig servo 2 axis x": cal["report"]["rig"]["std"]["servo2_axis_deg"][0],
        "rig base tilt y": cal["report"]["rig"]["std"]["base_tilt_deg"][1],
        "rig q2 gain": cal["report"]["rig"]["std"]["pot_gain"][1],
        "rig servo 2 field x": cal["report"]["rig"]["std"]["servo2_field_uT"][0],
    }
    # the datasheet noise the planner assumes is not the part's, so within a factor of 2.5
    for name, std in reported.items():
        assert 0.4 < std / predicted[name] < 2.5, (name, std, predicted[name])


def test_one_mount_plan_is_warned_about_before_it_runs(rig_config: RigConfig) -> None:
    report = assess_plan(PRESETS["seed"], rig_config)
    assert report.std["acc M[z,z]"] == pytest.approx(0.03 / np.sqrt(3), rel=0.02)
    assert "Remount the IMU as mount 1" in report.notes[0]
    two = assess_plan(resolve_plan("seed", mounts=2), rig_config)
    sensors = [n for n in two.notes if not n.startswith("the rig")]
    assert sensors == [] and two.std["acc M[z,z]"] < 1e-4


def test_a_plan_that_cannot_see_the_rig_says_so(rig_config: RigConfig) -> None:
    still_q1 = resolve_plan("quick", mounts=2).model_copy(
        update={"q1": GridAxis(start_deg=90, stop_deg=90, step_deg=1)}
    )
    report = assess_plan(still_q1, rig_config)
    rig_note = next(n for n in report.notes if n.startswith("the rig: this sweep does not"))
    assert "q1 gain" in rig_note and "q2 gain" not in rig_note
    assert "rig q1 gain" in report.observability["rig"].undetermined
    assert any("torque-check" in n for n in report.notes)
    with_check = assess_plan(still_q1.model_copy(update={"torque_check": True}), rig_config)
    assert not any("torque-check" in n for n in with_check.notes)
    assert "rig holding field x" in with_check.std
    nominal = rig_config.model_copy(
        update={"fit": rig_config.fit.model_copy(update={"rig_model": False})}
    )
    exact = assess_plan(resolve_plan("quick", mounts=2), nominal)
    assert not any(name.startswith("rig ") for name in exact.std)
    assert any("nominal chain as exact" in n for n in exact.notes)


def test_plan_check_from_the_cli_and_the_api(
    tmp_path: Path, rig_config: RigConfig, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["plan", "check", "quick", "--mounts", "2"]) == 0
    assert "48 poses" in capsys.readouterr().out
    assert main(["plan", "check", "quick", "--mounts", "9"]) == 2
    with local_client(
        create_app(ServerSettings(database=tmp_path / "db.sqlite", viser_port=None))
    ) as client:
        ok = client.post("/api/plans/check", json={"plan": "seed"})
        assert ok.status_code == 200 and ok.json()["poses"] == 868
        wide = {
            "q1": {"start_deg": 0, "stop_deg": 300, "step_deg": 100},
            "q2": {"start_deg": 0, "stop_deg": 100, "step_deg": 50},
            "samples_per_pose": 3,
        }
        bad = client.post("/api/plans/check", json={"plan": wide})
        assert bad.status_code == 422 and "outside the joint's limits" in bad.json()["detail"]
    with pytest.raises(PlanError, match="asks for 3 mounts"):
        assess_plan(resolve_plan("quick", mounts=3), rig_config)
