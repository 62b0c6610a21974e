"""Storage of runs, their documents and samples, the calibrations fitted from them, jobs and
each rig's state: one class over the table families, each in its own module.

Several servers, one rig each, may share one database: each run and job carries its rig and
its owner (`instances`). The connection, the lease and the repair at start are `database`'s.
"""

from __future__ import annotations

from imulab.storage.calibrations import CalibrationRecord, CalibrationTables
from imulab.storage.database import ACTIVE_JOB, ACTIVE_RUN, NotFound, new_id
from imulab.storage.jobs import JobRecord, JobTables, Progress
from imulab.storage.rig_state import RigCalibrationRecord, RigStateTables
from imulab.storage.runs import RunRecord, RunTables, samples_digest

__all__ = [
    "ACTIVE_JOB",
    "ACTIVE_RUN",
    "CalibrationRecord",
    "JobRecord",
    "NotFound",
    "Progress",
    "RigCalibrationRecord",
    "RunRecord",
    "Storage",
    "new_id",
    "samples_digest",
]


class Storage(RunTables, CalibrationTables, JobTables, RigStateTables):
    """One database: runs (`runs`), calibrations (`calibrations`), jobs (`jobs`), the rig's
    state (`rig_state`); safe to share between threads (the engine pools connections)."""
