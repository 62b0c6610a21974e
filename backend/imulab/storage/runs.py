"""The runs: each sweep's documents and samples as they arrive (the document subscriber), and
reading them back as records, documents, rows or a `SweepData`.

Each `pose` document is committed in its own transaction as it arrives, so a crash loses at
most the pose in progress. On SQLite, WAL journaling lets the server read while a sweep
writes."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import sqlalchemy as sa
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy.engine import Connection

from imulab.calibration.ground_truth import GroundTruth
from imulab.data.documents import Document, PoseDone, Remounted, Replan, RunStart, RunStop, summary
from imulab.data.states import ExitStatus, RunStatus
from imulab.data.sweep_csv import COLUMNS, Row, SweepData, sweep_from_columns
from imulab.rig.config import RigConfig
from imulab.storage.database import ACTIVE_RUN, Database, NotFound
from imulab.storage.instances import Owner
from imulab.storage.schema import documents_table, rig_state_table, runs_table, samples_table

SAMPLES_PAGE = 20_000  # samples fetched from the database at a time


class RunRecord(BaseModel):
    """A stored run of any rig: its start document's description and plan, its progress and
    its end. `created` is the start's time (Unix seconds)."""

    model_config = ConfigDict(frozen=True, json_schema_serialization_defaults_required=True)

    id: str
    created: float
    status: RunStatus
    reason: str = Field(description="why it ended (empty while it runs)")
    rig: dict[str, Any] = Field(
        description="the back-end's description (kind, device_id, …; an import's source)"
    )
    plan: dict[str, Any] = Field(description="the plan it ran (a SweepPlan's fields)")
    poses_total: int
    poses_done: int
    has_truth: bool = Field(description="simulated: its ground truth is stored")
    rig_name: str | None = Field(
        None, description="the rig it was recorded on (None: before rigs had names)"
    )
    device_id: str | None = Field(None, description="the IMU it recorded")
    owner: str | None = Field(None, description="the server instance that recorded it")
    stale: bool = Field(False, description="still 'running', its server gone")

    @property
    def rig_key(self) -> str | None:
        """The physical rig it was recorded on (a rig name and its back-end: a simulated rig
        is not the real one of the same name), as sessions key the rig's own state."""
        kind = self.rig.get("kind")
        return None if self.rig_name is None or kind is None else f"{self.rig_name}/{kind}"


def samples_digest(data: SweepData) -> str:
    """SHA-256 of a run's samples (every column as float64, recording order): the run's
    provenance in a calibration's `sources`."""
    columns = np.column_stack(
        [data.t, data.mount, data.pose, data.q_cmd_deg, data.q_deg, data.acc_g,
         data.gyro_dps, data.mag_uT, data.temp_c, data.torque_on]
    ).astype(np.float64)  # fmt: skip
    return hashlib.sha256(np.ascontiguousarray(columns).tobytes()).hexdigest()


