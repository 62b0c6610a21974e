"""A ROS bag uploaded to the server, imported as a job: the route has streamed the request
body to a file in a folder of its own (`Upload`); one worker thread reads the bag
(`interop.rosbag.stream_rosbag`, in bounded memory), stores the capture as a new run a piece
at a time, and deletes the folder. Progress counts hundredths: the read up to READ_SHARE, the
store after it; DELETE /api/jobs/{id} cancels at the next report.

Nothing stored is lost and no half run is left: the run is written only once the whole bag
has been read and checked, and a store that fails or is cancelled deletes what it wrote.
"""

from __future__ import annotations

import shutil
import tempfile
import zipfile
from collections.abc import Iterable, Iterator
from concurrent.futures import Future
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import Field

from imulab.data.documents import PoseDone, RunStart, RunStop
from imulab.data.states import ExitStatus
from imulab.data.sweep_csv import Row, SweepData
from imulab.interop.rosbag import StreamedBag, stream_rosbag
from imulab.jobs import BusyError, JobDetail, JobRegistry, JobStatus, JobWorker, Progress, WorkerJob
from imulab.storage import Storage, new_id

MAX_PENDING = 2  # bag imports queued or running at once (each holds its upload on disk)
PROGRESS_STEPS = 100
READ_SHARE = 80  # the hundredths of the progress that reading the bag takes
ROWS_PER_DOCUMENT = 20_000  # a long still interval is stored in pieces of this many rows
ROS1_MAGIC = b"#ROSBAG V2.0"
ZIP_MAGIC = b"PK\x03\x04"
MAGIC_BYTES = max(len(ROS1_MAGIC), len(ZIP_MAGIC))


class NotABag(ValueError):
    """An upload that is no ROS bag, or a zip that holds none (the route's 422)."""


class ImportDetail(JobDetail):
    """A bag import job's own fields: its request, its phase, then its run or its error."""

    id: str
    kind: str = "import"
    status: JobStatus
    progress: Progress
    filename: str
    bytes: int
    phase: str = ""
    run_id: str | None = None
    notes: list[str] = Field(default_factory=list)
    error: str | None = None


@dataclass
class Upload:
    """An upload received into its own folder: `body` is the request body as sent."""

    id: str
    folder: Path
    filename: str
    topics: tuple[str | None, str | None, str | None]  # imu, mag, temp (None: the only one)
    size: int = 0

    @property
    def body(self) -> Path:
        return self.folder / "upload"

    def discard(self) -> None:
        shutil.rmtree(self.folder, ignore_errors=True)


def bag_kind(head: bytes) -> str:
    """ "ros1" or "zip" from the body's first bytes; NotABag otherwise."""
    if head.startswith(ROS1_MAGIC):
        return "ros1"
    if head.startswith(ZIP_MAGIC):
        return "zip"
    raise NotABag(
        "the upload is not a ROS bag: send a ROS 1 .bag, or a ROS 2 bag's folder "
        "(metadata.yaml and its .db3 or .mcap) as a zip"
    )


def zip_members(path: Path, limit: int) -> list[zipfile.ZipInfo]:
    """The files of the ROS 2 bag folder inside a zip (the folder holding its one
    metadata.yaml); NotABag for a damaged zip, or one that unpacks past `limit` bytes."""
    try:
        with zipfile.ZipFile(path) as archive:
            infos = [i for i in archive.infolist() if not i.is_dir()]
    except zipfile.BadZipFile as exc:
        raise NotABag(f"the zip is damaged: {exc}") from None
    metas = [i for i in infos if Path(i.filename).name == "metadata.yaml"]
    if len(metas) != 1:
        raise NotABag(f"the zip holds {len(metas)} metadata.yaml; a ROS 2 bag has one")
    parent = Path(metas[0].filename).parent
    members = [i for i in infos if Path(i.filename).parent == parent]
    unpacked = sum(i.file_size for i in members)
    if unpacked > limit:
        raise NotABag(f"the zip's bag unpacks to {unpacked} bytes, over the {limit}-byte limit")
    return members


def unzip_bag(upload: Upload, limit: int) -> Path:
    """The bag folder unpacked beside the zip, which is then deleted. Members are written by
    their base names only (no path from the archive reaches the disk), copied a block at a
    time."""
    bag = upload.folder / "bag"
    bag.mkdir()
    members = zip_members(upload.body, limit)
    with zipfile.ZipFile(upload.body) as archive:
        for info in members:
            with archive.open(info) as src, (bag / Path(info.filename).name).open("wb") as dst:
                shutil.copyfileobj(src, dst, 1 << 20)
    upload.body.unlink()
    return bag


