"""The schema is managed by migrations (Alembic, migrations/versions/): a new database is
built by them, an older one upgraded in place, with its rows.

A database made before migrations existed (its tables made directly, no `alembic_version`)
is recognised as the first revision's schema and upgraded from there. Servers sharing a
database may start together: on PostgreSQL an advisory lock lets one migrate at a time; on
SQLite the write transaction does.
"""

from __future__ import annotations

from pathlib import Path

import sqlalchemy as sa
from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy.engine import Engine

MIGRATIONS = Path(__file__).parent / "migrations"
BASELINE = "0001"
LOCK_KEY = 0x696D756C  # "imul": the advisory lock migrations hold on PostgreSQL


def alembic_config() -> Config:
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS))
    return config


def head() -> str:
    """The newest revision."""
    revision = ScriptDirectory.from_config(alembic_config()).get_current_head()
    assert revision is not None
    return revision


def current(engine: Engine) -> str | None:
    with engine.connect() as conn:
        return MigrationContext.configure(conn).get_current_revision()


def upgrade(engine: Engine) -> None:
    """Bring the database to the newest revision (nothing to do when it is there)."""
    config = alembic_config()
    with engine.execution_options(immediate=True).begin() as conn:
        if conn.dialect.name == "postgresql":
            conn.execute(sa.text("SELECT pg_advisory_xact_lock(:key)"), {"key": LOCK_KEY})
        config.attributes["connection"] = conn
        tables = set(sa.inspect(conn).get_table_names())
        if "runs" in tables and "alembic_version" not in tables:
            command.stamp(config, BASELINE)  # made before migrations: the first schema
        command.upgrade(config, "head")