class RunTables(Database):
    """Runs, their documents and samples."""

    def __init__(self, where: str | Path, owner: Owner | None = None) -> None:
        self._seq: dict[str, int] = {}  # each run's last document number
        self._run_rig_key: dict[str, str | None] = {}  # a running run's rig, for mountings
        super().__init__(where, owner)

    # --- writing: the document subscriber ---------------------------------------------------
    def __call__(self, doc: Document) -> None:
        """Store one document (and a pose's rows) in a single transaction."""
        with self._write_lock, self._writer.begin() as conn:
            if isinstance(doc, RunStart):
                conn.execute(
                    runs_table.insert().values(
                        id=doc.run_id,
                        created=doc.time,
                        status=RunStatus.RUNNING.value,
                        reason="",
                        rig_json=json.dumps(doc.rig),
                        plan_json=json.dumps(doc.plan),
                        truth_json=json.dumps(doc.truth) if doc.truth is not None else None,
                        poses_total=doc.poses_total,
                        poses_done=0,
                        owner=self.owner.id if self.owner else None,
                        rig=self.owner.rig if self.owner else None,
                        device_id=doc.rig.get("device_id"),
                        rig_config_json=(
                            json.dumps(doc.rig_config) if doc.rig_config is not None else None
                        ),
                    )
                )
                self._seq[doc.run_id] = 0
                self._note_mounting(conn, doc.run_id, doc.rig.get("kind"), None)
            elif isinstance(doc, Remounted):  # the session counted the new mounting already
                self._note_mounting(conn, doc.run_id, None, doc.mount)
            elif isinstance(doc, PoseDone):
                if doc.rows:
                    conn.execute(
                        samples_table.insert(),
                        [
                            {"run_id": doc.run_id, **dict(zip(COLUMNS, r, strict=True))}
                            for r in doc.rows
                        ],
                    )
                conn.execute(
                    runs_table.update()
                    .where(runs_table.c.id == doc.run_id)
                    .values(poses_done=doc.poses_done)
                )
            elif isinstance(doc, Replan):  # an adaptive sweep's poses: done and planned now
                conn.execute(
                    runs_table.update()
                    .where(runs_table.c.id == doc.run_id)
                    .values(poses_total=doc.poses_done + len(doc.poses))
                )
            elif isinstance(doc, RunStop):
                conn.execute(
                    runs_table.update()
                    .where(runs_table.c.id == doc.run_id)
                    .values(
                        status=ExitStatus(doc.exit_status).run_status.value,
                        reason=doc.reason,
                        poses_done=doc.poses_done,
                    )
                )
            seq = self._next_seq(conn, doc.run_id)
            conn.execute(
                documents_table.insert().values(
                    run_id=doc.run_id,
                    seq=seq,
                    kind=doc.kind,
                    time=doc.time,
                    body_json=json.dumps(summary(doc)),
                )
            )

    def delete_run(self, run_id: str) -> None:
        """Remove a run that never finished being stored (an import that failed or was
        cancelled part way): its samples, documents and row, in one transaction."""
        with self._write_lock, self._writer.begin() as conn:
            for table in (samples_table, documents_table):
                conn.execute(table.delete().where(table.c.run_id == run_id))
            conn.execute(runs_table.delete().where(runs_table.c.id == run_id))
        self._seq.pop(run_id, None)
        self._run_rig_key.pop(run_id, None)

    def _note_mounting(
        self, conn: Connection, run_id: str, kind: str | None, mount: int | None
    ) -> None:
        """Name the rig's present mounting in the run's mountings (at its start: the
        installed mount's; after a remount: `mount`'s). A run without a rig name (a script's
        storage) keeps none."""
        if kind is not None:
            self._run_rig_key[run_id] = None if self.owner is None else f"{self.owner.rig}/{kind}"
        key = self._run_rig_key.get(run_id)
        if key is None:
            return
        state = conn.execute(
            sa.select(rig_state_table.c.installed_mount, rig_state_table.c.mountings).where(
                rig_state_table.c.rig == key
            )
        ).first()
        installed, count = (0, 1) if state is None else (int(state[0]), int(state[1]))
        here = runs_table.c.id == run_id
        stored = conn.execute(sa.select(runs_table.c.mountings_json).where(here)).scalar()
        known = json.loads(stored or "{}")
        known[str(installed if mount is None else mount)] = f"{key}#{count}"
        conn.execute(runs_table.update().where(here).values(mountings_json=json.dumps(known)))

    def mountings(self, run_id: str) -> dict[int, str]:
        """The run's mounts' mounting names (empty: recorded before mountings were kept)."""
        self.run(run_id)
        query = sa.select(runs_table.c.mountings_json).where(runs_table.c.id == run_id)
        with self.engine.connect() as conn:
            text = conn.execute(query).scalar()
        return {int(m): name for m, name in json.loads(text or "{}").items()}

    def _next_seq(self, conn: Connection, run_id: str) -> int:
        if run_id not in self._seq:
            last = conn.execute(
                sa.select(sa.func.max(documents_table.c.seq)).where(
                    documents_table.c.run_id == run_id
                )
            ).scalar()
            self._seq[run_id] = int(last or 0)
        self._seq[run_id] += 1
        return self._seq[run_id]

    # --- reading runs -------------------------------------------------------------------
    _RUN_COLUMNS = (
        runs_table.c.id,
        runs_table.c.created,
        runs_table.c.status,
        runs_table.c.reason,
        runs_table.c.rig_json,
        runs_table.c.plan_json,
        runs_table.c.truth_json.is_not(None).label("has_truth"),
        runs_table.c.poses_total,
        runs_table.c.poses_done,
        runs_table.c.rig,
        runs_table.c.device_id,
        runs_table.c.owner,
    )

    @staticmethod
    def _record(row: sa.Row[Any], live: set[str]) -> RunRecord:
        rid, created, status, why, rig, plan, has_truth, total, done, name, device, owner = tuple(
            row
        )
        stale = status in ACTIVE_RUN and owner is not None and owner not in live
        return RunRecord(
            id=rid, created=created, status=RunStatus(status), reason=why, rig=json.loads(rig),
            plan=json.loads(plan), poses_total=total, poses_done=done, has_truth=bool(has_truth),
            rig_name=name, device_id=device, owner=owner, stale=stale,
        )  # fmt: skip

    def runs(self, rig: str | None = None, device: str | None = None) -> list[RunRecord]:
        """Runs of every rig, newest first; or of one rig, or one device."""
        query = sa.select(*self._RUN_COLUMNS).order_by(runs_table.c.created.desc())
        if rig is not None:
            query = query.where(runs_table.c.rig == rig)
        if device is not None:
            query = query.where(runs_table.c.device_id == device)
        live = self._live_owners()
        with self.engine.connect() as conn:
            return [self._record(r, live) for r in conn.execute(query).all()]

    def run(self, run_id: str) -> RunRecord:
        query = sa.select(*self._RUN_COLUMNS).where(runs_table.c.id == run_id)
        with self.engine.connect() as conn:
            row = conn.execute(query).first()
        if row is None:
            raise NotFound(f"no run {run_id!r}")
        return self._record(row, self._live_owners())

    def run_config(self, run_id: str) -> RigConfig | None:
        """The rig config the run was recorded with (None for a run from before snapshots)."""
        self.run(run_id)
        query = sa.select(runs_table.c.rig_config_json).where(runs_table.c.id == run_id)
        with self.engine.connect() as conn:
            text = conn.execute(query).scalar()
        return RigConfig.model_validate_json(text) if text else None

    def truth(self, run_id: str) -> GroundTruth | None:
        """The simulator's true parameters for a simulated run, else None."""
        self.run(run_id)
        query = sa.select(runs_table.c.truth_json).where(runs_table.c.id == run_id)
        with self.engine.connect() as conn:
            truth = conn.execute(query).scalar()
        return GroundTruth.model_validate_json(truth) if truth is not None else None

    def documents(self, run_id: str) -> list[dict[str, Any]]:
        self.run(run_id)
        query = (
            sa.select(documents_table.c.body_json)
            .where(documents_table.c.run_id == run_id)
            .order_by(documents_table.c.seq)
        )
        with self.engine.connect() as conn:
            return [json.loads(b) for b in conn.execute(query).scalars()]

    def rows(self, run_id: str) -> Iterator[Row]:
        """The run's samples in recording order, COLUMNS order."""
        self.run(run_id)
        query = (
            sa.select(*(samples_table.c[name] for name in COLUMNS))
            .where(samples_table.c.run_id == run_id)
            .order_by(samples_table.c.key)
        )
        with self.engine.connect() as conn:
            rows = [Row._make(r) for r in conn.execute(query).all()]
        return iter(rows)

    def sweep_data(self, run_id: str) -> SweepData:
        """The run's samples as a sweep, straight from the database (no CSV in between),
        fetched a page at a time into float64 (None, an empty cell, becomes NaN)."""
        self.run(run_id)
        query = (
            sa.select(*(samples_table.c[name] for name in COLUMNS))
            .where(samples_table.c.run_id == run_id)
            .order_by(samples_table.c.key)
        )
        pages: list[NDArray[np.float64]] = []
        with self.engine.connect() as conn:
            result = conn.execution_options(yield_per=SAMPLES_PAGE).execute(query)
            for page in result.partitions():
                values = [tuple(r) for r in page]  # a Row makes numpy probe it key by key
                pages.append(np.array(values, dtype=np.float64).reshape(len(page), len(COLUMNS)))
        table = np.concatenate(pages) if pages else np.empty((0, len(COLUMNS)))
        col = {name: table[:, i] for i, name in enumerate(COLUMNS)}
        data = sweep_from_columns(col, f"run {run_id}")
        names = self.mountings(run_id)
        if not names:
            return data
        return replace(data, mounting=np.array([names.get(int(m), "") for m in data.mount]))
