"""Mountings: which physical mounting of the IMU each run's mounts were recorded on, so
that fits of several runs join the mounts nobody touched in between. Each rig counts the
times its IMU was mounted (every remount, in a sweep or declared by hand, starts a new
mounting); a run keeps its mounts' mounting names.

An existing rig's state starts at its first mounting; runs recorded before keep no names
(their mounts are fitted as mountings of their own unless the operator says otherwise).

Revision ID: 0004
Revises: 0003
"""

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"


def upgrade() -> None:
    with op.batch_alter_table("rig_state") as rig_state:
        rig_state.add_column(sa.Column("mountings", sa.Integer, nullable=False, server_default="1"))
    with op.batch_alter_table("runs") as runs:
        runs.add_column(sa.Column("mountings_json", sa.Text))  # {"mount": "mounting name"}
