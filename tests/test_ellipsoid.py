"""The ellipsoid method on simulated data with the joint angles removed."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from imulab.calibration.fit import fit
from imulab.calibration.static_detection import label_poses
from imulab.data.plans import GridAxis, SweepPlan
from imulab.data.sweep_csv import SweepData
from imulab.devices.sim.truth import truth_in_fit_frame
from imulab.rig.config import MountConfig, RigConfig

from .conftest import run_sim_sweep


def _without_rig(data: SweepData, relabel: bool) -> SweepData:
    pose = label_poses(data.t, data.acc_g, data.gyro_dps) if relabel else np.full(len(data), -1)
    capture = SweepData.without_rig(
        data.t, pose, data.acc_g, data.gyro_dps, "hand-held", data.mag_uT
    )
    # keep the mounts: the simulator remounts without moving, which no gyro could follow
    return replace(capture, mount=data.mount)


# Hand-held captures hold each orientation for seconds: so does this plan.
DWELL = SweepPlan(
    name="dwell",
    q1=GridAxis(start_deg=0, stop_deg=270, step_deg=90),
    q2=GridAxis(start_deg=0, stop_deg=300, step_deg=60),
    samples_per_pose=250,
    settle_s=0.3,
    mounts=2,
)


def test_ellipsoid_recovers_accelerometer_and_magnetometer(rig_config: RigConfig) -> None:
    # gravity in two planes leaves one term of the ellipsoid free: a third mount closes it
    three = rig_config.model_copy(
        update={
            "mounts": [
                *rig_config.mounts,
                MountConfig(name="quarter turn about tool y", rpy_deg=[0, 90, 0]),
            ]
        }
    )
    rig, data = run_sim_sweep(three, DWELL.model_copy(update={"mounts": 3}), seed=41)
    truth = truth_in_fit_frame(rig)
    cal = fit([_without_rig(data, relabel=False)], "ellipsoid", rig=rig_config)
    report = cal.model_dump()["report"]
    assert report["poses"] >= 9  # the still intervals were found without labels
    np.testing.assert_allclose(cal.accelerometer.matrix, truth.acc_matrix, atol=3e-3)
    np.testing.assert_allclose(cal.accelerometer.bias, truth.acc_bias, atol=2e-3)
    np.testing.assert_allclose(cal.magnetometer.bias, truth.mag_bias, atol=0.3)
    # the magnetometer, turned into the accelerometer's frame by the constant dip angle
    np.testing.assert_allclose(cal.magnetometer.matrix, truth.mag_matrix, atol=0.01)
    assert abs(report["dip_deg"] - 25.0) < 0.5
    assert report["acc_norm_residual_mg_rms_per_sample"] < 2.5  # ≈ the 1.9 mg noise
    # the gyroscope from how the moves between still intervals turn gravity
    gyro_std = np.array(cal.model_dump()["gyroscope"]["matrix_std"])
    assert np.all(np.abs(np.array(cal.gyroscope.matrix) - truth.gyro_matrix) < 3 * gyro_std)
    assert np.all(gyro_std < 0.002) and report["gyro_transitions_used"] >= 30


def test_two_planes_of_gravity_leave_one_term_undetermined_and_say_so(
    rig_config: RigConfig,
) -> None:
    _, data = run_sim_sweep(rig_config, DWELL, seed=43)
    cal = fit([_without_rig(data, relabel=False)], "ellipsoid", rig=rig_config)
    std = np.array(cal.model_dump()["accelerometer"]["matrix_std"])
    assert std[1, 2] > 0.05  # the y–z term (the two planes' normals)
    assert any("leave M[y,z] undetermined" in n for n in cal.model_dump()["report"]["notes"])


def test_static_detection_finds_the_rig_poses(rig_config: RigConfig) -> None:
    _, data = run_sim_sweep(rig_config, DWELL.model_copy(update={"mounts": 1}), seed=42)
    labels = label_poses(data.t, data.acc_g, data.gyro_dps)
    found = sorted({int(p) for p in labels if p >= 0})
    assert len(found) == 24  # every pose, even those a q1 turn (gravity unchanged) separates
    for p in found:
        # each found interval lies inside one of the rig's poses
        assert len(set(data.pose[labels == p].tolist())) == 1
        assert data.pose[labels == p][0] >= 0
