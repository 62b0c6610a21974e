"""The gyroscope on grids and optimized plans (issue 24): moves past 180° unwrapped, an honest
σ against the simulator's truth, a gate that sees a wrong gyroscope, and plans that cannot
determine it named before they run."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imulab.calibration.contract import Calibration
from imulab.calibration.fit import fit
from imulab.calibration.gyro_fit import unwrapped_rotvec_deg
from imulab.calibration.gyro_gate import gyro_moves
from imulab.calibration.plan_check import assess_plan
from imulab.calibration.plan_optimizer import candidates, optimize
from imulab.calibration.plan_route import route
from imulab.calibration.quality import describe_gates
from imulab.data.plans import PlanError, PlanPose, SweepPlan, resolve_plan
from imulab.data.sweep_csv import SweepData
from imulab.devices.sim.rig import SimRig
from imulab.devices.sim.truth import truth_in_fit_frame
from imulab.rig.config import RigConfig

from .conftest import run_sim_sweep

# Its module-scoped fixtures are built once: all its tests on one worker.
pytestmark = pytest.mark.xdist_group("gyro_moves")

# A short hand-made plan with what an optimized route has: q2 rows swept end to end and
# entered from the far end, so one move turns q2 by 240° (past 180°).
LONG_TURNS = SweepPlan(
    name="long turns",
    poses=[
        PlanPose(mount=m, q1_deg=q1, q2_deg=q2, samples=20)
        for m in (0, 1)
        for q1, row in ((0.0, (0, 60, 120, 180, 240)), (90.0, (240, 0, 120)), (180.0, (0, 240)))
        for q2 in row
    ],
    samples_per_pose=20,
    mounts=2,
)


def _gyro_z(rig: SimRig, cal: Calibration) -> np.ndarray:
    truth = truth_in_fit_frame(rig)
    g = cal.model_dump()["gyroscope"]
    err = np.r_[
        np.ravel(g["matrix"]) - truth.gyro_matrix.ravel(),
        np.ravel(g["bias"]) - truth.gyro_bias,
    ]
    std = np.r_[np.ravel(g["matrix_std"]), np.ravel(g["bias_std"])]
    return np.asarray(err / std)


@pytest.fixture(scope="module")
def long_turns(rig_config: RigConfig) -> tuple[SimRig, SweepData, Calibration]:
    rig, data = run_sim_sweep(rig_config, LONG_TURNS, seed=41)
    return rig, data, fit([data], "full", rig=rig_config)


def test_a_turn_past_half_a_revolution_keeps_its_angle() -> None:
    dR = Rotation.from_rotvec([0.0, np.radians(-240.0), 0.0]).as_matrix()[None]
    plain = np.degrees(Rotation.from_matrix(dR).as_rotvec())
    assert plain[0, 1] == pytest.approx(120.0)  # what the rotation matrix alone says
    got = unwrapped_rotvec_deg(dR, np.array([[0.5, -233.0, 1.0]]))  # the gyro's own, 3 % off
    np.testing.assert_allclose(got, [[0.0, -240.0, 0.0]], atol=1e-9)


def test_the_gyroscope_is_within_its_sigma_on_a_plan_with_long_turns(
    long_turns: tuple[SimRig, SweepData, Calibration],
) -> None:
    rig, data, cal = long_turns
    assert np.abs(np.diff(data.q_deg[data.pose >= 0][:, 1])).max() > 180  # the case
    z = _gyro_z(rig, cal)
    assert np.abs(z).max() < 4.0, z.round(2)
    # and the σ is not inflated by a wrapped move: the scale known to better than 0.5 %
    assert np.diag(np.array(cal.model_dump()["gyroscope"]["matrix_std"])).max() < 0.005


def test_the_gyroscope_gate_passes_the_fit_and_fails_a_wrong_scale(
    long_turns: tuple[SimRig, SweepData, Calibration], rig_config: RigConfig
) -> None:
    _, data, cal = long_turns
    assert cal.report is not None and cal.report.quality is not None
    gyro = cal.report.quality.gyroscope
    assert gyro is not None and gyro.pass_, gyro
    line = next(x for x in describe_gates(cal.report.quality) if x.startswith("gyroscope"))
    assert "PASS" in line and "moves against the rig" in line
    wrong = cal.model_copy(deep=True)
    M = np.array(wrong.gyroscope.matrix)
    M[1, 1] *= 0.97  # the datasheet's ±3 %
    wrong.gyroscope.matrix = M.tolist()
    found = gyro_moves(data, wrong, rig_config.fit.joint_noise_deg, rig_config)
    assert found is not None
    rms_limit, worst_limit = found.limits()
    assert found.rms_deg > rms_limit and found.worst_deg > worst_limit


def test_the_quick_grid_gyroscope_is_honest_and_gated_for_every_method(
    rig_config: RigConfig,
) -> None:
    rig, data = run_sim_sweep(rig_config, resolve_plan("quick", 2), seed=43)
    cal = fit([data], "full", rig=rig_config)
    assert np.abs(_gyro_z(rig, cal)).max() < 4.0
    seed = fit([data], "seed", rig=rig_config).model_dump()["report"]["quality"]
    # the seed method leaves the gyroscope's matrix at identity: the gate sees the ±3 %
    assert "gyroscope" in seed and seed["gyroscope"]["moves"] > 10


def test_a_q1_only_plan_is_warned_about_before_it_runs(rig_config: RigConfig) -> None:
    plan = SweepPlan(
        name="q1 only",
        poses=[
            PlanPose(mount=m, q1_deg=q1, q2_deg=90.0) for m in (0, 1) for q1 in range(0, 271, 30)
        ],
        samples_per_pose=10,
        mounts=2,
    )
    report = assess_plan(plan, rig_config)
    missing = report.observability["gyroscope"].undetermined
    assert "gyro M[x,x]" in missing or "gyro M[y,y]" in missing or "gyro M[z,z]" in missing
    assert any(n.startswith("warning: the gyroscope's") and missing[0] in n for n in report.notes)
    grid = assess_plan(resolve_plan("quick", 2), rig_config)
    assert grid.observability["gyroscope"].undetermined == []


def _narrow(rig_config: RigConfig) -> RigConfig:
    """A rig whose joint 1 turns 0–100° (the seed's 0–270°): q1 = 100° on mount 0 and 0°
    on mount 1 were one pose to the optimizer's old key."""
    j1, j2 = rig_config.joints
    return rig_config.model_copy(
        update={"joints": [j1.model_copy(update={"min_deg": 0.0, "max_deg": 90.0}), j2]}
    )


def test_routes_stay_inside_a_narrower_rig(rig_config: RigConfig) -> None:
    rig = _narrow(rig_config)
    cands = candidates(rig, 2)
    one_row = [i for i in range(len(cands.mount)) if cands.q_deg[i, 0] == 90.0][:3]
    poses = route(cands, one_row, (rig.joints[0].min_deg, rig.joints[0].max_deg))
    assert {p.q1_deg for p in poses} == {45.0, 90.0}  # the second row inside, not at 135°


def test_optimize_reports_progress_and_refuses_an_unreachable_target(
    rig_config: RigConfig,
) -> None:
    with pytest.raises(PlanError, match=r"out of reach.*less than about"):
        optimize(rig_config, target_deg=1e-9)
    seen: list[tuple[float, str]] = []
    result = optimize(rig_config, budget_s=60, progress=lambda f, s: seen.append((f, s)))
    fractions = [f for f, _ in seen]
    assert fractions[0] == 0.0 and fractions[-1] == 1.0 and fractions == sorted(fractions)
    assert all(s for _, s in seen) and result.duration_s <= 60


def test_pose_keys_tell_mounts_apart_at_any_angle(rig_config: RigConfig) -> None:
    from dataclasses import replace

    from imulab.calibration.plan_greedy import _pose_keys

    cands = candidates(_narrow(rig_config), 2)
    two = replace(
        cands.subset(np.arange(len(cands.mount)) < 2),
        mount=np.array([0, 1]),
        q_deg=np.array([[100.0, 0.0], [0.0, 0.0]]),  # one key under mount*1e5 + q1*1e3 + q2
    )
    keys = _pose_keys(two)
    assert keys[0] != keys[1]


def test_ellipsoid_on_a_one_mount_rig_sweep_says_the_gyroscope_is_not_determined(
    rig_config: RigConfig,
) -> None:
    _, data = run_sim_sweep(rig_config, resolve_plan("quick", 1), seed=44)
    cal = fit([data], "ellipsoid", rig=rig_config)
    report = cal.model_dump()["report"]
    # one mount's q2 turns tilt about one axis: the rest of the matrix is the solver's whim
    assert any(n.startswith("gyroscope not determined") for n in report["notes"])
    np.testing.assert_array_equal(cal.gyroscope.matrix, np.eye(3))
    assert report["gyro_determined"] is False
    assert report["quality"]["gyroscope"]["moves"] > 10  # and its gate still reports
