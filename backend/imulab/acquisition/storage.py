"""SQLite storage of runs, their documents and samples, and the calibrations fitted from them.

A subscriber to the document stream: each `pose` document is committed in its own
transaction as it arrives, so a crash loses at most the pose in progress. WAL journaling
lets the server read while a sweep writes.
"""

from __future__ import annotations

import json
import sqlite3
import threading
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from imulab.acquisition.documents import Document, PoseDone, RunStart, RunStop, summary
from imulab.acquisition.sweep_csv import COLUMNS, Row

SCHEMA = """
CREATE TABLE IF NOT EXISTS runs (
    id TEXT PRIMARY KEY,
    created REAL NOT NULL,
    status TEXT NOT NULL,
    reason TEXT NOT NULL DEFAULT '',
    rig_json TEXT NOT NULL,
    plan_json TEXT NOT NULL,
    truth_json TEXT,
    poses_total INTEGER NOT NULL,
    poses_done INTEGER NOT NULL DEFAULT 0
);
CREATE TABLE IF NOT EXISTS documents (
    run_id TEXT NOT NULL REFERENCES runs(id),
    seq INTEGER NOT NULL,
    kind TEXT NOT NULL,
    time REAL NOT NULL,
    body_json TEXT NOT NULL,
    PRIMARY KEY (run_id, seq)
);
CREATE TABLE IF NOT EXISTS samples (
    run_id TEXT NOT NULL REFERENCES runs(id),
    t REAL, mount INTEGER, pose INTEGER, q1_cmd REAL, q2_cmd REAL, q1 REAL, q2 REAL,
    ax REAL, ay REAL, az REAL, gx REAL, gy REAL, gz REAL, mx REAL, my REAL, mz REAL, temp REAL
);
CREATE INDEX IF NOT EXISTS samples_by_run ON samples(run_id);
CREATE TABLE IF NOT EXISTS calibrations (
    id TEXT PRIMARY KEY,
    run_id TEXT NOT NULL REFERENCES runs(id),
    method TEXT NOT NULL,
    created REAL NOT NULL,
    json TEXT NOT NULL
);
"""

_INSERT_SAMPLE = (
    f"INSERT INTO samples (run_id, {', '.join(COLUMNS)}) "
    f"VALUES ({', '.join('?' * (len(COLUMNS) + 1))})"
)


class NotFound(KeyError):
    """No run or calibration with that id."""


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


