"""The database: runs with their documents, samples and rig config, calibrations, jobs, the
servers sharing it and each rig's state. SQLite by default (a file path), any SQLAlchemy URL
otherwise (PostgreSQL); the schema is managed by migrations (Alembic)."""

from imulab.storage.engine import StorageError, database_url, hide_password
from imulab.storage.instances import Owner
from imulab.storage.store import (
    ACTIVE_JOB,
    CalibrationRecord,
    JobRecord,
    NotFound,
    Progress,
    RigCalibrationRecord,
    RunRecord,
    Storage,
    new_id,
    samples_digest,
)

__all__ = [
    "ACTIVE_JOB",
    "CalibrationRecord",
    "JobRecord",
    "NotFound",
    "Owner",
    "Progress",
    "RigCalibrationRecord",
    "RunRecord",
    "Storage",
    "StorageError",
    "database_url",
    "hide_password",
    "new_id",
    "samples_digest",
]