def pieces(chunks: Iterable[SweepData]) -> Iterator[tuple[list[Row], int]]:
    """(rows, last pose in them) ending at each still interval's end, or every
    ROWS_PER_DOCUMENT rows, from the sweep a chunk at a time."""
    pending: list[Row] = []
    last, previous = -1, -1
    for data in chunks:
        for row, pose in zip(data.rows(), data.pose.tolist(), strict=True):
            if pending and previous >= 0 and pose != previous:
                yield pending, last
                pending = []
            pending.append(row)
            last, previous = max(last, pose), pose
            if len(pending) >= ROWS_PER_DOCUMENT:
                yield pending, last
                pending = []
    if pending:
        yield pending, last


class ImportJob(WorkerJob):
    kind = "import"

    def __init__(self, upload: Upload) -> None:
        super().__init__(upload.id, None)
        self.upload = upload
        self.notes: list[str] = []

    def description(self) -> str:
        return f"the import of {self.upload.filename}"

    def detail(self) -> ImportDetail:
        return ImportDetail(
            id=self.id,
            status=self.state,
            progress=self.progress,
            filename=self.upload.filename,
            bytes=self.upload.size,
            phase=self.phase,
            run_id=self.run_id,
            notes=self.notes,
            error=self.error,
        )

    def report(self, done: int, phase: str) -> None:
        """Progress (hundredths), and where a cancel takes effect."""
        self.checkpoint(done, phase)

    def read_progress(self, read: int, total: int) -> None:
        self.report(READ_SHARE * read // max(total, 1), f"reading the bag ({read}/{total})")

    def released(self) -> None:
        self.upload.discard()


class BagImporter:
    """Runs bag imports on one worker thread; their uploads live in `root` (default: the
    system's temporary folder) until they end."""

    def __init__(
        self,
        storage: Storage,
        jobs: JobRegistry,
        rig_config: dict[str, Any],
        limit: int,
        root: Path | None = None,
    ) -> None:
        self.storage, self.rig_config = storage, rig_config
        self.limit, self.root = limit, root
        self.worker: JobWorker[ImportJob] = JobWorker(jobs, "import", "bag imports", 1, MAX_PENDING)

    def room(self) -> None:
        """BusyError (409) while MAX_PENDING imports are queued or running."""
        self.worker.room()

    def receive(self, filename: str, topics: tuple[str | None, str | None, str | None]) -> Upload:
        """A fresh folder for an upload's body (the caller writes it, then submits)."""
        job_id = new_id("import")
        folder = Path(tempfile.mkdtemp(prefix=f"imulab-{job_id}-", dir=self.root))
        return Upload(job_id, folder, filename, topics)

    def submit(self, upload: Upload) -> tuple[ImportJob, Future[str]]:
        """Queue the import of a received upload; the future gives the new run's id."""
        try:
            return self.worker.submit(lambda: ImportJob(upload), self._run)
        except BusyError:
            upload.discard()
            raise

    def _run(self, job: ImportJob) -> str:
        upload = job.upload
        zipped = self._kind(upload) == "zip"
        job.report(0, "unpacking the zip" if zipped else "reading the bag")
        self.worker.jobs.save(job)
        bag = (
            unzip_bag(upload, self.limit)
            if zipped
            else upload.body.rename(upload.folder / "upload.bag")  # rosbags goes by suffix
        )
        with stream_rosbag(bag, *upload.topics, progress=job.read_progress) as streamed:
            job.notes = streamed.notes
            job.run_id = self._store(job, streamed)
        return job.run_id

    @staticmethod
    def _kind(upload: Upload) -> str:
        with upload.body.open("rb") as f:
            return bag_kind(f.read(MAGIC_BYTES))

    def _store(self, job: ImportJob, streamed: StreamedBag) -> str:
        """The capture as a stored run: a start, its rows in pieces (one per still
        interval, cut at ROWS_PER_DOCUMENT), a stop; deleted again if it does not end."""
        upload, run_id = job.upload, new_id("bag")
        plan = {"name": "rosbag import", "source": upload.filename, "notes": streamed.notes}
        rig = {"kind": "rosbag", "topics": {"imu": streamed.topics.imu, "mag": streamed.topics.mag}}
        job.report(READ_SHARE, "storing the run")
        poses, stored, done = streamed.poses, 0, 0
        self.storage(RunStart(run_id, plan, rig, poses, rig_config=self.rig_config))
        try:
            for rows, pose in pieces(streamed.chunks()):
                done = max(done, pose + 1)
                nan = (float("nan"), float("nan"))
                self.storage(PoseDone(run_id, pose, 0, nan, nan, done, poses, rows))
                stored += len(rows)
                share = (PROGRESS_STEPS - READ_SHARE) * stored // max(streamed.rows, 1)
                job.report(READ_SHARE + share, f"storing the run ({stored}/{streamed.rows} rows)")
            self.storage(
                RunStop(run_id, ExitStatus.SUCCESS, f"imported from {upload.filename}", done)
            )
        except BaseException:
            self.storage.delete_run(run_id)
            raise
        return run_id

    def close(self) -> None:
        """Cancel what waits and what runs, and wait for the worker to stop."""
        self.worker.close()
