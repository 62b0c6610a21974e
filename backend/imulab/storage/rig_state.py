"""Each rig's own state: the mount the IMU was last left on (and how many mountings it has
had), and the rig's own calibrations in the order of the sweeps they came from."""

from __future__ import annotations

import json
import time
from typing import Any

import sqlalchemy as sa

from imulab.storage.database import Database, new_id
from imulab.storage.schema import rig_calibrations_table, rig_state_table, runs_table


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
    ) -> dict[str, Any] | None:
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
        if row is None:
            return None
        out = dict(row._mapping)
        out["calibration"] = json.loads(out.pop("json"))
        return out

    def rig_calibrations(self, rig: str) -> list[dict[str, Any]]:
        """A rig's calibrations in the order of the sweeps they came from (a refit of an old
        sweep does not become the rig's latest): {id, rig, run_id, calibration_id, created,
        calibration (the JSON, parsed)}."""
        t, runs = rig_calibrations_table, runs_table
        query = (
            sa.select(t)
            .join(runs, runs.c.id == t.c.run_id)
            .where(t.c.rig == rig)
            .order_by(runs.c.created, t.c.created)
        )
        with self.engine.connect() as conn:
            rows = [dict(r._mapping) for r in conn.execute(query).all()]
        for row in rows:
            row["calibration"] = json.loads(row.pop("json"))
        return rows
