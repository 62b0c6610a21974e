"""Run a sweep straight into memory: for notebooks, benchmarks and tests."""

from __future__ import annotations

import itertools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from imulab.acquisition.executor import SweepExecutor
from imulab.data.documents import Document, PoseDone, RunStop
from imulab.data.plans import SweepPlan
from imulab.data.sweep_csv import COLUMNS, Row, SweepData, sweep_from_columns
from imulab.devices.interfaces import RigBackend
from imulab.rig.config import RigConfig

Arr = NDArray[np.float64]
CSV_DIGITS = 9  # write_rows's cells: "%.9g"
_EXACT_POWERS = 22  # 10**k is exact in binary up to k = 22


def as_csv_keeps(values: Arr) -> Arr:
    """`values` as the sweep CSV's text keeps them: each rounded to 9 significant digits
    exactly as formatting with "%.9g" and reading back would, without the text. The mantissa
    N = rint(x·10^k) over an exact power of ten is correctly rounded; the few cells where that
    could differ (within 1e-6 of a decimal tie, magnitudes beyond 10^±14) are formatted."""
    out = np.array(values, dtype=float)
    at = np.flatnonzero(np.isfinite(out) & (out != 0.0))
    x = out.flat[at]
    k = CSV_DIGITS - 1 - np.floor(np.log10(np.abs(x))).astype(np.int64)
    power = 10.0 ** np.clip(k, 0, _EXACT_POWERS)
    scaled = x * power
    mantissa = np.rint(scaled)
    tie_distance = np.abs(np.abs(scaled - np.floor(scaled)) - 0.5)
    sure = (k >= 0) & (k <= _EXACT_POWERS) & (np.abs(mantissa) < 10.0**CSV_DIGITS)
    sure &= tie_distance > 1e-6
    rounded = mantissa / power
    unsure = np.flatnonzero(~sure)
    rounded[unsure] = [float(f"{v:.{CSV_DIGITS}g}") for v in x[unsure].tolist()]
    out.flat[at] = rounded
    return out


def sweep_from_rows(
    rows: Sequence[Row], source: str, mountings: Mapping[int, str] | None = None
) -> SweepData:
    """The sweep that `write_rows` then `parse_sweep_csv` make of `rows` (COLUMNS order, None
    for an empty cell: NaN here), value for value, built from the rows directly: a sweep
    recorded in memory is the one its CSV file holds. `mountings` (mount → name) fills
    `mounting` as the CSV's column would. Rows are trusted: they come from the executor, so
    the CSV reader's checks on foreign files are not repeated."""
    table = as_csv_keeps(_as_table(rows).T)
    data = sweep_from_columns(dict(zip(COLUMNS, table, strict=True)), source)
    if mountings is None:
        return data
    mounts, at = np.unique(data.mount, return_inverse=True)
    names = np.asarray([mountings.get(int(m), "").strip() for m in mounts], dtype=str)
    return replace(data, mounting=names[at])


def _as_table(rows: Sequence[Row]) -> Arr:
    """(rows, COLUMNS) floats, None as NaN; from the cells at C speed where none is None
    (np.array over the row tuples took ~2.5x as long)."""
    shape = (len(rows), len(COLUMNS))
    try:
        cells = itertools.chain.from_iterable(rows)
        return np.fromiter(cells, dtype=float, count=shape[0] * shape[1]).reshape(shape)
    except TypeError:  # an empty cell (old firmware's temperature)
        return np.array(rows, dtype=float).reshape(shape)


def record(
    rig: RigBackend,
    config: RigConfig,
    plan: SweepPlan,
    run_id: str = "memory",
    auto_remount: bool = True,
    on_document: Callable[[Document], None] | None = None,
) -> tuple[RunStop, SweepData]:
    """Execute `plan` and return its stop document and the sweep, as the CSV would hold it;
    `on_document` sees every document as it is emitted."""
    rows: list[Row] = []

    def collect(doc: Document) -> None:
        if on_document is not None:
            on_document(doc)
        if isinstance(doc, PoseDone):
            rows.extend(doc.rows)

    stop = SweepExecutor(rig, config, plan, run_id, collect, auto_remount=auto_remount).run()
    if not rows:  # the run stopped before its first pose
        empty = np.empty((0, 3))
        return stop, SweepData.without_rig(
            np.empty(0), np.empty(0, dtype=np.int64), empty, empty, run_id, empty
        )
    return stop, sweep_from_rows(rows, run_id)
