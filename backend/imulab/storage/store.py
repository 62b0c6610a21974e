"""Storage of runs, their documents and samples, the calibrations fitted from them, and jobs.

A subscriber to the document stream: each `pose` document is committed in its own
transaction as it arrives, so a crash loses at most the pose in progress. On SQLite, WAL
journaling lets the server read while a sweep writes. Several servers, one rig each, may
share one database: each run and job carries its rig and its owner (`instances`).
"""

from __future__ import annotations

import hashlib
import json
import threading
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import sqlalchemy as sa
from sqlalchemy.engine import Connection

from imulab.acquisition.documents import (
    Document,
    PoseDone,
    Remounted,
    Replan,
    RunStart,
    RunStop,
    summary,
)
from imulab.acquisition.sweep_csv import COLUMNS, Row, SweepData, sweep_from_columns
from imulab.rig.config import RigConfig
from imulab.storage import migrate
from imulab.storage.engine import StorageError, database_url, hide_password, make_engine, reason
from imulab.storage.instances import Lease, Owner, dead_instances_of, live_instances
from imulab.storage.schema import (
    calibrations_table,
    documents_table,
    instances_table,
    job_documents_table,
    jobs_table,
    rig_calibrations_table,
    rig_state_table,
    runs_table,
    samples_table,
)

JOB_STATUSES = ("queued", "running", "paused", "completed", "failed", "cancelled")
ACTIVE_JOB = ("queued", "running", "paused")
ACTIVE_RUN = ("running", "paused")


class NotFound(KeyError):
    """No run, calibration or job with that id."""


@dataclass(frozen=True)
class RunRecord:
    id: str
    created: float
    status: str
    reason: str
    rig: dict[str, Any]  # the back-end's description (kind, device_id, …)
    plan: dict[str, Any]
    poses_total: int
    poses_done: int
    has_truth: bool
    rig_name: str | None = None  # the rig it was recorded on (None: before rigs had names)
    device_id: str | None = None
    owner: str | None = None
    stale: bool = False  # still 'running', but the server recording it is gone

    def as_dict(self) -> dict[str, Any]:
        return self.__dict__.copy()

    @property
    def rig_key(self) -> str | None:
        """The physical rig it was recorded on (a rig name and its back-end: a simulated rig
        is not the real one of the same name), as sessions key the rig's own state."""
        kind = self.rig.get("kind")
        return None if self.rig_name is None or kind is None else f"{self.rig_name}/{kind}"


def new_id(prefix: str) -> str:
    """A sortable, readable id: prefix-YYYYmmdd-HHMMSS-xxxx."""
    return f"{prefix}-{time.strftime('%Y%m%d-%H%M%S')}-{uuid.uuid4().hex[:6]}"


def samples_digest(data: SweepData) -> str:
    """SHA-256 of a run's samples (every column as float64, recording order): the run's
    provenance in a calibration's `sources`."""
    columns = np.column_stack(
        [data.t, data.mount, data.pose, data.q_cmd_deg, data.q_deg, data.acc_g,
         data.gyro_dps, data.mag_uT, data.temp_c, data.torque_on]
    ).astype(np.float64)  # fmt: skip
    return hashlib.sha256(np.ascontiguousarray(columns).tobytes()).hexdigest()


