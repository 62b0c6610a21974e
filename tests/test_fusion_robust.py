"""The robust filter on hand-held motion with known truth (devices/sim/disturbed.py): it
recovers after a magnet, bursts of acceleration, vibration and taps, never jumps, its σ covers
its error; missing sensors and bad input; `imulab fuse`; three BROAD trials when the shared
data is there."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from imulab.cli import main
from imulab.data.sweep_csv import write_sweep_csv
from imulab.devices.sim.disturbed import Disturbances, DisturbedMotion, Window, disturbed_motion
from imulab.fusion.broad import errors_deg, load_trial, rmse_deg
from imulab.fusion.robust import (
    FIELD_DISTURBED,
    FIELD_USED,
    G_MPS2,
    HEADING_FREE,
    REST,
    RobustFilter,
    qmul,
)
from imulab.fusion.track import FusionInputError, fuse_readings, sample_intervals

# Its module-scoped fixtures are built once: all its tests on one worker.
pytestmark = pytest.mark.xdist_group("fusion_robust")

BROAD = Path(__file__).resolve().parents[2] / "shared" / "data" / "broad"
# VQF 2.1.2 (defaults, 9D) on the three shared trials, total RMSE (their README)
VQF_TOTAL_DEG = {
    "02_undisturbed_slow_rotation_B": 1.4,
    "11_undisturbed_slow_translation_B": 0.9,
    "30_disturbed_stationary_magnet_C": 2.6,
}

MAGNET, BURST, VIBRATION = Window(12, 18), Window(26, 30), Window(38, 42)
TAPS = [50.0, 51.0, 52.0]


@pytest.fixture(scope="module")
def motion() -> DisturbedMotion:
    d = Disturbances(magnet=[MAGNET], bursts=[BURST], vibration=[VIBRATION], taps_s=TAPS)
    return disturbed_motion(np.random.default_rng(7), d, duration_s=66.0)


def _errors(m: DisturbedMotion, gyro: bool = True, mag: bool = True):  # type: ignore[no-untyped-def]
    nan = np.full_like(m.acc_g, np.nan)
    track, _, note = fuse_readings(
        m.t, m.gyro_dps if gyro else nan, m.acc_g, m.mag_uT if mag else nan
    )
    total, heading, inclination = errors_deg(track.q, m.q_world_imu)
    return track, total, heading, inclination, note


@pytest.fixture(scope="module")
def fused(motion: DisturbedMotion):  # type: ignore[no-untyped-def]
    return _errors(motion)


def _window(m: DisturbedMotion, a: float, b: float) -> np.ndarray:
    return (m.t >= a) & (m.t < b)


def test_recovers_after_every_disturbance(motion: DisturbedMotion, fused) -> None:  # type: ignore[no-untyped-def]
    track, total, heading, _, _ = fused
    undisturbed = float(np.sqrt(np.mean(total[_window(motion, 6, 12)] ** 2)))
    assert undisturbed < 2.0
    # a few seconds after each disturbance ends, the error is back at its undisturbed level
    for end in (MAGNET.end_s, BURST.end_s, VIBRATION.end_s, TAPS[-1]):
        after = _window(motion, end + 6, end + 8)
        assert np.sqrt(np.mean(total[after] ** 2)) < undisturbed + 1.0, end
    # the magnet is seen, the heading holds through it, and the field is used again after it
    during = _window(motion, MAGNET.start_s + 1, MAGNET.end_s - 1)
    assert np.mean(track.flags[during] & FIELD_DISTURBED > 0) > 0.5
    assert heading[_window(motion, MAGNET.start_s, MAGNET.end_s + 3)].max() < 3.0
    assert (track.flags[_window(motion, MAGNET.end_s + 1, MAGNET.end_s + 3)] & FIELD_USED).all()


def test_never_jumps(motion: DisturbedMotion, fused) -> None:  # type: ignore[no-untyped-def]
    """No restart from one sample: the estimate's turn between samples is the truth's, to
    within the corrections' small steps (the taps' false rate spikes are the gyro's)."""
    track, *_ = fused
    inv = np.array([1.0, -1.0, -1.0, -1.0])
    est = qmul(track.q[1:], track.q[:-1] * inv)
    true = qmul(motion.q_world_imu[1:], motion.q_world_imu[:-1] * inv)
    jump = np.degrees(2 * np.arccos(np.clip(np.abs(qmul(est, true * inv)[:, 0]), 0, 1)))
    assert np.percentile(jump, 99.9) < 0.2
    assert jump[motion.t[1:] > 1.0].max() < 2.0


def test_sigma_covers_the_error(motion: DisturbedMotion, fused) -> None:  # type: ignore[no-untyped-def]
    track, total, _, _, _ = fused
    moving = motion.t > 4.0
    z = float(np.sqrt(np.mean((total[moving] / track.sigma_deg[moving, 0]) ** 2)))
    assert 0.5 <= z <= 2.0, z


