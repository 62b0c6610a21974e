"""Each rig's own state: the mount the IMU was last left on (and how many mountings it has
had), and the rig's own calibrations in the order of the sweeps they came from."""

from __future__ import annotations

import time
from typing import Any

import sqlalchemy as sa
from pydantic import BaseModel, ConfigDict, Field

from imulab.rig.calibration import RigCalibration
from imulab.storage.database import Database, new_id
from imulab.storage.schema import rig_calibrations_table, rig_state_table, runs_table


class RigCalibrationRecord(BaseModel):
    """One of a rig's own calibrations: which sweep and IMU fit it came from, and when."""

    model_config = ConfigDict(frozen=True, json_schema_serialization_defaults_required=True)

    id: str
    run_id: str = Field(description="the sweep it was fitted from")
    calibration_id: str | None = Field(description="the IMU calibration fitted with it")
    created: float = Field(description="when it was stored, Unix seconds")
    calibration: RigCalibration

    @classmethod
    def from_row(cls, row: sa.Row[Any]) -> RigCalibrationRecord:
        """The record of a rig_calibrations row (its `json` parsed)."""
        m = row._mapping
        return cls(
            id=m["id"],
            run_id=m["run_id"],
            calibration_id=m["calibration_id"],
            created=m["created"],
            calibration=RigCalibration.model_validate_json(m["json"]),
        )


class RigStateTables(Database):
    """The rig's physical state and its own calibrations, keyed by the rig's name."""

    # --- the rig's physical state ---------------------------------------------------------
    def installed_mount(self, rig: str) -> int:
        """The mount the IMU was last left on, on this rig (0 when never recorded)."""
        query = sa.select(rig_state_table.c.installed_mount).where(rig_state_table.c.rig == rig)
        with self.engine.connect() as conn:
            mount = conn.execute(query).scalar()
        return int(mount) if mount is not None else 0

    def set_installed_mount(self, rig: str, mount: int) -> None:
        """The IMU was mounted (again) on `mount`: a new mounting of it on this rig."""
        values: dict[str, Any] = {"installed_mount": mount, "updated": time.time()}
        with self._write_lock, self._writer.begin() as conn:
            done = conn.execute(
                rig_state_table.update()
                .where(rig_state_table.c.rig == rig)
                .values(mountings=rig_state_table.c.mountings + 1, **values)
            )
            if done.rowcount == 0:
                # never recorded: the IMU was on its first mounting, this is its second
                conn.execute(rig_state_table.insert().values(rig=rig, mountings=2, **values))

    # --- the rig's own calibrations -------------------------------------------------------
    def add_rig_calibration(
        self, rig: str, run_id: str, calibration_id: str | None, rig_json: str
    ) -> str:
        rig_cal_id = new_id("rigcal")
        with self._write_lock, self._writer.begin() as conn:
            conn.execute(
                rig_calibrations_table.insert().values(
                    id=rig_cal_id,
                    rig=rig,
                    run_id=run_id,
                    calibration_id=calibration_id,
                    created=time.time(),
                    json=rig_json,
                )
            )
        return rig_cal_id

    def latest_rig_calibration(
        self, rig: str, before_run: str | None = None
    ) -> RigCalibrationRecord | None:
        """The rig's calibration from its latest sweep (as rig_calibrations orders them);
        `before_run`: from a sweep recorded before that one (the prior of its fit: never the
        run's own data twice)."""
        t, runs = rig_calibrations_table, runs_table
        query = sa.select(t).join(runs, runs.c.id == t.c.run_id).where(t.c.rig == rig)
        if before_run is not None:
            started = sa.select(runs.c.created).where(runs.c.id == before_run).scalar_subquery()
            query = query.where(runs.c.created < started)
        query = query.order_by(runs.c.created.desc(), t.c.created.desc()).limit(1)
        with self.engine.connect() as conn:
            row = conn.execute(query).first()
        return None if row is None else RigCalibrationRecord.from_row(row)

    def rig_calibrations(self, rig: str) -> list[RigCalibrationRecord]:
        """A rig's calibrations in the order of the sweeps they came from (a refit of an old
        sweep does not become the rig's latest)."""
        t, runs = rig_calibrations_table, runs_table
        query = (
            sa.select(t)
            .join(runs, runs.c.id == t.c.run_id)
            .where(t.c.rig == rig)
            .order_by(runs.c.created, t.c.created)
        )
        with self.engine.connect() as conn:
            return [RigCalibrationRecord.from_row(r) for r in conn.execute(query).all()]
