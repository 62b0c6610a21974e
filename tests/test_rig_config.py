"""The rig config: the seed rig's values, the unit mapping, and clear errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from imulab.rig.config import AX12_DEG_PER_UNIT, RigConfig, RigConfigError, load_rig_config


def test_seed_rig_has_the_thesis_ranges(rig_config: RigConfig) -> None:
    q1, q2 = rig_config.joints
    assert (q1.min_deg, q1.max_deg, q2.min_deg, q2.max_deg) == (0, 270, 0, 300)
    assert rig_config.links[0].d_m == 0.41
    assert abs(AX12_DEG_PER_UNIT - 0.2933) < 1e-4
    assert 65 < rig_config.imu.sample_rate_hz < 70  # 57600 baud, ~85-byte lines


def test_unit_mapping_round_trips(rig_config: RigConfig) -> None:
    for joint in rig_config.joints:
        for q in (joint.min_deg, 123.4, joint.max_deg):
            assert joint.deg_from_unit(joint.unit_from_deg(q)) == pytest.approx(q)


def test_missing_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(RigConfigError, match="not found"):
        load_rig_config(tmp_path / "nope.toml")


def test_joint_range_beyond_the_servo_is_rejected(tmp_path: Path) -> None:
    text = (Path(__file__).parents[1] / "backend/imulab/rig/configs/seed.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("max_deg = 300.0", "max_deg = 320.0"))
    with pytest.raises(RigConfigError, match=r"q2: 320.0° maps to servo unit"):
        load_rig_config(bad)


def test_invalid_toml_is_reported(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("name = [")
    with pytest.raises(RigConfigError, match="not valid TOML"):
        load_rig_config(bad)
