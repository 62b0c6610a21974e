"""Storage of runs, their documents and samples, the calibrations fitted from them and jobs.

SQLAlchemy Core over SQLite by default (a file path), or any database URL SQLAlchemy knows
(PostgreSQL: ``postgresql+psycopg://user@host/db``). A subscriber to the document stream:
each `pose` document is committed in its own transaction as it arrives, so a crash loses at
most the pose in progress. On SQLite, WAL journaling lets the server read while a sweep writes.
"""

from __future__ import annotations

import json
import re
import threading
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import sqlalchemy as sa
from sqlalchemy.engine import Connection, Engine

from imulab.acquisition.documents import Document, PoseDone, RunStart, RunStop, summary
from imulab.acquisition.sweep_csv import COLUMNS, Row

metadata = sa.MetaData()
_ID = sa.String(64)
# Samples keep their recording order by an autoincrementing key (SQLite's rowid alias).
_SAMPLE_KEY = sa.BigInteger().with_variant(sa.Integer(), "sqlite")

runs_table = sa.Table(
    "runs",
    metadata,
    sa.Column("id", _ID, primary_key=True),
    sa.Column("created", sa.Float, nullable=False),
    sa.Column("status", sa.String(32), nullable=False),
    sa.Column("reason", sa.Text, nullable=False, default=""),
    sa.Column("rig_json", sa.Text, nullable=False),
    sa.Column("plan_json", sa.Text, nullable=False),
    sa.Column("truth_json", sa.Text),
    sa.Column("poses_total", sa.Integer, nullable=False),
    sa.Column("poses_done", sa.Integer, nullable=False, default=0),
)
documents_table = sa.Table(
    "documents",
    metadata,
    sa.Column("run_id", _ID, sa.ForeignKey("runs.id"), primary_key=True),
    sa.Column("seq", sa.Integer, primary_key=True),
    sa.Column("kind", sa.String(32), nullable=False),
    sa.Column("time", sa.Float, nullable=False),
    sa.Column("body_json", sa.Text, nullable=False),
)
samples_table = sa.Table(
    "samples",
    metadata,
    sa.Column("key", _SAMPLE_KEY, primary_key=True, autoincrement=True),
    sa.Column("run_id", _ID, sa.ForeignKey("runs.id"), nullable=False, index=True),
    *(sa.Column(name, sa.Integer if name in ("mount", "pose") else sa.Float) for name in COLUMNS),
)
calibrations_table = sa.Table(
    "calibrations",
    metadata,
    sa.Column("id", _ID, primary_key=True),
    sa.Column("run_id", _ID, sa.ForeignKey("runs.id"), nullable=False),
    sa.Column("method", sa.String(32), nullable=False),
    sa.Column("created", sa.Float, nullable=False),
    sa.Column("json", sa.Text, nullable=False),
)
jobs_table = sa.Table(
    "jobs",
    metadata,
    sa.Column("id", _ID, primary_key=True),
    sa.Column("kind", sa.String(16), nullable=False),  # sweep, fit, train
    sa.Column("run_id", _ID),
    sa.Column("status", sa.String(16), nullable=False),
    sa.Column("created", sa.Float, nullable=False),
    sa.Column("updated", sa.Float, nullable=False),
    sa.Column("detail_json", sa.Text, nullable=False),
)

rig_state_table = sa.Table(
    "rig_state",
    metadata,
    sa.Column("rig", sa.String(200), primary_key=True),  # back-end kind / rig config name
    sa.Column("installed_mount", sa.Integer, nullable=False),
    sa.Column("updated", sa.Float, nullable=False),
)

JOB_STATUSES = ("queued", "running", "paused", "completed", "failed", "cancelled")
_ACTIVE_JOB = ("queued", "running", "paused")
_URL = re.compile(r"^[a-z][a-z0-9+]*://")


class NotFound(KeyError):
    """No run, calibration or job with that id."""


class StorageError(RuntimeError):
    """The database cannot be opened (nothing listens, wrong password, unwritable file)."""


