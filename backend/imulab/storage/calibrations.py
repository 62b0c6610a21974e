"""The calibrations fitted from runs: stored as their JSON, listed with their run's rig."""

from __future__ import annotations

import time
from typing import Any

import sqlalchemy as sa
from pydantic import BaseModel, ConfigDict, Field

from imulab.storage.database import Database, NotFound, new_id
from imulab.storage.schema import calibrations_table, runs_table


class CalibrationRecord(BaseModel):
    """A stored calibration's listing row (its JSON is `calibration_json`)."""

    model_config = ConfigDict(frozen=True, json_schema_serialization_defaults_required=True)

    id: str
    run_id: str = Field(description="the run it was fitted from")
    method: str
    created: float = Field(description="when it was stored, Unix seconds")
    rig: str | None = Field(None, description="its run's rig (None: before rigs had names)")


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

    def calibrations(self, run_id: str | None = None) -> list[CalibrationRecord]:
        """Listing rows, newest first."""
        c = calibrations_table.c
        query = self._calibrations_query().order_by(c.created.desc())
        if run_id is not None:
            query = query.where(c.run_id == run_id)
        with self.engine.connect() as conn:
            return [CalibrationRecord.model_validate(r._mapping) for r in conn.execute(query)]

    def calibration(self, cal_id: str) -> CalibrationRecord:
        """One calibration's listing row."""
        query = self._calibrations_query().where(calibrations_table.c.id == cal_id)
        with self.engine.connect() as conn:
            row = conn.execute(query).first()
        if row is None:
            raise NotFound(f"no calibration {cal_id!r}")
        return CalibrationRecord.model_validate(row._mapping)

    def calibration_json(self, cal_id: str) -> str:
        query = sa.select(calibrations_table.c.json).where(calibrations_table.c.id == cal_id)
        with self.engine.connect() as conn:
            text = conn.execute(query).scalar()
        if text is None:
            raise NotFound(f"no calibration {cal_id!r}")
        return str(text)
