"""A stored run's noise analysis as a job (issue 25.2): queued behind one worker, a third
refused, a cancel taking effect before the next step, a finished run's report kept.

The storage's sample load is held on an event, so every state is reached by the test's own
hand, never by timing."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from imulab.data.documents import PoseDone, RunStart, RunStop
from imulab.data.states import ExitStatus
from imulab.data.sweep_csv import SweepData
from imulab.jobs import BusyError, JobCancelled, JobRegistry, JobStatus
from imulab.server.noise_jobs import NoiseAnalyst
from imulab.storage import Storage
from tests.conftest import HUNG_S


def store_hold(storage: Storage, run_id: str, seconds: float = 120.0) -> None:
    """A still capture at 100 Hz stored as a finished run."""
    n = int(seconds * 100)
    rng = np.random.default_rng(1)
    acc = np.array([0.0, 0.0, 1.0]) + 3e-3 * rng.standard_normal((n, 3))
    data = SweepData.without_rig(
        np.arange(n) / 100.0,
        np.zeros(n, dtype=np.int64),
        acc,
        0.05 * rng.standard_normal((n, 3)),
        "hold",
    )
    nan = (float("nan"), float("nan"))
    storage(RunStart(run_id, {"name": "static"}, {"kind": "sim"}, 1))
    storage(PoseDone(run_id, 0, 0, nan, nan, 1, 1, data.rows()))
    storage(RunStop(run_id, ExitStatus.SUCCESS, "", 1))


@pytest.fixture
def analyst(tmp_path: Path) -> Iterator[tuple[NoiseAnalyst, JobRegistry, Storage]]:
    storage = Storage(tmp_path / "db.sqlite")
    jobs = JobRegistry(storage, lambda _: None)
    analyst = NoiseAnalyst(storage, jobs)
    yield analyst, jobs, storage
    analyst.close()
    storage.close()


def test_noise_jobs_queue_refuse_a_third_and_cancel_before_the_next_step(
    analyst: tuple[NoiseAnalyst, JobRegistry, Storage], monkeypatch: pytest.MonkeyPatch
) -> None:
    a, jobs, storage = analyst
    store_hold(storage, "hold")
    started, release = threading.Event(), threading.Event()
    real = storage.sweep_data

    def held(run_id: str) -> Any:
        if not started.is_set():
            started.set()
            if not release.wait(HUNG_S):
                raise AssertionError("the test never released the load")
        return real(run_id)

    monkeypatch.setattr(storage, "sweep_data", held)
    try:
        first, first_done = a.submit("hold")
        assert started.wait(HUNG_S)
        assert jobs.view(first.id).detail["phase"] == "loading the samples"
        second, second_done = a.submit("hold")
        assert jobs.view(second.id).status == JobStatus.QUEUED
        with pytest.raises(BusyError, match="already queued or running"):
            a.submit("hold")
        jobs.cancel(first.id)
    finally:
        release.set()  # a failed assertion above must not leave the worker held
    with pytest.raises(JobCancelled):
        first_done.result(HUNG_S)
    assert jobs.view(first.id).status == JobStatus.CANCELLED
    report = second_done.result(HUNG_S)
    done = jobs.view(second.id)
    assert done.status == JobStatus.COMPLETED and done.detail["report"]["samples"] == 12000
    assert report.samples == 12000 and a.kept("hold") is report  # kept: answered at once