def test_rest_and_gyro_bias_at_rest(motion: DisturbedMotion, fused) -> None:  # type: ignore[no-untyped-def]
    track, *_ = fused
    assert (track.flags[_window(motion, 2.0, 2.9)] & REST).all()
    assert not (track.flags[_window(motion, 8, 60)] & REST).any()
    n = int(2.9 * 200)
    filt = RobustFilter()
    filt.run(motion.gyro_dps[:n], motion.acc_g[:n], motion.mag_uT[:n], np.full(n, 0.005))
    assert np.abs(filt.bias_dps - motion.gyro_bias_dps).max() < 0.03


def test_a_new_field_ends_the_rejection() -> None:
    """Moved next to a steel desk for good: the field changes and stays changed; the filter
    takes the new field within the rejection's limits rather than locking it out."""
    m = disturbed_motion(np.random.default_rng(3), Disturbances(), duration_s=90.0)
    bump = np.where(m.t > 20.0, 1.0, 0.0)[:, None] * np.array([15.0, 0.0, 10.0])
    # the desk's field is fixed in the world: into the sensor frame with the truth
    from scipy.spatial.transform import Rotation

    R = Rotation.from_quat(m.q_world_imu[:, [1, 2, 3, 0]])
    mag = m.mag_uT + R.inv().apply(bump)
    track, _, _ = fuse_readings(m.t, m.gyro_dps, m.acc_g, mag)
    assert not (track.flags[_window(m, 21, 23)] & FIELD_USED).any()
    assert (track.flags[_window(m, 85, 87)] & FIELD_USED).all()


def test_a_jolt_in_the_first_sample_neither_tilts_the_start_nor_locks_the_field_out() -> None:
    """A servo's first step, a tap as the recording starts: 3 g sideways in sample 0. The first
    seconds' mean leaves it out and the field's reference is learned over them, so the field
    is used from the start (it was rejected for the whole recording: 14–20° off on the rig)."""
    m = disturbed_motion(np.random.default_rng(5), Disturbances(), duration_s=20.0)
    acc = m.acc_g.copy()
    acc[0] = [3.0, 0.0, 0.0]
    track, _, _ = fuse_readings(m.t, m.gyro_dps, acc, m.mag_uT)
    total, _, _ = errors_deg(track.q, m.q_world_imu)
    assert np.mean(track.flags & FIELD_DISTURBED > 0) < 0.01
    assert float(np.sqrt(np.mean(total[m.t > 2.0] ** 2))) < 1.0


def test_no_magnetometer_gives_inclination_only(motion: DisturbedMotion) -> None:
    track, _, _, inclination, note = _errors(motion, mag=False)
    assert note is not None and "heading is free" in note
    assert (track.flags & HEADING_FREE).all() and np.isnan(track.sigma_deg[:, 2]).all()
    assert np.sqrt(np.mean(inclination[motion.t > 4] ** 2)) < 1.5


def test_no_gyroscope_gives_the_acc_mag_orientation(motion: DisturbedMotion) -> None:
    _, total, *_, note = _errors(motion, gyro=False)
    assert note is not None and "no gyroscope" in note
    # still phases: the accelerometer and magnetometer alone are right
    still = motion.t < 2.5
    assert np.sqrt(np.mean(total[still] ** 2)) < 1.5


def test_timestamps_jitter_gaps_and_order() -> None:
    t = np.arange(0, 10, 0.01) + np.random.default_rng(0).normal(0, 5e-4, 1000)
    t[500:] += 0.5  # a gap
    iv = sample_intervals(t)
    assert abs(iv.rate_hz - 100.0) < 1.0 and iv.gaps.sum() == 1 and iv.gaps[500]
    assert iv.dt_s[500] == pytest.approx(iv.nominal_s)
    t[700] = t[698]
    with pytest.raises(FusionInputError, match="data row 701"):
        sample_intervals(t)


def _write(path: Path, m: DisturbedMotion, stop: int | None = None) -> None:
    rows = [
        (t, 0, -1, None, None, None, None, *a, *g, *b, None, None)
        for t, a, g, b in zip(m.t[:stop], m.acc_g, m.gyro_dps, m.mag_uT, strict=False)
    ]
    write_sweep_csv(path, rows)


