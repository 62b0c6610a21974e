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


def test_written_rows_read_back_cell_for_cell_names_quoted_as_csv_quotes_them() -> None:
    nan = float("nan")
    rows = [  # None and NaN both mean an empty cell; an int where a float belongs
        (0.125, 0, -1, nan, nan, 1.5, -2.0, 0.1, -0.2, 1.0, 1, 2, 3, 30.0, -5.0, 1e-7, 21.5, 1),
        (0.25, 1, 7, None, None, None, None, 1e-320, -0.0, 0.5, 1.0, 2.0, 3.0, 1, 2, 3, None, 0),
        (1e6, 2, 8, 10.0, 20.0, 10.5, 19.5, 0.0, 0.0, -1.0, 4.5, 5.5, 6.5, 7, 8, 9, nan, 1.0),
    ]
    names = {0: 'left, "spare" arm', 1: "two\nlines", 2: ""}
    out = io.StringIO()
    assert write_rows(out, rows, mountings=names) == 3
    data = parse_sweep_csv(out.getvalue())
    table = np.array(rows, dtype=float)
    np.testing.assert_array_equal(data.t, table[:, 0])
    np.testing.assert_array_equal(data.q_deg, table[:, 5:7])
    np.testing.assert_array_equal(data.acc_g, table[:, 7:10])
    np.testing.assert_array_equal(data.gyro_dps, table[:, 10:13])
    np.testing.assert_array_equal(data.mag_uT, table[:, 13:16])
    np.testing.assert_array_equal(data.temp_c, table[:, 16])
    assert list(data.mounting) == ['left, "spare" arm', "two\nlines", ""]


def static_rows(n: int) -> str:
    """n rows of a rig-less capture (joints and torque empty), as CSV text with a header."""
    rng = np.random.default_rng(3)
    cells = rng.standard_normal((n, 10))
    body = "".join(
        f"{i / 100:.9g},0,0,,,,,{c[0]:.6g},{c[1]:.6g},{1 + c[2] * 1e-3:.6g},"
        f"{c[3]:.6g},{c[4]:.6g},{c[5]:.6g},{20 + c[6]:.6g},{c[7]:.6g},{-40 + c[8]:.6g},\n"
        for i, c in enumerate(cells)
    )
    return HEADER + "\n" + body


def test_chunk_borders_change_neither_the_values_nor_the_line_an_error_names(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from imulab.data import sweep_csv

    text = static_rows(1000)
    whole = parse_sweep_csv(text)
    monkeypatch.setattr(sweep_csv, "CHUNK_ROWS", 7)
    chunked = parse_sweep_csv(text)
    assert len(chunked) == 1000 and np.isnan(chunked.q_deg).all()
    for name in ("t", "mount", "pose", "acc_g", "gyro_dps", "mag_uT", "temp_c"):
        np.testing.assert_array_equal(getattr(chunked, name), getattr(whole, name))
    lines = text.splitlines()
    bad = lines[500].split(",")
    bad[COLUMNS.index("gy")] = "1e9"  # line 501 of the file: past many chunk borders
    lines[500] = ",".join(bad)
    with pytest.raises(SweepCsvError, match="line 501: column gy holds 1e9, beyond"):
        parse_sweep_csv("\n".join(lines))
    lines[502] = "1,2,3"  # a short row later in the same chunk: the bad cell is named first
    with pytest.raises(SweepCsvError, match="line 501: column gy"):
        parse_sweep_csv("\n".join(lines))
    lines[500] = lines[499]
    with pytest.raises(SweepCsvError, match="line 503: 3 fields"):
        parse_sweep_csv("\n".join(lines))


def test_a_long_csv_is_read_in_memory_that_grows_by_its_arrays_alone(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    import tracemalloc

    from imulab.data import sweep_csv

    monkeypatch.setattr(sweep_csv, "CHUNK_ROWS", 256)
    peaks = {}
    for k in (1, 4):
        path = tmp_path / f"x{k}.csv"
        path.write_text(static_rows(5000 * k))
        tracemalloc.start()
        try:
            before = tracemalloc.get_traced_memory()[0]
            assert len(read_sweep_csv(path)) == 5000 * k
            peaks[k] = tracemalloc.get_traced_memory()[1] - before
        finally:
            tracemalloc.stop()
    # the sweep's arrays are ~150 bytes a sample; the text-and-lists reader took ~1.5 kB
    assert peaks[4] - peaks[1] < 300 * 3 * 5000, peaks
