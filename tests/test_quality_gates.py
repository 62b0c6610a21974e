"""The quality gates' typed verdict (calibration/quality_report.py) writes `report.quality` of
the calibration JSON exactly as the dicts did before it was typed: every key, in order, every
value (tests/data/quality_before_typing.json, captured from that code)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from imulab.calibration.contract import parse_calibration
from imulab.calibration.fit import fit
from imulab.calibration.gyro_gate import GyroMoves
from imulab.calibration.quality import describe_gates, gates
from imulab.calibration.quality_report import QualityReport
from imulab.data.sweep_csv import SweepData
from imulab.devices.sim.rig import SimRig
from imulab.rig.config import QualityGates, RigConfig

BEFORE = json.loads((Path(__file__).parent / "data" / "quality_before_typing.json").read_text())


def _text(quality: Any) -> str:
    """The JSON text, keys in their order (a dict compare would not see the order)."""
    return json.dumps(quality, indent=2)


@pytest.mark.parametrize("method", ["seed", "full", "ellipsoid"])
def test_a_fits_quality_is_written_as_before(
    method: str, quick_sweep: tuple[SimRig, SweepData], rig_config: RigConfig
) -> None:
    cal = fit([quick_sweep[1]], method, rig=rig_config)
    written = json.loads(cal.to_json())["report"]["quality"]
    assert _text(written) == _text(BEFORE["fits"][method])
    # and a file written before reads back into the typed verdict and writes the same
    again = parse_calibration(cal.to_json()).report
    assert cal.report is not None and again is not None and again.quality == cal.report.quality


FIGURES = {  # at and around the limits: the rounding shown, the verdict on the unrounded value
    "acc_norm_residual_mg_rms": 3.00004,
    "mag_field_uT": 48.2,
    "mag_fit_error_percent": 2.71828,
    "mag_variance_percent": 5.00001,
    "mag_wobble_percent": 1.23456789,
    "mag_coverage_percent": 50.0,
    "dip_angle_deg": 60.1,
    "dip_spread_deg": 1.6,
}
ON_RIG = GyroMoves(np.array([0.1, 0.5, 0.30001]), np.array([0.1, 0.12, 0.11]), "rig")
HAND_HELD = GyroMoves(np.array([0.9]), np.array([0.2]), "gravity")


@pytest.mark.parametrize(
    ("case", "quality"),
    [
        ("all", gates(FIGURES, QualityGates(), ON_RIG)),
        (
            "no_mag_gravity",
            gates(
                {"acc_norm_residual_mg_rms": 0.5}, QualityGates(acc_norm_residual_mg=0.4), HAND_HELD
            ),
        ),
        ("acc_only", gates({"acc_norm_residual_mg_rms": 0.5}, QualityGates())),
    ],
)
def test_gates_at_their_limits_are_written_as_before(case: str, quality: QualityReport) -> None:
    assert _text(quality.model_dump(mode="json", exclude_none=True)) == _text(BEFORE["gates"][case])
    assert QualityReport.model_validate(BEFORE["gates"][case]) == quality


def test_the_gate_lines_name_each_failing_check_against_its_limit() -> None:
    lines = describe_gates(gates(FIGURES, QualityGates(), ON_RIG))
    assert lines == [
        "accelerometer: FAIL: norm residual 3 mg > 3 mg",
        "gyroscope: FAIL: move error RMS 0.342 ° > 0.3309 ° (3 moves against the rig: 0.34° RMS, "
        "worst 0.50°; limits 0.33°, 0.60° from the noise)",
        "magnetometer: FAIL: variance 5 % > 5 %; dip spread 1.6 ° > 1.5 °",
    ]
    hand_held = describe_gates(gates({"acc_norm_residual_mg_rms": 0.5}, QualityGates(), HAND_HELD))
    assert hand_held[0] == "accelerometer: PASS" and "against the gravity" in hand_held[1]
