"""Run a sweep straight into memory: for notebooks, benchmarks and tests."""

from __future__ import annotations

import io
from collections.abc import Callable

import numpy as np

from imulab.acquisition.executor import SweepExecutor
from imulab.data.documents import Document, PoseDone, RunStop
from imulab.data.plans import SweepPlan
from imulab.data.sweep_csv import Row, SweepData, parse_sweep_csv, write_rows
from imulab.devices.interfaces import RigBackend
from imulab.rig.config import RigConfig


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
    text = io.StringIO()
    write_rows(text, rows)
    return stop, parse_sweep_csv(text.getvalue(), run_id)
