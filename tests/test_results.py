"""The results and history pages' figures: per-pose diagnostics of a calibration against the
simulator's truth, sphere coverage, and each device's calibrations over time with drift."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from imulab.calibration.diagnostics import diagnostics, fibonacci_sphere, sphere_coverage
from imulab.calibration.fit import fit
from imulab.calibration.history import device_history
from imulab.data.plans import PRESETS
from imulab.data.sweep_csv import SweepData
from imulab.devices.sim.rig import SimRig
from imulab.rig.config import RigConfig
from imulab.server.app import create_app
from imulab.server.settings import ServerSettings
from tests.conftest import local_client, run_sim_sweep
from tests.test_api import connect, wait_for_sweep

# Its module-scoped fixtures are built once: all its tests on one worker.
pytestmark = pytest.mark.xdist_group("results")


@pytest.fixture(scope="module")
def two_mount_quick(rig_config: RigConfig) -> tuple[SimRig, SweepData]:
    return run_sim_sweep(rig_config, PRESETS["quick"].model_copy(update={"mounts": 2}), seed=12)


def test_coverage_of_the_sphere() -> None:
    axes = np.vstack([np.eye(3), -np.eye(3)])
    cap = (1 - np.cos(np.radians(20))) / 2  # a 20° cap's share of the sphere
    assert sphere_coverage(axes, 20) == pytest.approx(6 * cap, abs=0.03)
    assert sphere_coverage(fibonacci_sphere(500), 20) == 1.0
    assert sphere_coverage(np.empty((0, 3)), 20) == 0.0


def test_diagnostics_show_the_ellipsoid_become_a_sphere_and_the_gyro_bias(
    two_mount_quick: tuple[SimRig, SweepData], rig_config: RigConfig
) -> None:
    rig, data = two_mount_quick
    cal = fit([data], "full", rig=rig_config)
    found = diagnostics(data, cal)
    summary = found.summary
    assert len(found.poses) == 48 and set(found.mount) == {0, 1}
    # raw: hard and soft iron make the field's magnitude swing; calibrated: a sphere
    assert summary.mag_raw_roundness is not None and summary.mag_cal_roundness is not None
    assert summary.mag_raw_roundness > 10 * summary.mag_cal_roundness
    assert summary.mag_cal_roundness < 0.005
    # the per-pose acc norm residual is what the fit reports
    assert cal.report is not None
    assert summary.acc_norm_residual_mg_rms == pytest.approx(
        cal.report.accelerometer_norm_residual_mg_rms, rel=0.25
    )
    # the raw gyro per static pose is the true bias (plus g-sensitivity, small); calibrated ≈ 0
    true_bias = rig.error_model.gyro_bias_dps
    gyro_raw = np.array(found.gyro_raw_dps)
    np.testing.assert_allclose(np.median(gyro_raw, axis=0), true_bias, atol=0.05)
    assert summary.gyro_cal_rms_dps is not None
    assert summary.gyro_cal_rms_dps < 0.05 < np.abs(true_bias).max()
    assert 0 < found.coverage.share_of_sphere < 1


def test_history_groups_by_device_and_flags_drift_in_sigmas(rig_config: RigConfig) -> None:
    runs = [run_sim_sweep(rig_config, PRESETS["quick"], seed=s, run_seed=r) for s, r in
            ((4, 1), (4, 2), (5, 1))]  # fmt: skip
    cals = [fit([d], "seed", rig=rig_config, device=f"sim-imu-{r.seed}") for r, d in runs]
    rows = [
        {"id": f"cal-{k}", "run_id": f"run-{k}", "method": "seed", "created": float(k)}
        for k in range(3)
    ]
    found = device_history(zip(rows, cals, strict=True))
    by_device = {d.device: d for d in found.devices}
    assert set(by_device) == {"sim-imu-4", "sim-imu-5"}
    same_part = by_device["sim-imu-4"]
    assert [c.id for c in same_part.calibrations] == ["cal-0", "cal-1"]
    bias_x = same_part.drift["acc_bias_x"]
    assert bias_x.change == pytest.approx(
        cals[1].accelerometer.bias[0] - cals[0].accelerometer.bias[0]
    )
    # the same part calibrated twice moves within its σ; another part filed under the same
    # name moves by many σ (the history is what catches a swapped or aged IMU)
    assert max(d.sigmas or 0 for d in same_part.drift.values()) < 5
    swapped = device_history(
        zip(
            rows[:1] + rows[2:],
            [cals[0], cals[2].model_copy(update={"device": "sim-imu-4"})],
            strict=True,
        )
    )
    assert swapped.largest_drift_sigmas is not None and swapped.largest_drift_sigmas > 20


def test_results_and_history_over_the_api(tmp_path: Path) -> None:
    with local_client(
        create_app(ServerSettings(database=tmp_path / "db.sqlite", viser_port=None))
    ) as client:
        connect(client, seed=8)
        ids = []
        for _ in range(2):
            job = client.post("/api/sweeps", json={"plan": "quick"}).json()
            wait_for_sweep(client, job["id"])
            ids.append(
                client.post(f"/api/runs/{job['id']}/fit", json={"method": "seed"}).json()["id"]
            )
            time.sleep(0.01)
        diag = client.get(f"/api/calibrations/{ids[0]}/diagnostics").json()
        assert len(diag["poses"]) == 24 and "mag_cal_uT" in diag
        history = client.get("/api/history").json()
        (device,) = history["devices"]
        assert device["device"] == "sim-imu-8" and [c["id"] for c in device["calibrations"]] == ids
        assert client.get("/api/calibrations/nope/diagnostics").status_code == 404
