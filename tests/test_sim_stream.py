"""The simulated IMU makes its lines in batches, and the batches change nothing: a sweep is the
same line for line whether each line is made alone or many ahead, faults and drift included."""

from __future__ import annotations

import numpy as np
import pytest

import imulab.devices.sim.imu as sim_imu
from imulab.acquisition.memory import record
from imulab.data.plans import PlanPose, SweepPlan
from imulab.data.sweep_csv import SweepData
from imulab.devices.sim.rig import SimRig
from imulab.rig.config import RigConfig

POSES = [
    PlanPose(q1_deg=30.0, q2_deg=60.0),
    PlanPose(q1_deg=30.0, q2_deg=260.0),  # a long move: many batches while moving
    PlanPose(q1_deg=200.0, q2_deg=150.0),
    PlanPose(mount=1, q1_deg=100.0, q2_deg=100.0),  # a remount
]
# the torque check: each mount's last pose again with servo 2 released
PLAN = SweepPlan(name="batches", poses=POSES, samples_per_pose=30, settle_s=0.3, torque_check=True)


def _warming_drifting(config: RigConfig) -> RigConfig:
    sim = config.simulator.model_copy(
        update={
            "self_heating_c": 8.0,
            "self_heating_tau_s": 5.0,
            "servo_heating_c": 4.0,
            "acc_random_walk_g": 2e-5,
            "gyro_bias_instability_dps": 0.01,
        }
    )
    return config.model_copy(update={"simulator": sim})


def _sweep(
    config: RigConfig, chunk: int, monkeypatch: pytest.MonkeyPatch, faults: tuple[str, ...] = ()
) -> tuple[SimRig, SweepData]:
    monkeypatch.setattr(sim_imu, "CHUNK_LINES", chunk)
    rig = SimRig(config, seed=6)
    for name in faults:
        rig.inject_fault(name)
    stop, data = record(rig, config, PLAN, "batches")
    assert stop.exit_status == "success", stop.reason
    return rig, data


@pytest.mark.parametrize("faults", [(), ("servo-late", "imu-corrupt-line", "imu-garbage")])
def test_a_sweep_is_the_same_line_for_line_whatever_the_batch(
    rig_config: RigConfig, monkeypatch: pytest.MonkeyPatch, faults: tuple[str, ...]
) -> None:
    config = _warming_drifting(rig_config)
    one_rig, one = _sweep(config, 1, monkeypatch, faults)
    many_rig, many = _sweep(config, 64, monkeypatch, faults)
    assert len(one) == len(many) > len(POSES) * PLAN.samples_per_pose
    assert many.torque is not None and bool((many.torque == 0).any())
    for name in ("t", "pose", "q_deg", "acc_g", "gyro_dps", "mag_uT", "temp_c", "torque"):
        np.testing.assert_array_equal(getattr(one, name), getattr(many, name), err_msg=name)
    assert one_rig.imu.corrupt_lines == many_rig.imu.corrupt_lines
    if faults:
        assert many_rig.imu.corrupt_lines > 0
        assert sum(many_rig.servos.retries(j.servo_id) for j in config.joints) > 0
    assert many.temp_c[-20:].mean() - many.temp_c[:20].mean() > 2.0  # the die warmed


def test_a_command_reaches_the_lines_already_made_ahead(rig_config: RigConfig) -> None:
    """Lines made ahead from the servos' old state are made again once a move starts."""
    rig = SimRig(rig_config, seed=1)
    for j in rig_config.joints:
        rig.servos.set_torque(j.servo_id, True)
    rig.clock.sleep(3.0)
    while rig.imu.read().t_s < rig.clock.now() - 0.02:  # the lines buffered while asleep
        pass
    still = [rig.imu.read() for _ in range(3)]  # a batch now reaches ahead of the move
    j1 = rig_config.joints[0]
    rig.servos.set_goals({j1.servo_id: round(j1.unit_from_deg(j1.max_deg))})
    moving = [rig.imu.read() for _ in range(10)]
    rest = np.array(still[0].gyro_dps)
    assert all(np.linalg.norm(np.subtract(s.gyro_dps, rest)) < 1.0 for s in still)
    assert max(np.linalg.norm(np.subtract(s.gyro_dps, rest)) for s in moving[2:]) > 100.0


def test_a_line_is_the_same_whether_or_not_the_lines_before_it_were_read(
    rig_config: RigConfig,
) -> None:
    """Lines lost while nobody read (the serial buffer's overflow) leave the rest as they
    were: noise, drift and warming belong to each line's time."""
    config = _warming_drifting(rig_config)
    reading, asleep = SimRig(config, seed=3), SimRig(config, seed=3)
    read_all = {s.t_s: s for s in (reading.imu.read() for _ in range(int(12 * 67.76)))}
    asleep.clock.sleep(10.0)
    after_gap = [asleep.imu.read() for _ in range(50)]
    assert asleep.imu.dropped_lines > 500
    assert after_gap[0].t_s == pytest.approx(9.0, abs=0.05)  # a second of lines was kept
    assert all(read_all[s.t_s] == s for s in after_gap)
