"""Which server owns which runs and jobs, when several share one database.

Each server instance registers itself (its rig's name, host and process) and renews a lease
while it runs. A run or job belongs to the instance that started it. When a server starts
it marks interrupted only what its own rig's earlier, dead instances left running (and rows
from before owners existed), never another rig's live run. An instance is dead when it said
goodbye, when its process is gone (same host), or when its lease ran out (another host).
Two live servers claiming one rig's name are refused: the second is told who holds it.
"""

from __future__ import annotations

import os
import socket
import threading
import time
import uuid
from dataclasses import dataclass, field

import sqlalchemy as sa
from sqlalchemy.engine import Connection, Engine

from imulab.storage.engine import StorageError
from imulab.storage.schema import instances_table

HEARTBEAT_S = 5.0
LEASE_S = 30.0  # an instance on another host silent this long is taken for dead


@dataclass(frozen=True)
class Owner:
    """This server instance: the rig it drives, and who it is."""

    rig: str
    id: str = field(default_factory=lambda: f"srv-{uuid.uuid4().hex[:12]}")
    host: str = field(default_factory=socket.gethostname)
    pid: int = field(default_factory=os.getpid)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's process: alive
    return True


def is_alive(host: str, pid: int, heartbeat: float, now: float) -> bool:
    if host == socket.gethostname():
        return _pid_alive(pid) and now - heartbeat < LEASE_S * 4
    return now - heartbeat < LEASE_S


def live_instances(conn: Connection) -> dict[str, tuple[str, str, int]]:
    """{instance id: (rig, host, pid)} of the instances alive now."""
    now = time.time()
    rows = conn.execute(sa.select(instances_table)).all()
    return {r.id: (r.rig, r.host, r.pid) for r in rows if is_alive(r.host, r.pid, r.heartbeat, now)}


def dead_instances_of(conn: Connection, rig: str) -> list[str]:
    """Instances of `rig` that are no longer alive (their runs and jobs are stale)."""
    now = time.time()
    rows = conn.execute(sa.select(instances_table).where(instances_table.c.rig == rig)).all()
    return [r.id for r in rows if not is_alive(r.host, r.pid, r.heartbeat, now)]


class Lease:
    """The instance's row in `instances`, renewed by a thread until closed."""

    def __init__(self, engine: Engine, owner: Owner) -> None:
        self.engine, self.owner = engine, owner
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._renew, name="storage-lease", daemon=True)

    def register(self, conn: Connection, holder: tuple[str, str, int] | None) -> None:
        """Insert this instance; `holder` is a live instance of the same rig, refused."""
        if holder is not None:
            rig, host, pid = holder
            raise StorageError(
                f"rig {rig!r} is already served by another imulab server (process {pid} on "
                f"{host}) on this database: stop it, or give this one another --rig-name"
            )
        now = time.time()
        conn.execute(
            instances_table.insert().values(
                id=self.owner.id,
                rig=self.owner.rig,
                host=self.owner.host,
                pid=self.owner.pid,
                started=now,
                heartbeat=now,
            )
        )

    def start(self) -> None:
        self._thread.start()

    def _renew(self) -> None:
        while not self._stop.wait(HEARTBEAT_S):
            try:
                with self.engine.begin() as conn:
                    conn.execute(
                        instances_table.update()
                        .where(instances_table.c.id == self.owner.id)
                        .values(heartbeat=time.time())
                    )
            except sa.exc.DBAPIError:
                pass  # the database is away for a moment: the next beat tries again

    def close(self) -> None:
        """Stop renewing and say goodbye (the next server of this rig need not wait)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(HEARTBEAT_S + 1)
        try:
            with self.engine.begin() as conn:
                conn.execute(instances_table.delete().where(instances_table.c.id == self.owner.id))
        except sa.exc.DBAPIError:
            pass