def hide_password(url: str) -> str:
    """A database URL fit for a log: user@host kept, the password replaced."""
    return re.sub(r"(://[^:/@]+):[^@]*@", r"\1:***@", url)


@dataclass(frozen=True)
class RunRecord:
    id: str
    created: float
    status: str
    reason: str
    rig: dict[str, Any]
    plan: dict[str, Any]
    poses_total: int
    poses_done: int
    has_truth: bool

    def as_dict(self) -> dict[str, Any]:
        return self.__dict__.copy()


def new_id(prefix: str) -> str:
    """A sortable, readable id: prefix-YYYYmmdd-HHMMSS-xxxx."""
    return f"{prefix}-{time.strftime('%Y%m%d-%H%M%S')}-{uuid.uuid4().hex[:6]}"


def database_url(where: str | Path) -> str:
    """A SQLAlchemy URL from a URL or a file path (a path means SQLite)."""
    text = str(where)
    if _URL.match(text):
        return text
    path = Path(text)
    path.parent.mkdir(parents=True, exist_ok=True)
    return f"sqlite:///{path}"


def _engine(url: str) -> Engine:
    if not url.startswith("sqlite"):
        return sa.create_engine(url, pool_pre_ping=True)
    engine = sa.create_engine(url, connect_args={"check_same_thread": False})

    @sa.event.listens_for(engine, "connect")
    def _sqlite_pragmas(dbapi_connection: Any, _record: Any) -> None:
        dbapi_connection.isolation_level = None  # SQLAlchemy's events issue BEGIN below
        cursor = dbapi_connection.cursor()
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute("PRAGMA synchronous=NORMAL")
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.close()

    @sa.event.listens_for(engine, "begin")
    def _begin(conn: Connection) -> None:
        # Writers take the lock at the start, so none has to upgrade mid-transaction;
        # readers stay deferred and, under WAL, never wait for a writer.
        immediate = conn.get_execution_options().get("immediate", False)
        conn.exec_driver_sql("BEGIN IMMEDIATE" if immediate else "BEGIN")

    return engine


