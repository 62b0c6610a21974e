"""The simulated rig behaves like the datasheets say, and its truth is what it streams."""

from __future__ import annotations

import numpy as np
import pytest

from imulab.devices.ax12 import MAX_SPEED_RPM, speed_unit_from_rpm
from imulab.devices.imu_format import (
    accel_axes_from_ak8963,
    ak8963_from_accel_axes,
    sample_from_counts,
    samples_from_counts,
)
from imulab.devices.interfaces import DeviceError
from imulab.devices.sim.clock import SimClock
from imulab.devices.sim.rig import SimRig
from imulab.devices.sim.servo import GEAR_PLAY_DEG
from imulab.devices.sim.truth import truth_calibration
from imulab.rig.config import AX12_DEG_PER_UNIT, RigConfig


def _static_samples(rig: SimRig, n: int) -> dict[str, np.ndarray]:
    samples = [rig.imu.read() for _ in range(n)]
    return {
        "t": np.array([s.t_s for s in samples]),
        "acc": np.array([s.acc_g for s in samples]),
        "gyro": np.array([s.gyro_dps for s in samples]),
        "mag": np.array([s.mag_uT for s in samples]),
    }


def test_calibrated_static_output_is_gravity_and_field(rig_config: RigConfig) -> None:
    rig = SimRig(rig_config, seed=11)
    rig.clock.sleep(5.0)  # let the servos finish their start-up state
    s = _static_samples(rig, 2000)
    truth = truth_calibration(rig.error_model)
    acc, gyro, mag = truth.apply(s["acc"], s["gyro"], s["mag"])
    up, _, field = rig.imu.truth_at(s["t"][0])
    noise = rig.error_model
    tol = 4 / np.sqrt(len(s["t"]))
    np.testing.assert_allclose(acc.mean(axis=0), up, atol=tol * noise.acc_noise_g + 1e-4)
    np.testing.assert_allclose(gyro.mean(axis=0), 0.0, atol=tol * noise.gyro_noise_dps + 4e-3)
    np.testing.assert_allclose(mag.mean(axis=0), field, atol=tol * noise.mag_noise_uT + 0.03)
    assert np.linalg.norm(field) == pytest.approx(np.linalg.norm(rig.field_world_uT))


def test_noise_follows_the_datasheet_densities(rig_config: RigConfig) -> None:
    rig = SimRig(rig_config, seed=2)
    rig.clock.sleep(5.0)
    s = _static_samples(rig, 3000)
    acc_std = s["acc"].std(axis=0)
    # 300 µg/√Hz over a 41 Hz bandwidth ≈ 1.9 mg; quantisation (61 µg) barely adds.
    np.testing.assert_allclose(acc_std, 300e-6 * np.sqrt(41), rtol=0.1)
    np.testing.assert_allclose(s["gyro"].std(axis=0), 0.01 * np.sqrt(41), rtol=0.15)


def test_error_model_is_within_the_datasheet(rig_config: RigConfig) -> None:
    for seed in range(20):
        m = SimRig(rig_config, seed=seed).error_model
        assert np.all(np.abs(m.acc_bias_g) <= [0.060, 0.060, 0.080])
        assert np.all(np.abs(m.gyro_bias_dps) <= 5.0)
        response = np.linalg.inv(m.acc_matrix)
        assert np.all(np.abs(np.diag(response) - 1) < 0.03 + 0.001)


def test_same_seed_same_stream(rig_config: RigConfig) -> None:
    a = _static_samples(SimRig(rig_config, seed=5), 50)
    b = _static_samples(SimRig(rig_config, seed=5), 50)
    np.testing.assert_array_equal(a["acc"], b["acc"])
    c = _static_samples(SimRig(rig_config, seed=6), 50)
    assert not np.array_equal(a["acc"], c["acc"])


def test_samples_arrive_at_the_serial_line_rate(rig_config: RigConfig) -> None:
    rig = SimRig(rig_config, seed=1)
    s = _static_samples(rig, 200)
    rate = 1 / np.diff(s["t"]).mean()
    assert rate == pytest.approx(57600 / 10 / 85, rel=1e-6)
    assert rig.clock.now() == pytest.approx(s["t"][-1])


def test_ak8963_axes_map_to_the_accelerometer_axes() -> None:
    v = (1.0, 2.0, 3.0)
    assert ak8963_from_accel_axes(v) == (2.0, 1.0, -3.0)  # mag X = accel Y, Y = X, Z = −Z
    assert accel_axes_from_ak8963(ak8963_from_accel_axes(v)) == v


