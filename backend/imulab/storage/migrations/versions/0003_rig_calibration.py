"""The rig's own calibration: each sample says whether servo 2 held its torque (the rig's
torque check compares the field with it on and off), and each rig keeps its calibrations
(its geometry and magnets, estimated with the IMU's) with their history.

Revision ID: 0003
Revises: 0002
"""

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"


def upgrade() -> None:
    with op.batch_alter_table("samples") as samples:
        samples.add_column(sa.Column("torque", sa.Float))
    op.create_table(
        "rig_calibrations",
        sa.Column("id", sa.String(64), primary_key=True),
        sa.Column("rig", sa.String(200), nullable=False),
        sa.Column("run_id", sa.String(64), sa.ForeignKey("runs.id"), nullable=False),
        sa.Column("calibration_id", sa.String(64)),  # the IMU calibration fitted with it
        sa.Column("created", sa.Float, nullable=False),
        sa.Column("json", sa.Text, nullable=False),
    )
    op.create_index("ix_rig_calibrations_rig", "rig_calibrations", ["rig"])
