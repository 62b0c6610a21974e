"""The jobs (sweeps, fits, trainings, plan optimizations): status, progress and detail, and the
documents a job emitted (a sweep's are its run's)."""

from __future__ import annotations

import json
import time
from typing import Any

import sqlalchemy as sa
from pydantic import BaseModel, ConfigDict, Field

from imulab.data.states import JobStatus
from imulab.storage.database import ACTIVE_JOB, Database, NotFound
from imulab.storage.schema import documents_table, job_documents_table, jobs_table


class Progress(BaseModel):
    """How far a job is: `done` of `total` steps (poses, epochs, hundredths: the kind's)."""

    model_config = ConfigDict(json_schema_serialization_defaults_required=True)

    done: int = 0
    total: int = 0


class JobRecord(BaseModel):
    """A stored job, of any server on the database. `created` and `updated` are Unix
    seconds; `detail` is the kind's own detail as the job last saved it (JSON)."""

    model_config = ConfigDict(json_schema_serialization_defaults_required=True)

    id: str
    kind: str
    run_id: str | None = Field(description="its run (a sweep's is its own id)")
    status: JobStatus
    created: float
    updated: float
    progress: Progress
    detail: dict[str, Any]
    rig: str | None = Field(None, description="the rig whose server runs it")
    owner: str | None = Field(None, description="the server instance that runs it")
    stale: bool = Field(False, description="still active in storage, its server gone")


class JobTables(Database):
    """Jobs and their documents; any server on the database sees them (`stale` where the
    server that ran one is gone)."""

    # --- jobs ---------------------------------------------------------------------------
    def save_job(
        self,
        job_id: str,
        kind: str,
        run_id: str | None,
        status: str,
        detail: dict[str, Any],
        progress: tuple[int, int] = (0, 0),
    ) -> None:
        """Insert or update a job's status, progress (done, total) and detail (and its run,
        for a job whose run is known only once it ends: a bag import's)."""
        if status not in set(JobStatus):
            raise ValueError(f"unknown job status {status!r}")
        now = time.time()
        values = {
            "status": status,
            "updated": now,
            "detail_json": json.dumps(detail),
            "progress_done": progress[0],
            "progress_total": progress[1],
        }
        update = {**values, "run_id": run_id} if run_id is not None else values
        with self._write_lock, self._writer.begin() as conn:
            done = conn.execute(
                jobs_table.update().where(jobs_table.c.id == job_id).values(**update)
            )
            if done.rowcount == 0:
                conn.execute(
                    jobs_table.insert().values(
                        id=job_id,
                        kind=kind,
                        run_id=run_id,
                        created=now,
                        owner=self.owner.id if self.owner else None,
                        rig=self.owner.rig if self.owner else None,
                        **values,
                    )
                )

    def jobs(
        self, kind: str | None = None, run_id: str | None = None, rig: str | None = None
    ) -> list[JobRecord]:
        """Stored jobs, newest first (of one kind, run or rig, where given)."""
        c = jobs_table.c
        query = sa.select(jobs_table).order_by(c.created.desc())
        for column, value in ((c.kind, kind), (c.run_id, run_id), (c.rig, rig)):
            if value is not None:
                query = query.where(column == value)
        live = self._live_owners()
        with self.engine.connect() as conn:
            return [self._job(r, live) for r in conn.execute(query).all()]

    def job(self, job_id: str) -> JobRecord:
        with self.engine.connect() as conn:
            row = conn.execute(sa.select(jobs_table).where(jobs_table.c.id == job_id)).first()
        if row is None:
            raise NotFound(f"no job {job_id!r}")
        return self._job(row, self._live_owners())

    @staticmethod
    def _job(row: sa.Row[Any], live: set[str]) -> JobRecord:
        m = row._mapping
        owner = m["owner"]
        return JobRecord(
            id=m["id"],
            kind=m["kind"],
            run_id=m["run_id"],
            status=JobStatus(m["status"]),
            created=m["created"],
            updated=m["updated"],
            progress=Progress(done=m["progress_done"], total=m["progress_total"]),
            detail=json.loads(m["detail_json"]),
            rig=m["rig"],
            owner=owner,
            stale=m["status"] in ACTIVE_JOB and owner is not None and owner not in live,
        )

    def add_job_documents(self, job_id: str, docs: list[dict[str, Any]]) -> None:
        """Documents a job emitted (a training's epochs, a fit's end), in one transaction; a
        sweep's documents are its run's."""
        if not docs:
            return
        with self._write_lock, self._writer.begin() as conn:
            last = conn.execute(
                sa.select(sa.func.max(job_documents_table.c.seq)).where(
                    job_documents_table.c.job_id == job_id
                )
            ).scalar()
            conn.execute(
                job_documents_table.insert(),
                [
                    {
                        "job_id": job_id,
                        "seq": int(last or 0) + 1 + i,
                        "kind": str(doc.get("kind", "")),
                        "time": float(doc.get("time", time.time())),
                        "body_json": json.dumps(doc),
                    }
                    for i, doc in enumerate(docs)
                ],
            )

    def job_documents(self, job_id: str) -> list[dict[str, Any]]:
        """Everything a job emitted, in order: a sweep's run documents, or its own."""
        self.job(job_id)
        runs = sa.select(documents_table.c.seq, documents_table.c.body_json).where(
            documents_table.c.run_id == job_id
        )
        own = sa.select(job_documents_table.c.seq, job_documents_table.c.body_json).where(
            job_documents_table.c.job_id == job_id
        )
        query = sa.union_all(runs, own).order_by("seq")
        with self.engine.connect() as conn:
            return [json.loads(body) for _, body in conn.execute(query).all()]