class Storage:
    """One database; safe to share between threads (the engine pools connections).

    With an `owner` (a server instance) the storage registers it, marks interrupted what the
    same rig's dead instances left running, renews its lease and stamps what it records."""

    def __init__(self, where: str | Path, owner: Owner | None = None) -> None:
        self.url = database_url(where)
        self.engine = make_engine(self.url)
        self.owner = owner
        self._writer = self.engine.execution_options(immediate=True)
        # One writer at a time keeps each run's document numbering simple and gap-free.
        self._write_lock = threading.RLock()
        self._seq: dict[str, int] = {}
        self._run_rig_key: dict[str, str | None] = {}  # a running run's rig, for mountings
        self._lease: Lease | None = None
        try:
            migrate.upgrade(self.engine)
            if owner is not None:
                self._lease = Lease(self.engine, owner)
                with self._writer.begin() as conn:
                    holder = next(
                        (who for who in live_instances(conn).values() if who[0] == owner.rig),
                        None,
                    )
                    self._lease.register(conn, holder)
                    self._recover(conn, owner)
                self._lease.start()
        except sa.exc.DBAPIError as exc:
            self.engine.dispose()
            raise StorageError(
                f"cannot open the database {hide_password(self.url)}: {reason(exc)}"
            ) from None
        except StorageError:
            self.engine.dispose()
            raise

    def _recover(self, conn: Connection, owner: Owner) -> None:
        """Mark interrupted the runs and jobs this rig's earlier instances left going (and
        those from before owners existed): nobody will finish them. Another rig's are left
        alone, whether its server is alive or not (its own next start repairs them)."""
        stale = dead_instances_of(conn, owner.rig)
        live = [*live_instances(conn), owner.id]

        def orphaned(table: sa.Table) -> sa.ColumnElement[bool]:
            """Rows nobody will finish: no owner, or this rig's with no live owner."""
            gone = sa.and_(table.c.rig == owner.rig, table.c.owner.not_in(live))
            return sa.or_(table.c.owner.is_(None), gone)

        mine = orphaned(runs_table)
        conn.execute(
            runs_table.update()
            .where(runs_table.c.status.in_(ACTIVE_RUN), mine)
            .values(status="interrupted", reason="the server stopped during the run")
        )
        jobs_mine = orphaned(jobs_table)
        for job_id, detail in conn.execute(
            sa.select(jobs_table.c.id, jobs_table.c.detail_json).where(
                jobs_table.c.status.in_(ACTIVE_JOB), jobs_mine
            )
        ).all():
            body = {**json.loads(detail), "reason": "the server stopped during the job"}
            body.update({k: "failed" for k in ("status", "state", "exit_status") if k in body})
            conn.execute(
                jobs_table.update()
                .where(jobs_table.c.id == job_id)
                .values(status="failed", updated=time.time(), detail_json=json.dumps(body))
            )
        if stale:
            conn.execute(instances_table.delete().where(instances_table.c.id.in_(stale)))

    def close(self) -> None:
        if self._lease is not None:
            self._lease.close()
        self.engine.dispose()

    def _live_owners(self) -> set[str]:
        with self.engine.connect() as conn:
            return set(live_instances(conn))

    # --- writing: the document subscriber ---------------------------------------------------
    def __call__(self, doc: Document) -> None:
        """Store one document (and a pose's rows) in a single transaction."""
        with self._write_lock, self._writer.begin() as conn:
            if isinstance(doc, RunStart):
                conn.execute(
                    runs_table.insert().values(
                        id=doc.run_id,
                        created=doc.time,
                        status="running",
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
                status = {"success": "completed", "aborted": "aborted", "failed": "failed"}
                conn.execute(
                    runs_table.update()
                    .where(runs_table.c.id == doc.run_id)
                    .values(
                        status=status[doc.exit_status],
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
            rid, created, status, why, json.loads(rig), json.loads(plan), total, done,
            bool(has_truth), name, device, owner, stale,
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

    def truth(self, run_id: str) -> dict[str, Any] | None:
        """The simulator's true parameters for a simulated run, else None."""
        self.run(run_id)
        query = sa.select(runs_table.c.truth_json).where(runs_table.c.id == run_id)
        with self.engine.connect() as conn:
            truth = conn.execute(query).scalar()
        return json.loads(truth) if truth is not None else None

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
            rows = [tuple(r) for r in conn.execute(query).all()]
        return iter(rows)

    def sweep_data(self, run_id: str) -> SweepData:
        """The run's samples as a sweep, straight from the database (no CSV in between)."""
        rows = list(self.rows(run_id))
        table = np.array(
            [[np.nan if v is None else v for v in r] for r in rows], dtype=float
        ).reshape(len(rows), len(COLUMNS))
        col = {name: table[:, i] for i, name in enumerate(COLUMNS)}
        data = sweep_from_columns(col, f"run {run_id}")
        names = self.mountings(run_id)
        if not names:
            return data
        return replace(data, mounting=np.array([names.get(int(m), "") for m in data.mount]))

    # --- calibrations ---------------------------------------------------------------------
    def add_calibration(self, run_id: str, method: str, calibration_json: str) -> str:
        self.run(run_id)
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

    # --- jobs ---------------------------------------------------------------------------
    def save_job(
        self,
        job_id: str,
        kind: str,
        run_id: str | None,
        status: str,
        detail: dict[str, Any],
        progress: tuple[int, int] = (0, 0),
    ) -> None:
        """Insert or update a job's status, progress (done, total) and detail."""
        if status not in JOB_STATUSES:
            raise ValueError(f"unknown job status {status!r}")
        now = time.time()
        values = {
            "status": status,
            "updated": now,
            "detail_json": json.dumps(detail),
            "progress_done": progress[0],
            "progress_total": progress[1],
        }
        with self._write_lock, self._writer.begin() as conn:
            done = conn.execute(
                jobs_table.update().where(jobs_table.c.id == job_id).values(**values)
            )
            if done.rowcount == 0:
                conn.execute(
                    jobs_table.insert().values(
                        id=job_id,
                        kind=kind,
                        run_id=run_id,
                        created=now,
                        owner=self.owner.id if self.owner else None,
                        rig=self.owner.rig if self.owner else None,
                        **values,
                    )
                )

    def jobs(
        self, kind: str | None = None, run_id: str | None = None, rig: str | None = None
    ) -> list[dict[str, Any]]:
        """Stored jobs, newest first: {id, kind, run_id, status, created, updated, detail,
        progress {done, total}, rig, owner, stale}."""
        c = jobs_table.c
        query = sa.select(jobs_table).order_by(c.created.desc())
        for column, value in ((c.kind, kind), (c.run_id, run_id), (c.rig, rig)):
            if value is not None:
                query = query.where(column == value)
        live = self._live_owners()
        with self.engine.connect() as conn:
            return [self._job(r, live) for r in conn.execute(query).all()]

    def job(self, job_id: str) -> dict[str, Any]:
        with self.engine.connect() as conn:
            row = conn.execute(sa.select(jobs_table).where(jobs_table.c.id == job_id)).first()
        if row is None:
            raise NotFound(f"no job {job_id!r}")
        return self._job(row, self._live_owners())

    @staticmethod
    def _job(row: sa.Row[Any], live: set[str]) -> dict[str, Any]:
        job = dict(row._mapping)
        job["detail"] = json.loads(job.pop("detail_json"))
        job["progress"] = {"done": job.pop("progress_done"), "total": job.pop("progress_total")}
        owner = job["owner"]
        job["stale"] = job["status"] in ACTIVE_JOB and owner is not None and owner not in live
        return job

    def add_job_documents(self, job_id: str, docs: list[dict[str, Any]]) -> None:
        """Documents a job emitted (a training's epochs, a fit's end), in one transaction; a
        sweep's documents are its run's."""
        if not docs:
            return
        with self._write_lock, self._writer.begin() as conn:
            last = conn.execute(
                sa.select(sa.func.max(job_documents_table.c.seq)).where(
                    job_documents_table.c.job_id == job_id
                )
            ).scalar()
            conn.execute(
                job_documents_table.insert(),
                [
                    {
                        "job_id": job_id,
                        "seq": int(last or 0) + 1 + i,
                        "kind": str(doc.get("kind", "")),
                        "time": float(doc.get("time", time.time())),
                        "body_json": json.dumps(doc),
                    }
                    for i, doc in enumerate(docs)
                ],
            )

    def job_documents(self, job_id: str) -> list[dict[str, Any]]:
        """Everything a job emitted, in order: a sweep's run documents, or its own."""
        self.job(job_id)
        runs = sa.select(documents_table.c.seq, documents_table.c.body_json).where(
            documents_table.c.run_id == job_id
        )
        own = sa.select(job_documents_table.c.seq, job_documents_table.c.body_json).where(
            job_documents_table.c.job_id == job_id
        )
        query = sa.union_all(runs, own).order_by("seq")
        with self.engine.connect() as conn:
            return [json.loads(body) for _, body in conn.execute(query).all()]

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
