"""The database's tables as the latest migration leaves them (migrations/versions/ builds
them step by step; this is what the code reads and writes)."""

from __future__ import annotations

import sqlalchemy as sa

from imulab.data.sweep_csv import COLUMNS

metadata = sa.MetaData()
ID = sa.String(64)
RIG = sa.String(200)  # a rig's name: several servers, one rig each, share a database
# Samples keep their recording order by an autoincrementing key (SQLite's rowid alias).
SAMPLE_KEY = sa.BigInteger().with_variant(sa.Integer(), "sqlite")

runs_table = sa.Table(
    "runs",
    metadata,
    sa.Column("id", ID, primary_key=True),
    sa.Column("created", sa.Float, nullable=False),
    sa.Column("status", sa.String(32), nullable=False),
    sa.Column("reason", sa.Text, nullable=False, default=""),
    sa.Column("rig_json", sa.Text, nullable=False),  # the back-end's description
    sa.Column("plan_json", sa.Text, nullable=False),
    sa.Column("truth_json", sa.Text),
    sa.Column("poses_total", sa.Integer, nullable=False),
    sa.Column("poses_done", sa.Integer, nullable=False, default=0),
    sa.Column("owner", ID),  # the server instance recording it (None: before 0002, a script)
    sa.Column("rig", RIG),  # the rig's name
    sa.Column("device_id", sa.String(200)),  # the IMU's name
    sa.Column("rig_config_json", sa.Text),  # the rig config it was recorded with
    sa.Column("mountings_json", sa.Text),  # {mount: the IMU's mounting's name} (0004)
)
documents_table = sa.Table(
    "documents",
    metadata,
    sa.Column("run_id", ID, sa.ForeignKey("runs.id"), primary_key=True),
    sa.Column("seq", sa.Integer, primary_key=True),
    sa.Column("kind", sa.String(32), nullable=False),
    sa.Column("time", sa.Float, nullable=False),
    sa.Column("body_json", sa.Text, nullable=False),
)
samples_table = sa.Table(
    "samples",
    metadata,
    sa.Column("key", SAMPLE_KEY, primary_key=True, autoincrement=True),
    sa.Column("run_id", ID, sa.ForeignKey("runs.id"), nullable=False, index=True),
    *(sa.Column(name, sa.Integer if name in ("mount", "pose") else sa.Float) for name in COLUMNS),
)
calibrations_table = sa.Table(
    "calibrations",
    metadata,
    sa.Column("id", ID, primary_key=True),
    sa.Column("run_id", ID, sa.ForeignKey("runs.id"), nullable=False),
    sa.Column("method", sa.String(32), nullable=False),
    sa.Column("created", sa.Float, nullable=False),
    sa.Column("json", sa.Text, nullable=False),
)
jobs_table = sa.Table(
    "jobs",
    metadata,
    sa.Column("id", ID, primary_key=True),
    sa.Column("kind", sa.String(16), nullable=False),  # sweep, fit, train
    sa.Column("run_id", ID),
    sa.Column("status", sa.String(16), nullable=False),
    sa.Column("created", sa.Float, nullable=False),
    sa.Column("updated", sa.Float, nullable=False),
    sa.Column("detail_json", sa.Text, nullable=False),
    sa.Column("owner", ID),
    sa.Column("rig", RIG),
    sa.Column("progress_done", sa.Integer, nullable=False, default=0),
    sa.Column("progress_total", sa.Integer, nullable=False, default=0),
)
job_documents_table = sa.Table(
    "job_documents",  # what a job that is not a sweep emitted (a sweep's are its run's)
    metadata,
    sa.Column("job_id", ID, primary_key=True),
    sa.Column("seq", sa.Integer, primary_key=True),
    sa.Column("kind", sa.String(32), nullable=False),
    sa.Column("time", sa.Float, nullable=False),
    sa.Column("body_json", sa.Text, nullable=False),
)
instances_table = sa.Table(
    "instances",  # the servers using the database now, each owning its rig's runs and jobs
    metadata,
    sa.Column("id", ID, primary_key=True),
    sa.Column("rig", RIG, nullable=False),
    sa.Column("host", sa.String(200), nullable=False),
    sa.Column("pid", sa.Integer, nullable=False),
    sa.Column("started", sa.Float, nullable=False),
    sa.Column("heartbeat", sa.Float, nullable=False),
)
rig_calibrations_table = sa.Table(
    "rig_calibrations",  # a rig's own calibration (geometry, magnets), with its history
    metadata,
    sa.Column("id", ID, primary_key=True),
    sa.Column("rig", RIG, nullable=False, index=True),
    sa.Column("run_id", ID, sa.ForeignKey("runs.id"), nullable=False),
    sa.Column("calibration_id", ID),  # the IMU calibration fitted with it
    sa.Column("created", sa.Float, nullable=False),
    sa.Column("json", sa.Text, nullable=False),
)
rig_state_table = sa.Table(
    "rig_state",  # a physical rig's state that outlives a server: the installed mount
    metadata,
    sa.Column("rig", RIG, primary_key=True),
    sa.Column("installed_mount", sa.Integer, nullable=False),
    sa.Column("updated", sa.Float, nullable=False),
    # how many times the IMU was mounted on this rig: the present mounting's number (0004)
    sa.Column("mountings", sa.Integer, nullable=False, server_default="1"),
)
