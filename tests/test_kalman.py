"""The error-state Kalman filter (issue 15.5): on a quick two-mount simulated sweep its fused
orientation is within the issue's targets against the rig's (interpolated) reference, its
reported σ covers its error, disturbances are gated out, and its track is written for others
to score; it is the live view's filter, with its σ."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from imulab.calibration.contract import Calibration
from imulab.calibration.fit import fit
from imulab.cli import main
from imulab.data.plans import PRESETS
from imulab.data.sweep_csv import SweepData, read_sweep_csv, write_sweep_csv
from imulab.devices.interfaces import ImuSample
from imulab.fusion.scoring import SETTLING_S, fuse_track, orientation_errors, score, servo_field_imu
from imulab.rig.config import RigConfig
from imulab.rig.kinematics import RigKinematics
from imulab.server.live_fusion import LiveFusion
from imulab.server.messages import RobustFusedOrientation

from .conftest import run_sim_sweep

# Its module-scoped fixtures are built once: all its tests on one worker.
pytestmark = pytest.mark.xdist_group("kalman")

QUICK_TWO_MOUNTS = PRESETS["quick"].model_copy(update={"mounts": 2})


@pytest.fixture(scope="module")
def sweeps(rig_config: RigConfig) -> list[tuple[SweepData, Calibration]]:
    out = []
    for seed in (0, 1):
        _, data = run_sim_sweep(rig_config, QUICK_TWO_MOUNTS, seed=seed)
        out.append((data, fit([data], "full", rig=rig_config)))
    return out


def scored_rows(data: SweepData) -> np.ndarray:
    starts = {int(m): float(data.t[data.mount == m][0]) for m in np.unique(data.mount)}
    return data.t >= np.array([starts[int(m)] for m in data.mount]) + SETTLING_S


def test_the_kalman_filter_meets_the_targets_where_mahony_did_not(
    sweeps: list[tuple[SweepData, Calibration]], rig_config: RigConfig
) -> None:
    for data, full in sweeps:
        eskf = score({"full": full}, full, data, rig_config, kind="eskf")["full"]
        mahony = score({"full": full}, full, data, rig_config, kind="mahony")["full"]
        assert eskf.static.rms_deg <= 0.2 and eskf.moving.rms_deg <= 1.0, eskf
        assert eskf.static.rms_deg < 0.5 * mahony.static.rms_deg, (eskf, mahony)
        assert eskf.moving.rms_deg < mahony.moving.rms_deg
    # the rig config's filter is the Kalman filter by default
    assert rig_config.fusion.filter == "eskf"


def test_its_sigma_covers_its_error(
    sweeps: list[tuple[SweepData, Calibration]], rig_config: RigConfig
) -> None:
    ratios = []
    for data, full in sweeps:
        mounts, field = full.rig_frame("the test")
        kin = RigKinematics(rig_config, full.rig_geometry())
        R, sigma = fuse_track(
            full, data, field, rig_field_imu=servo_field_imu(data, mounts, kin), kind="eskf"
        )
        err = orientation_errors(R, data, mounts, kin)
        keep = scored_rows(data)
        assert np.all(np.isfinite(sigma[keep])) and np.all(sigma[keep] > 0)
        ratios.append(err[keep] / sigma[keep])
    rms = float(np.sqrt(np.mean(np.concatenate(ratios) ** 2)))
    # the reference (0.12° joint noise, gear play) adds its own error to what σ describes
    assert 0.5 < rms < 1.6, rms


def _errors(full: Calibration, data: SweepData, rig_config: RigConfig) -> tuple[np.ndarray, Any]:
    mounts, field = full.rig_frame("the test")
    kin = RigKinematics(rig_config, full.rig_geometry())
    R, _ = fuse_track(
        full, data, field, rig_field_imu=servo_field_imu(data, mounts, kin), kind="eskf"
    )
    return orientation_errors(R, data, mounts, kin), kin


def test_a_magnetic_disturbance_and_a_shove_are_gated_out(
    sweeps: list[tuple[SweepData, Calibration]], rig_config: RigConfig
) -> None:
    data, full = sweeps[0]
    clean, _ = _errors(full, data, rig_config)
    still = np.flatnonzero((data.pose >= 0) & scored_rows(data))
    window = np.zeros(len(data), bool)
    window[still[40:80]] = True  # forty still samples, a few poses
    mag = data.mag_uT.copy()
    mag[window] += [12.0, -8.0, 5.0]  # a screwdriver beside the IMU: |m| changes by < 10 %
    acc = data.acc_g.copy()
    acc[window] += [0.08, 0.0, 0.0]  # someone leans on the table: 80 mg sideways, |a| ≈ 1 g
    disturbed, _ = _errors(full, replace(data, mag_uT=mag, acc_g=acc), rig_config)
    assert disturbed[window].max() < clean[window].max() + 0.3, (
        disturbed[window].max(),
        clean[window].max(),
    )


def test_the_fused_track_is_written_and_both_filters_scored(
    sweeps: list[tuple[SweepData, Calibration]], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data, full = sweeps[0]
    sweep, cal, out = tmp_path / "run.csv", tmp_path / "full.json", tmp_path / "fused.csv"
    write_sweep_csv(sweep, data.rows())
    cal.write_text(full.to_json())
    assert (
        main(["orientation", str(sweep), "--calibration", str(cal), "--out", str(out), "--json"])
        == 0
    )
    report = json.loads(capsys.readouterr().out)
    filters = report["full"]["filters"]
    assert set(filters) == {"robust", "eskf", "mahony"}
    assert report["full"]["static"] == filters["robust"]["static"]  # the first: the default
    lines = out.read_text().splitlines()
    assert lines[0] == "t,qw,qx,qy,qz,sigma_deg" and len(lines) == len(data) + 1
    table = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
    np.testing.assert_allclose(table[:, 0], data.t, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(table[:, 1:5], axis=1), 1.0, atol=1e-6)
    assert np.all(table[scored_rows(data), 5] > 0)
    # a capture without joint angles: the track alone, in a magnetic-north frame
    bare = tmp_path / "bare.csv"
    no_rig = SweepData.without_rig(
        data.t, data.pose, data.acc_g, data.gyro_dps, "bare", data.mag_uT
    )
    write_sweep_csv(bare, no_rig.rows())
    track = tmp_path / "bare-fused.csv"
    assert main(["orientation", str(bare), "--calibration", str(cal), "--out", str(track)]) == 0
    assert len(track.read_text().splitlines()) == len(data) + 1
    assert read_sweep_csv(bare).has_joint_angles is False


def test_the_live_view_fuses_with_the_robust_filter_and_says_its_sigma(
    sweeps: list[tuple[SweepData, Calibration]], rig_config: RigConfig
) -> None:
    data, full = sweeps[0]
    live = LiveFusion("cal-test", full, rig_config)
    last = None
    for i in range(len(data)):
        sample = ImuSample(
            float(data.t[i]),
            tuple(data.acc_g[i]),  # type: ignore[arg-type]
            tuple(data.gyro_dps[i]),  # type: ignore[arg-type]
            tuple(data.mag_uT[i]),  # type: ignore[arg-type]
            float(data.temp_c[i]),
        )
        last = live.update(
            sample, (float(data.q_deg[i, 0]), float(data.q_deg[i, 1])), int(data.mount[i])
        )
    # the robust filter by default: its σ (with its floor) covers the error, its flags say
    # what it used
    assert last is not None
    fused = last.message
    assert isinstance(fused, RobustFusedOrientation) and fused.filter == "robust"
    assert fused.sigma_deg is not None and 0 < fused.sigma_deg < 3.0
    assert fused.error_deg is not None and fused.error_deg < min(1.5, fused.sigma_deg)
    assert fused.flags.gravity_used and not fused.flags.heading_free
    assert fused.sigma_inclination_deg <= fused.sigma_deg