def test_the_batch_conversion_is_the_per_line_one_to_the_last_bit() -> None:
    rng = np.random.default_rng(3)
    t_us = np.cumsum(rng.integers(14_000, 15_000, 300))
    acc, gyro, mag = (rng.integers(-32768, 32768, (300, 3)) for _ in range(3))
    temp = rng.integers(-32768, 32768, 300)
    batch = samples_from_counts(t_us, acc, gyro, mag, temp)
    one_by_one = [
        sample_from_counts(
            int(t_us[i]) / 1e6,
            tuple(int(v) for v in acc[i]),  # type: ignore[arg-type]
            tuple(int(v) for v in gyro[i]),  # type: ignore[arg-type]
            tuple(int(v) for v in mag[i]),  # type: ignore[arg-type]
            int(temp[i]),
        )
        for i in range(300)
    ]
    assert batch == one_by_one


def test_servo_slews_at_the_moving_speed_and_reads_back_quantised(rig_config: RigConfig) -> None:
    rig = SimRig(rig_config, seed=0)
    bus, clock = rig.servos, rig.clock
    bus.set_torque(2, True)
    bus.set_moving_speed(2, speed_unit_from_rpm(30))
    start = bus.present_position(2)
    goal = start + 300
    bus.set_goals({2: goal})
    assert bus.is_moving(2)
    expected_s = 300 * AX12_DEG_PER_UNIT / (speed_unit_from_rpm(30) * 0.111 * 6)
    clock.sleep(expected_s * 0.5)
    assert bus.is_moving(2)
    assert abs(bus.present_position(2) - (start + 150)) <= 2
    clock.sleep(expected_s * 0.5 + 0.01)
    assert not bus.is_moving(2)
    assert abs(bus.present_position(2) - goal) <= 1  # compliance margin
    assert isinstance(bus.present_position(2), int)


def test_servo_at_speed_zero_runs_at_the_no_load_maximum(rig_config: RigConfig) -> None:
    rig = SimRig(rig_config, seed=0)
    rig.servos.set_torque(1, True)
    rig.servos.set_moving_speed(1, 0)
    start = rig.servos.present_position(1)
    rig.servos.set_goals({1: start + 354})
    full_speed_s = 354 * AX12_DEG_PER_UNIT / (MAX_SPEED_RPM * 6)
    rig.clock.sleep(full_speed_s * 1.02)
    assert not rig.servos.is_moving(1)


def test_servo_errors_name_the_problem(rig_config: RigConfig) -> None:
    rig = SimRig(rig_config, seed=0)
    with pytest.raises(DeviceError, match="servo 9 does not answer"):
        rig.servos.ping(9)
    rig.servos.set_torque(1, True)
    with pytest.raises(DeviceError, match="outside 0–1023"):
        rig.servos.set_goals({1: 2000})


def test_link_lags_the_potentiometer_by_half_the_gear_play(rig_config: RigConfig) -> None:
    rig = SimRig(rig_config, seed=0)
    bus = rig.servos
    bus.set_torque(2, True)
    start = bus.present_position(2)
    bus.set_goals({2: start + 100})
    rig.clock.sleep(3.0)
    t = rig.clock.now()
    lag_deg = (bus.pot_unit(2, t) - bus.link_unit(2, t)) * AX12_DEG_PER_UNIT
    assert lag_deg == pytest.approx(GEAR_PLAY_DEG / 2)
    assert abs(bus.present_position(2) - bus.pot_unit(2, t)) <= 0.5  # whole units


def test_clock_runs_faster_than_real_time() -> None:
    import time

    clock = SimClock(speed=100.0)
    t0 = time.monotonic()
    clock.sleep(1.0)
    assert clock.now() == pytest.approx(1.0)
    assert time.monotonic() - t0 < 0.5
    with pytest.raises(ValueError, match="at least"):
        SimClock(speed=0)


def test_a_limited_clock_runs_no_faster_than_its_limit() -> None:
    import time

    clock = SimClock(speed=1000.0)
    clock.limit(20.0)
    assert clock.pace == 20.0
    t0 = time.monotonic()
    clock.sleep(0.2)  # 10 ms of real time at 20×, 0.2 ms at 1000×
    assert time.monotonic() - t0 >= 0.2 / 20.0
    clock.limit(None)
    assert clock.pace == 1000.0
    assert clock.now() == pytest.approx(0.2)