class Storage:
    """One database; safe to share between threads (the engine pools connections)."""

    def __init__(self, where: str | Path) -> None:
        self.url = database_url(where)
        self.engine = _engine(self.url)
        self._writer = self.engine.execution_options(immediate=True)
        # One writer at a time keeps each run's document numbering simple and gap-free.
        self._write_lock = threading.RLock()
        self._seq: dict[str, int] = {}
        try:
            metadata.create_all(self.engine)
        except sa.exc.OperationalError as exc:
            self.engine.dispose()
            lines = [ln.strip() for ln in str(exc.orig or exc).splitlines() if ln.strip()]
            raise StorageError(
                f"cannot open the database {hide_password(self.url)}: {' '.join(lines[:2])}"
            ) from None
        with self._writer.begin() as conn:  # runs and jobs still going when the last process died
            conn.execute(
                runs_table.update()
                .where(runs_table.c.status.in_(("running", "paused")))
                .values(status="interrupted", reason="the server stopped during the run")
            )
            for job_id, detail in conn.execute(
                sa.select(jobs_table.c.id, jobs_table.c.detail_json).where(
                    jobs_table.c.status.in_(_ACTIVE_JOB)
                )
            ).all():
                body = {**json.loads(detail), "reason": "the server stopped during the job"}
                body.update({k: "failed" for k in ("status", "state", "exit_status") if k in body})
                conn.execute(
                    jobs_table.update()
                    .where(jobs_table.c.id == job_id)
                    .values(status="failed", updated=time.time(), detail_json=json.dumps(body))
                )

    def close(self) -> None:
        self.engine.dispose()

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
                    )
                )
                self._seq[doc.run_id] = 0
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

    # --- reading ------------------------------------------------------------------------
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
    )

    @staticmethod
    def _record(row: sa.Row[Any]) -> RunRecord:
        rid, created, status, reason, rig, plan, has_truth, total, done = tuple(row)
        return RunRecord(
            rid, created, status, reason, json.loads(rig), json.loads(plan), total, done,
            bool(has_truth),
        )  # fmt: skip

    def runs(self) -> list[RunRecord]:
        """All runs, newest first."""
        query = sa.select(*self._RUN_COLUMNS).order_by(runs_table.c.created.desc())
        with self.engine.connect() as conn:
            return [self._record(r) for r in conn.execute(query).all()]

    def run(self, run_id: str) -> RunRecord:
        query = sa.select(*self._RUN_COLUMNS).where(runs_table.c.id == run_id)
        with self.engine.connect() as conn:
            row = conn.execute(query).first()
        if row is None:
            raise NotFound(f"no run {run_id!r}")
        return self._record(row)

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
    )

    def calibrations(self, run_id: str | None = None) -> list[dict[str, Any]]:
        c = calibrations_table.c
        query = sa.select(*self._CALIBRATION_ROW).order_by(c.created.desc())
        if run_id is not None:
            query = query.where(c.run_id == run_id)
        with self.engine.connect() as conn:
            return [dict(r._mapping) for r in conn.execute(query).all()]

    def calibration(self, cal_id: str) -> dict[str, Any]:
        """One calibration's listing row: id, run_id, method, created."""
        query = sa.select(*self._CALIBRATION_ROW).where(calibrations_table.c.id == cal_id)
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
        self, job_id: str, kind: str, run_id: str | None, status: str, detail: dict[str, Any]
    ) -> None:
        """Insert or update a job's status and detail (progress, history, result ids)."""
        if status not in JOB_STATUSES:
            raise ValueError(f"unknown job status {status!r}")
        now = time.time()
        values = {"status": status, "updated": now, "detail_json": json.dumps(detail)}
        with self._write_lock, self._writer.begin() as conn:
            done = conn.execute(
                jobs_table.update().where(jobs_table.c.id == job_id).values(**values)
            )
            if done.rowcount == 0:
                conn.execute(
                    jobs_table.insert().values(
                        id=job_id, kind=kind, run_id=run_id, created=now, **values
                    )
                )

    def jobs(self, kind: str | None = None, run_id: str | None = None) -> list[dict[str, Any]]:
        """Stored jobs, newest first, as {id, kind, run_id, status, created, updated, detail}."""
        c = jobs_table.c
        query = sa.select(jobs_table).order_by(c.created.desc())
        if kind is not None:
            query = query.where(c.kind == kind)
        if run_id is not None:
            query = query.where(c.run_id == run_id)
        with self.engine.connect() as conn:
            return [self._job(r) for r in conn.execute(query).all()]

    def job(self, job_id: str) -> dict[str, Any]:
        with self.engine.connect() as conn:
            row = conn.execute(sa.select(jobs_table).where(jobs_table.c.id == job_id)).first()
        if row is None:
            raise NotFound(f"no job {job_id!r}")
        return self._job(row)

    @staticmethod
    def _job(row: sa.Row[Any]) -> dict[str, Any]:
        job = dict(row._mapping)
        job["detail"] = json.loads(job.pop("detail_json"))
        return job

    # --- the rig's physical state ---------------------------------------------------------
    def installed_mount(self, rig: str) -> int:
        """The mount the IMU was last left on, on this rig (0 when never recorded)."""
        query = sa.select(rig_state_table.c.installed_mount).where(rig_state_table.c.rig == rig)
        with self.engine.connect() as conn:
            mount = conn.execute(query).scalar()
        return int(mount) if mount is not None else 0

    def set_installed_mount(self, rig: str, mount: int) -> None:
        values = {"installed_mount": mount, "updated": time.time()}
        with self._write_lock, self._writer.begin() as conn:
            done = conn.execute(
                rig_state_table.update().where(rig_state_table.c.rig == rig).values(**values)
            )
            if done.rowcount == 0:
                conn.execute(rig_state_table.insert().values(rig=rig, **values))
