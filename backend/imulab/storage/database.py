"""The database's connection, shared by the table families (`runs`, `calibrations`, `jobs`,
`rig_state`): the engine, one writer at a time, the server instance's lease, and the repair at
start of what a dead instance left running. SQLite by default, any SQLAlchemy URL otherwise."""

from __future__ import annotations

import json
import threading
import time
import uuid
from pathlib import Path

import sqlalchemy as sa
from sqlalchemy.engine import Connection

from imulab.data.states import ExitStatus, JobStatus, RunStatus, SweepState
from imulab.storage import migrate
from imulab.storage.engine import StorageError, database_url, hide_password, make_engine, reason
from imulab.storage.instances import Lease, Owner, dead_instances_of, live_instances
from imulab.storage.schema import instances_table, jobs_table, runs_table

ACTIVE_JOB = tuple(s for s in JobStatus if s.active)
ACTIVE_RUN = tuple(s for s in RunStatus if s.active)


class NotFound(KeyError):
    """No run, calibration or job with that id."""


def new_id(prefix: str) -> str:
    """A sortable, readable id: prefix-YYYYmmdd-HHMMSS-xxxx."""
    return f"{prefix}-{time.strftime('%Y%m%d-%H%M%S')}-{uuid.uuid4().hex[:6]}"


class Database:
    """One database; safe to share between threads (the engine pools connections).

    With an `owner` (a server instance) it registers it, marks interrupted what the same rig's
    dead instances left running, renews its lease and stamps what it records."""

    def __init__(self, where: str | Path, owner: Owner | None = None) -> None:
        self.url = database_url(where)
        self.engine = make_engine(self.url)
        self.owner = owner
        self._writer = self.engine.execution_options(immediate=True)
        # One writer at a time keeps each run's document numbering simple and gap-free.
        self._write_lock = threading.RLock()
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
            .values(status=RunStatus.INTERRUPTED.value, reason="the server stopped during the run")
        )
        jobs_mine = orphaned(jobs_table)
        for job_id, detail in conn.execute(
            sa.select(jobs_table.c.id, jobs_table.c.detail_json).where(
                jobs_table.c.status.in_(ACTIVE_JOB), jobs_mine
            )
        ).all():
            body = {**json.loads(detail), "reason": "the server stopped during the job"}
            failed = {
                "status": JobStatus.FAILED,
                "state": SweepState.FAILED,
                "exit_status": ExitStatus.FAILED,
            }
            body.update({k: v.value for k, v in failed.items() if k in body})
            conn.execute(
                jobs_table.update()
                .where(jobs_table.c.id == job_id)
                .values(
                    status=JobStatus.FAILED.value, updated=time.time(), detail_json=json.dumps(body)
                )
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

    def _require_run(self, run_id: str) -> None:
        """NotFound unless the run exists."""
        query = sa.select(runs_table.c.id).where(runs_table.c.id == run_id)
        with self.engine.connect() as conn:
            if conn.execute(query).first() is None:
                raise NotFound(f"no run {run_id!r}")
