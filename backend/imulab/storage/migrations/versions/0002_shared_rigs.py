"""Several rigs on one database: each run and job carries its rig and the server instance
that owns it; a run keeps the rig config it was recorded with; the servers' leases; the
installed mount per rig; documents of jobs that are not sweeps; a job's progress.

Revision ID: 0002
Revises: 0001
"""

import json

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"

ID = sa.String(64)
RIG = sa.String(200)


def upgrade() -> None:
    with op.batch_alter_table("runs") as runs:
        runs.add_column(sa.Column("owner", ID))
        runs.add_column(sa.Column("rig", RIG))
        runs.add_column(sa.Column("device_id", sa.String(200)))
        runs.add_column(sa.Column("rig_config_json", sa.Text))
    with op.batch_alter_table("jobs") as jobs:
        jobs.add_column(sa.Column("owner", ID))
        jobs.add_column(sa.Column("rig", RIG))
        jobs.add_column(sa.Column("progress_done", sa.Integer, nullable=False, server_default="0"))
        jobs.add_column(sa.Column("progress_total", sa.Integer, nullable=False, server_default="0"))
    op.create_table(
        "job_documents",
        sa.Column("job_id", ID, primary_key=True),
        sa.Column("seq", sa.Integer, primary_key=True),
        sa.Column("kind", sa.String(32), nullable=False),
        sa.Column("time", sa.Float, nullable=False),
        sa.Column("body_json", sa.Text, nullable=False),
    )
    op.create_table(
        "instances",
        sa.Column("id", ID, primary_key=True),
        sa.Column("rig", RIG, nullable=False),
        sa.Column("host", sa.String(200), nullable=False),
        sa.Column("pid", sa.Integer, nullable=False),
        sa.Column("started", sa.Float, nullable=False),
        sa.Column("heartbeat", sa.Float, nullable=False),
    )
    if "rig_state" not in sa.inspect(op.get_bind()).get_table_names():
        op.create_table(
            "rig_state",
            sa.Column("rig", RIG, primary_key=True),
            sa.Column("installed_mount", sa.Integer, nullable=False),
            sa.Column("updated", sa.Float, nullable=False),
        )
    # the runs recorded before: their IMU's name, from the back-end's description
    bind = op.get_bind()
    runs_table = sa.table("runs", sa.column("id"), sa.column("rig_json"), sa.column("device_id"))
    for run_id, rig_json in bind.execute(sa.select(runs_table.c.id, runs_table.c.rig_json)):
        device = json.loads(rig_json).get("device_id")
        if device is not None:
            bind.execute(
                runs_table.update().where(runs_table.c.id == run_id).values(device_id=str(device))
            )
    # a job's progress, from the detail it was stored with
    jobs_table = sa.table(
        "jobs",
        sa.column("id"),
        sa.column("kind"),
        sa.column("detail_json"),
        sa.column("progress_done"),
        sa.column("progress_total"),
    )
    rows = bind.execute(sa.select(jobs_table.c.id, jobs_table.c.kind, jobs_table.c.detail_json))
    for job_id, kind, detail_json in rows.all():
        detail = json.loads(detail_json)
        done, total = {
            "sweep": (detail.get("poses_done", 0), detail.get("poses_total", 0)),
            "train": (detail.get("epoch", 0), detail.get("max_epochs", 0)),
        }.get(kind, (1 if detail.get("calibration_id") else 0, 1))
        bind.execute(
            jobs_table.update()
            .where(jobs_table.c.id == job_id)
            .values(progress_done=int(done), progress_total=int(total))
        )