class Storage:
    """One SQLite file; safe to share between threads (one connection behind a lock)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
        self._lock = threading.RLock()
        self._seq: dict[str, int] = {}
        with self._lock:
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=NORMAL")
            self._db.execute("PRAGMA foreign_keys=ON")
            self._db.executescript(SCHEMA)
            # Runs that were still going when the last process died.
            self._db.execute(
                "UPDATE runs SET status='interrupted', reason='the server stopped during the run'"
                " WHERE status IN ('running', 'paused')"
            )

    def close(self) -> None:
        with self._lock:
            self._db.close()

    # --- writing: the document subscriber ---------------------------------------------------
    def __call__(self, doc: Document) -> None:
        """Store one document (and a pose's rows) in a single transaction."""
        with self._lock:
            self._db.execute("BEGIN IMMEDIATE")
            try:
                if isinstance(doc, RunStart):
                    self._db.execute(
                        "INSERT INTO runs (id, created, status, rig_json, plan_json, truth_json,"
                        " poses_total) VALUES (?, ?, 'running', ?, ?, ?, ?)",
                        (
                            doc.run_id,
                            doc.time,
                            json.dumps(doc.rig),
                            json.dumps(doc.plan),
                            json.dumps(doc.truth) if doc.truth is not None else None,
                            doc.poses_total,
                        ),
                    )
                    self._seq[doc.run_id] = 0
                elif isinstance(doc, PoseDone):
                    self._db.executemany(_INSERT_SAMPLE, [(doc.run_id, *r) for r in doc.rows])
                    self._db.execute(
                        "UPDATE runs SET poses_done=? WHERE id=?", (doc.poses_done, doc.run_id)
                    )
                elif isinstance(doc, RunStop):
                    status = {"success": "completed", "aborted": "aborted", "failed": "failed"}
                    self._db.execute(
                        "UPDATE runs SET status=?, reason=?, poses_done=? WHERE id=?",
                        (status[doc.exit_status], doc.reason, doc.poses_done, doc.run_id),
                    )
                seq = self._seq.get(doc.run_id, 0) + 1
                self._seq[doc.run_id] = seq
                self._db.execute(
                    "INSERT INTO documents (run_id, seq, kind, time, body_json) VALUES (?,?,?,?,?)",
                    (doc.run_id, seq, doc.kind, doc.time, json.dumps(summary(doc))),
                )
                self._db.execute("COMMIT")
            except BaseException:
                self._db.execute("ROLLBACK")
                raise

    # --- reading ------------------------------------------------------------------------
    def _record(self, row: tuple[Any, ...]) -> RunRecord:
        rid, created, status, reason, rig, plan, truth, total, done = row
        return RunRecord(
            rid,
            created,
            status,
            reason,
            json.loads(rig),
            json.loads(plan),
            total,
            done,
            truth is not None,
        )

    _RUN_FIELDS = (
        "id, created, status, reason, rig_json, plan_json, truth_json, poses_total, poses_done"
    )

    def runs(self) -> list[RunRecord]:
        """All runs, newest first."""
        with self._lock:
            rows = self._db.execute(
                f"SELECT {self._RUN_FIELDS} FROM runs ORDER BY created DESC"
            ).fetchall()
        return [self._record(r) for r in rows]

    def run(self, run_id: str) -> RunRecord:
        with self._lock:
            row = self._db.execute(
                f"SELECT {self._RUN_FIELDS} FROM runs WHERE id=?", (run_id,)
            ).fetchone()
        if row is None:
            raise NotFound(f"no run {run_id!r}")
        return self._record(row)

    def truth(self, run_id: str) -> dict[str, Any] | None:
        """The simulator's true parameters for a simulated run, else None."""
        self.run(run_id)
        with self._lock:
            (truth,) = self._db.execute(
                "SELECT truth_json FROM runs WHERE id=?", (run_id,)
            ).fetchone()
        return json.loads(truth) if truth is not None else None

    def documents(self, run_id: str) -> list[dict[str, Any]]:
        self.run(run_id)
        with self._lock:
            rows = self._db.execute(
                "SELECT body_json FROM documents WHERE run_id=? ORDER BY seq", (run_id,)
            ).fetchall()
        return [json.loads(b) for (b,) in rows]

    def rows(self, run_id: str) -> Iterator[Row]:
        """The run's samples in recording order, COLUMNS order."""
        self.run(run_id)
        with self._lock:
            rows = self._db.execute(
                f"SELECT {', '.join(COLUMNS)} FROM samples WHERE run_id=? ORDER BY rowid",
                (run_id,),
            ).fetchall()
        return iter(rows)

    # --- calibrations ---------------------------------------------------------------------
    def add_calibration(self, run_id: str, method: str, calibration_json: str) -> str:
        self.run(run_id)
        cal_id = new_id("cal")
        with self._lock:
            self._db.execute(
                "INSERT INTO calibrations (id, run_id, method, created, json) VALUES (?,?,?,?,?)",
                (cal_id, run_id, method, time.time(), calibration_json),
            )
        return cal_id

    def calibrations(self, run_id: str | None = None) -> list[dict[str, Any]]:
        query = "SELECT id, run_id, method, created FROM calibrations"
        args: tuple[str, ...] = ()
        if run_id is not None:
            query += " WHERE run_id=?"
            args = (run_id,)
        with self._lock:
            rows = self._db.execute(query + " ORDER BY created DESC", args).fetchall()
        return [dict(zip(("id", "run_id", "method", "created"), r, strict=True)) for r in rows]

    def calibration_json(self, cal_id: str) -> str:
        with self._lock:
            row = self._db.execute("SELECT json FROM calibrations WHERE id=?", (cal_id,)).fetchone()
        if row is None:
            raise NotFound(f"no calibration {cal_id!r}")
        return str(row[0])
