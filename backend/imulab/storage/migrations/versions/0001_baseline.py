"""The first schema: runs, their documents and samples, calibrations, jobs (as imulab made
its tables before migrations; such a database is stamped at this revision).

Revision ID: 0001
Revises:
"""

import sqlalchemy as sa
from alembic import op

revision = "0001"
down_revision = None

ID = sa.String(64)
SAMPLE_KEY = sa.BigInteger().with_variant(sa.Integer(), "sqlite")
SAMPLE_COLUMNS = (
    "t", "mount", "pose", "q1_cmd", "q2_cmd", "q1", "q2",
    "ax", "ay", "az", "gx", "gy", "gz", "mx", "my", "mz", "temp",
)  # fmt: skip


def upgrade() -> None:
    op.create_table(
        "runs",
        sa.Column("id", ID, primary_key=True),
        sa.Column("created", sa.Float, nullable=False),
        sa.Column("status", sa.String(32), nullable=False),
        sa.Column("reason", sa.Text, nullable=False),
        sa.Column("rig_json", sa.Text, nullable=False),
        sa.Column("plan_json", sa.Text, nullable=False),
        sa.Column("truth_json", sa.Text),
        sa.Column("poses_total", sa.Integer, nullable=False),
        sa.Column("poses_done", sa.Integer, nullable=False),
    )
    op.create_table(
        "documents",
        sa.Column("run_id", ID, sa.ForeignKey("runs.id"), primary_key=True),
        sa.Column("seq", sa.Integer, primary_key=True),
        sa.Column("kind", sa.String(32), nullable=False),
        sa.Column("time", sa.Float, nullable=False),
        sa.Column("body_json", sa.Text, nullable=False),
    )
    op.create_table(
        "samples",
        sa.Column("key", SAMPLE_KEY, primary_key=True, autoincrement=True),
        sa.Column("run_id", ID, sa.ForeignKey("runs.id"), nullable=False),
        *(
            sa.Column(name, sa.Integer if name in ("mount", "pose") else sa.Float)
            for name in SAMPLE_COLUMNS
        ),
    )
    op.create_index("ix_samples_run_id", "samples", ["run_id"])
    op.create_table(
        "calibrations",
        sa.Column("id", ID, primary_key=True),
        sa.Column("run_id", ID, sa.ForeignKey("runs.id"), nullable=False),
        sa.Column("method", sa.String(32), nullable=False),
        sa.Column("created", sa.Float, nullable=False),
        sa.Column("json", sa.Text, nullable=False),
    )
    op.create_table(
        "jobs",
        sa.Column("id", ID, primary_key=True),
        sa.Column("kind", sa.String(16), nullable=False),
        sa.Column("run_id", ID),
        sa.Column("status", sa.String(16), nullable=False),
        sa.Column("created", sa.Float, nullable=False),
        sa.Column("updated", sa.Float, nullable=False),
        sa.Column("detail_json", sa.Text, nullable=False),
    )
