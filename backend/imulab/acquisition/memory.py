"""Run a sweep straight into memory: for notebooks, benchmarks and tests."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace

import numpy as np

from imulab.acquisition.documents import Document, PoseDone, RunStop
from imulab.acquisition.executor import SweepExecutor
from imulab.acquisition.plans import SweepPlan
from imulab.acquisition.sweep_csv import COLUMNS, Row, SweepData, sweep_from_columns
from imulab.devices.interfaces import RigBackend
from imulab.rig.config import RigConfig


def sweep_from_rows(
    rows: Sequence[Row], source: str, mountings: Mapping[int, str] | None = None
) -> SweepData:
    """The sweep that `write_rows` then `parse_sweep_csv` make of `rows` (COLUMNS order, None
    for an empty cell: NaN here), built from the rows directly. The values keep their full
    precision (the CSV's text holds 9 significant digits); `mountings` (mount → name) fills
    `mounting` as the CSV's column would. Rows are trusted: they come from the executor, so
    the CSV reader's checks on foreign files are not repeated."""
    table = np.array(rows, dtype=float).reshape(len(rows), len(COLUMNS)).T.copy()
    data = sweep_from_columns(dict(zip(COLUMNS, table, strict=True)), source)
    if mountings is None:
        return data
    mounts, at = np.unique(data.mount, return_inverse=True)
    names = np.asarray([mountings.get(int(m), "").strip() for m in mounts], dtype=str)
    return replace(data, mounting=names[at])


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