def test_fuse_cli(
    motion: DisturbedMotion, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec, out = tmp_path / "hand.csv", tmp_path / "fused.csv"
    _write(rec, motion, stop=4000)
    assert main(["fuse", str(rec), "--out", str(out), "--json"]) == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert "taken as calibrated" in captured.err
    assert summary["samples"] == 4000 and abs(summary["rate_hz"] - 200) < 1e-6
    lines = out.read_text().splitlines()
    assert lines[0].startswith("t,qw,qx,qy,qz,sigma_deg,") and "field_disturbed" in lines[0]
    q = np.array([[float(c) for c in line.split(",")[1:5]] for line in lines[1:]])
    total = errors_deg(q, motion.q_world_imu[:4000])[0]
    assert np.sqrt(np.mean(total**2)) < 3.0
    # NED: the same orientation, another world
    ned = tmp_path / "ned.csv"
    assert main(["fuse", str(rec), "--frame", "ned", "--out", str(ned)]) == 0
    q_ned = np.array(
        [[float(c) for c in ln.split(",")[1:5]] for ln in ned.read_text().splitlines()[1:]]
    )
    up_ned = np.array([0.0, 0.0, -1.0])
    from scipy.spatial.transform import Rotation

    acc_world = Rotation.from_quat(q_ned[:10, [1, 2, 3, 0]]).apply(motion.acc_g[:10])
    assert np.allclose(acc_world, up_ned, atol=0.02)


def test_fuse_cli_bad_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], motion: DisturbedMotion
) -> None:
    rec = tmp_path / "hand.csv"
    _write(rec, motion, stop=300)
    assert main(["fuse", str(rec), "--frame", "up"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--frame" in err[0] and "enu" in err[0]
    assert main(["fuse", str(rec), "--frame", "rig"]) == 2
    assert "rig's field" in capsys.readouterr().err
    lines = rec.read_text().splitlines()
    lines[100], lines[101] = lines[101], lines[100]
    rec.write_text("\n".join(lines) + "\n")
    assert main(["fuse", str(rec)]) == 2
    assert "not increasing at data row 101 (line 102" in capsys.readouterr().err


def _broad(name: str):  # type: ignore[no-untyped-def]
    if not BROAD.is_dir():
        pytest.skip(f"{BROAD} is absent: BROAD's shared trials are not here")
    pytest.importorskip("h5py")
    return load_trial(BROAD / f"{name}.hdf5")


@pytest.mark.parametrize("name", sorted(VQF_TOTAL_DEG))
def test_broad_trials(name: str) -> None:
    """VQF's figure or better (within 0.3°), σ honest, on each shared trial."""
    trial = _broad(name)
    n = len(trial.acc_mps2)
    track = RobustFilter().run(
        np.degrees(trial.gyr_rad_s),
        trial.acc_mps2 / G_MPS2,
        trial.mag_uT,
        np.full(n, 1 / trial.rate_hz),
    )
    assert rmse_deg(track.q, trial)["total"] <= VQF_TOTAL_DEG[name] + 0.3
    total = errors_deg(track.q, trial.opt_quat)[0]
    scored = trial.movement & np.isfinite(total)
    z = float(np.sqrt(np.mean((total[scored] / track.sigma_deg[scored, 0]) ** 2)))
    assert 0.5 <= z <= 2.0, z


def test_live_view_hand_held(motion: DisturbedMotion) -> None:
    """No rig frame: the live view fuses in ENU like `imulab fuse`, with the σ parts and the
    flags in its message; a six-axis stream gets inclination only, heading free."""
    from imulab.calibration.contract import identity_calibration
    from imulab.devices.interfaces import ImuSample
    from imulab.rig.config import load_rig_config
    from imulab.server.live_fusion import LiveFusion
    from imulab.server.messages import RobustFusedOrientation

    for mag in (True, False):
        live = LiveFusion("none", identity_calibration(), load_rig_config())
        out = None
        for i in range(800):
            m = tuple(motion.mag_uT[i]) if mag else (np.nan, np.nan, np.nan)
            sample = ImuSample(
                float(motion.t[i]),
                tuple(motion.acc_g[i]),  # type: ignore[arg-type]
                tuple(motion.gyro_dps[i]),  # type: ignore[arg-type]
                m,  # type: ignore[arg-type]
                25.0,
            )
            out = live.update(sample, None, 0)
        assert out is not None
        fused = out.message
        assert isinstance(fused, RobustFusedOrientation) and fused.filter == "robust"
        assert fused.flags.heading_free is (not mag)
        assert (fused.sigma_heading_deg is None) is (not mag)
        q = np.array(fused.wxyz)
        total, _, inclination = errors_deg(q[None], motion.q_world_imu[799:800])
        assert (total if mag else inclination)[0] < 2.0


def test_progress_on_long_recordings(capsys: pytest.CaptureFixture[str]) -> None:
    from imulab.commands.fusion import PROGRESS_FROM, _progress

    assert _progress(1000) is None  # short: silent
    report = _progress(PROGRESS_FROM * 2)
    assert report is not None
    report(PROGRESS_FROM, PROGRESS_FROM * 2)
    report(PROGRESS_FROM * 2, PROGRESS_FROM * 2)
    err = capsys.readouterr().err
    assert "(50 %)" in err and err.endswith("(100 %)\n")
