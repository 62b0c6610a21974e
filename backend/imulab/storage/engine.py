"""Opening a database: a SQLite file (WAL journal, immediate write transactions) or any URL
SQLAlchemy knows (PostgreSQL: ``postgresql+psycopg://user@host/db``)."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import sqlalchemy as sa
from sqlalchemy.engine import Connection, Engine

_URL = re.compile(r"^[a-z][a-z0-9+]*://")


class StorageError(RuntimeError):
    """The database cannot be used (nothing listens, wrong password, unwritable file, a
    rig already served); the message says which."""


def hide_password(url: str) -> str:
    """A database URL fit for a log: user@host kept, the password replaced."""
    return re.sub(r"(://[^:/@]+):[^@]*@", r"\1:***@", url)


def database_url(where: str | Path) -> str:
    """A SQLAlchemy URL from a URL or a file path (a path means SQLite)."""
    text = str(where)
    if _URL.match(text):
        return text
    path = Path(text)
    path.parent.mkdir(parents=True, exist_ok=True)
    return f"sqlite:///{path}"


def make_engine(url: str) -> Engine:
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


def reason(exc: sa.exc.DBAPIError) -> str:
    """A driver's error in one line (psycopg's span several)."""
    lines = [ln.strip() for ln in str(exc.orig or exc).splitlines() if ln.strip()]
    return " ".join(lines[:2])
