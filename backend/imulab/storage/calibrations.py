"""The calibrations fitted from runs: stored as their JSON, listed with their run's rig."""

from __future__ import annotations

import time
from typing import Any

import sqlalchemy as sa

from imulab.storage.database import Database, NotFound, new_id
from imulab.storage.schema import calibrations_table, runs_table


class CalibrationTables(Database):
    """Calibrations (contract 2's JSON) and the run each came from."""

    # --- calibrations ---------------------------------------------------------------------
    def add_calibration(self, run_id: str, method: str, calibration_json: str) -> str:
        self._require_run(run_id)
        cal_id = new_id("cal")
        with self._write_lock, self._writer.begin() as conn:
            conn.execute(
                calibrations_table.insert().values(
                    id=cal_id,
                    run_id=run_id,
                    method=method,
                    created=time.time(),
                    json=calibration_json,
                )
            )
        return cal_id

    _CALIBRATION_ROW = (
        calibrations_table.c.id,
        calibrations_table.c.run_id,
        calibrations_table.c.method,
        calibrations_table.c.created,
        runs_table.c.rig,
    )

    def _calibrations_query(self) -> sa.Select[Any]:
        return sa.select(*self._CALIBRATION_ROW).join(
            runs_table, runs_table.c.id == calibrations_table.c.run_id
        )

    def calibrations(self, run_id: str | None = None) -> list[dict[str, Any]]:
        """Listing rows, newest first: id, run_id, method, created, rig (the run's)."""
        c = calibrations_table.c
        query = self._calibrations_query().order_by(c.created.desc())
        if run_id is not None:
            query = query.where(c.run_id == run_id)
        with self.engine.connect() as conn:
            return [dict(r._mapping) for r in conn.execute(query).all()]

    def calibration(self, cal_id: str) -> dict[str, Any]:
        """One calibration's listing row: id, run_id, method, created, rig."""
        query = self._calibrations_query().where(calibrations_table.c.id == cal_id)
        with self.engine.connect() as conn:
            row = conn.execute(query).first()
        if row is None:
            raise NotFound(f"no calibration {cal_id!r}")
        return dict(row._mapping)

    def calibration_json(self, cal_id: str) -> str:
        query = sa.select(calibrations_table.c.json).where(calibrations_table.c.id == cal_id)
        with self.engine.connect() as conn:
            text = conn.execute(query).scalar()
        if text is None:
            raise NotFound(f"no calibration {cal_id!r}")
        return str(text)
