"""A sweep kept in memory is the sweep its CSV would hold: rows to columns without the text."""

from __future__ import annotations

import io
from dataclasses import fields

import numpy as np
import pytest

from imulab.acquisition.memory import as_csv_keeps, record, sweep_from_rows
from imulab.data.plans import PlanPose, SweepPlan
from imulab.data.sweep_csv import Row, SweepData, parse_sweep_csv, write_rows
from imulab.devices.sim.rig import SimRig
from imulab.rig.config import RigConfig


def _through_csv(
    rows: list[Row], mountings: dict[int, str] | None = None, source: str = "rows"
) -> SweepData:
    text = io.StringIO()
    write_rows(text, rows, mountings=mountings)
    return parse_sweep_csv(text.getvalue(), source)


def _assert_same_sweep(direct: SweepData, via_csv: SweepData) -> None:
    """Column by column, value for value: NaN where the CSV's cell is empty."""
    for f in fields(SweepData):
        a, b = getattr(direct, f.name), getattr(via_csv, f.name)
        if f.name == "source":
            assert a == b
        elif a is None or b is None:
            assert a is None and b is None, f.name
        elif a.dtype.kind in "iU":
            assert a.dtype == b.dtype, f.name
            np.testing.assert_array_equal(a, b, err_msg=f.name)
        else:
            assert a.shape == b.shape, f.name
            assert a.dtype == b.dtype, f.name
            np.testing.assert_array_equal(a, b, err_msg=f.name)  # NaN where NaN


def _row(t: float, mount: int, pose: int, torque: float | None, temp: float | None) -> Row:
    rng = np.random.default_rng(round(t * 1000))
    q = (rng.uniform(0, 270), rng.uniform(0, 300))
    return (t, mount, pose, round(q[0]), round(q[1]), *q, *rng.normal(size=9) * 10, temp, torque)


def test_rows_become_the_columns_the_csv_would_hold() -> None:
    rows = [
        _row(0.0, 0, -1, 1.0, 31.25),  # moving
        _row(0.0147, 0, 0, 1.0, None),  # no temperature: an empty cell
        _row(0.0295, 0, 0, 0.0, 31.5),  # servo 2 released (the torque check)
        _row(1.5, 1, 1, None, 32.0),  # torque unknown: empty, read as on
        _row(123456.789012345, 1, 1, 1.0, -5.0),
    ]
    mountings = {0: "box flat", 1: " box on its side "}
    direct = sweep_from_rows(rows, "rows", mountings)
    _assert_same_sweep(direct, _through_csv(rows, mountings))
    np.testing.assert_array_equal(direct.torque_on, [1.0, 1.0, 0.0, 1.0, 1.0])
    assert direct.mounting is not None
    assert list(direct.mounting) == ["box flat"] * 3 + ["box on its side"] * 2
    _assert_same_sweep(sweep_from_rows(rows, "rows"), _through_csv(rows))  # no mounting column


@pytest.mark.parametrize("empty", [slice(3, 7), slice(10, 13), slice(13, 16)])
def test_empty_joint_gyro_and_mag_columns_stay_empty(empty: slice) -> None:
    """Data without a rig, an e-compass (no gyroscope), a 6-axis part (no magnetometer)."""
    rows: list[Row] = []
    for k in range(4):
        cells = list(_row(0.01 * k, 0, k // 2, 1.0, 30.0))
        cells[empty] = [None] * (empty.stop - empty.start)
        rows.append(tuple(cells))
    direct = sweep_from_rows(rows, "rows")
    _assert_same_sweep(direct, _through_csv(rows))
    values = np.column_stack([direct.q_cmd_deg, direct.q_deg, direct.gyro_dps, direct.mag_uT])
    assert np.isnan(values).sum() == 4 * (empty.stop - empty.start)


def test_a_recorded_sweep_is_its_rows_through_the_csv(rig_config: RigConfig) -> None:
    poses = [PlanPose(q1_deg=90.0, q2_deg=150.0), PlanPose(q1_deg=100.0, q2_deg=140.0)]
    plan = SweepPlan(name="two", poses=poses, samples_per_pose=5)
    rows: list[Row] = []
    stop, data = record(
        SimRig(rig_config, seed=2),
        rig_config,
        plan,
        "two",
        on_document=lambda doc: rows.extend(getattr(doc, "rows", [])),
    )
    assert stop.exit_status == "success" and len(data) == len(rows) > 10
    _assert_same_sweep(data, _through_csv(rows, source="two"))


def test_values_are_rounded_as_the_csv_text_rounds_them() -> None:
    rng = np.random.default_rng(3)
    values = np.concatenate(
        [
            rng.normal(size=20000) * 10.0 ** rng.integers(-18, 18, 20000),
            rng.integers(-32768, 32768, 5000) / 16384.0,  # counts over the nominal LSB
            rng.integers(-(10**9), 10**9, 5000) / 10.0 ** rng.integers(0, 12, 5000) + 5e-10,
            [0.0, -0.0, 1e300, -5e-324, 999999999.5, 0.99999999995, 1.0000000005, np.nan],
        ]
    )
    expected = [float(f"{v:.9g}") for v in values.tolist()]
    np.testing.assert_array_equal(as_csv_keeps(values), expected)
    assert np.signbit(as_csv_keeps(np.array([-0.0])))[0]
