"""Contract 1: the sweep CSV round-trips, and broken files are named precisely."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest

from imulab.data.sweep_csv import (
    COLUMNS,
    CONTRACT_COLUMNS,
    SweepCsvError,
    SweepData,
    concat,
    parse_sweep_csv,
    read_sweep_csv,
    write_rows,
)
from imulab.devices.sim.rig import SimRig

CONTRACT = CONTRACT_COLUMNS
HEADER = ",".join(CONTRACT)
GOOD_ROW = "0.5,0,3,10,20,10.1,19.9,0.01,0.02,1.0,0.1,0.2,0.3,20,5,-30,25"


def test_contract_columns_are_exact() -> None:
    assert COLUMNS[:16] == (
        "t",
        "mount",
        "pose",
        "q1_cmd",
        "q2_cmd",
        "q1",
        "q2",
        "ax",
        "ay",
        "az",
        "gx",
        "gy",
        "gz",
        "mx",
        "my",
        "mz",
    )


def test_round_trip_of_a_simulated_sweep(quick_sweep: tuple[SimRig, SweepData]) -> None:
    _, data = quick_sweep
    assert data.has_joint_angles
    assert set(np.unique(data.pose[data.pose >= 0])) == set(range(24))
    assert (data.pose == -1).any()  # moving/settling samples are kept too
    assert np.all(np.diff(data.t) > 0)


def test_column_order_is_free_and_extras_ignored() -> None:
    cols = [*list(CONTRACT), "note"]
    values = [*GOOD_ROW.split(","), "hello"]
    order = list(reversed(range(len(cols))))
    text = ",".join(cols[i] for i in order) + "\n" + ",".join(values[i] for i in order) + "\n"
    data = parse_sweep_csv(text)
    assert data.pose[0] == 3 and data.mag_uT[0, 2] == -30


def test_empty_joint_columns_mean_no_rig() -> None:
    text = f"{HEADER}\n0.5,0,3,,,,,0.01,0.02,1.0,0.1,0.2,0.3,20,5,-30,\n"
    data = parse_sweep_csv(text)
    assert np.isnan(data.q_deg).all() and not data.has_joint_angles


def test_missing_columns_are_listed() -> None:
    text = HEADER.replace(",gy", "").replace(",mz", "") + "\n"
    with pytest.raises(SweepCsvError, match="missing column\\(s\\): gy, mz"):
        parse_sweep_csv(text, "run.csv")


@pytest.mark.parametrize(
    ("cell", "message"),
    [
        ("nan", "column ax is nan"),
        ("abc", "column ax holds 'abc', not a number"),
        ("", "column ax is empty"),
    ],
)
def test_bad_cells_are_named_by_line_and_column(cell: str, message: str) -> None:
    row = GOOD_ROW.split(",")
    row[COLUMNS.index("ax")] = cell
    text = f"{HEADER}\n{GOOD_ROW}\n{','.join(row)}\n"
    with pytest.raises(SweepCsvError, match=f"line 3: {message}"):
        parse_sweep_csv(text)


def test_empty_and_truncated_files(tmp_path: Path) -> None:
    with pytest.raises(SweepCsvError, match="empty"):
        parse_sweep_csv("")
    with pytest.raises(SweepCsvError, match="no samples"):
        parse_sweep_csv(HEADER + "\n")
    with pytest.raises(SweepCsvError, match="line 2: 3 fields"):
        parse_sweep_csv(HEADER + "\n1,2,3\n")
    with pytest.raises(SweepCsvError, match="cannot read"):
        read_sweep_csv(tmp_path / "absent.csv")


def test_concat_keeps_mounts_and_poses_apart() -> None:
    text = f"{HEADER}\n{GOOD_ROW}\n"
    a, b = parse_sweep_csv(text, "a"), parse_sweep_csv(text, "b")
    both = concat([a, b])
    assert list(both.mount) == [0, 1] and list(both.pose) == [3, 7]  # offset by max + 1


def test_write_rows_leaves_empty_cells_for_none() -> None:
    out = io.StringIO()
    write_rows(out, [(0.0, 0, -1, None, None, None, None, *([0.0] * 9), None)])
    assert out.getvalue().splitlines()[1].startswith("0,0,-1,,,,,")
