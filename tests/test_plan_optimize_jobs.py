"""Plan optimization as a job: the request is answered at once, the work is bounded (one
runs, one waits, a third is refused), a cancel takes effect, and the server closes cleanly.

The optimizer is replaced by one that waits on an event, so every intermediate state is
reached by the test's own hand, never by timing."""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from imulab.calibration.plan_check import plan_duration_s
from imulab.calibration.plan_optimizer import Optimized
from imulab.data.plans import PlanError, resolve_plan
from imulab.jobs import BusyError, JobCancelled, JobRegistry, JobStatus
from imulab.rig.config import RigConfig
from imulab.server import planning
from imulab.server.planning import Planner
from imulab.storage import Storage
from tests.conftest import HUNG_S


class HeldOptimizer:
    """Stands in for `optimize`: reports progress, then waits until released."""

    def __init__(self) -> None:
        self.started = threading.Semaphore(0)
        self.release = threading.Event()

    def __call__(
        self, rig: RigConfig, progress: Callable[[float, str], None] | None = None, **kw: Any
    ) -> Any:
        self.started.release()
        if progress is not None:
            progress(0.5, "searching")
        if not self.release.wait(HUNG_S):
            raise AssertionError("the test never released the optimizer")
        if progress is not None:
            progress(0.9, "routing")  # where a cancel meanwhile takes effect
        plan = resolve_plan("quick", kw["mounts"])  # a plan of the right shape, found at once
        return Optimized(plan, 0.1, plan_duration_s(plan, rig))


@pytest.fixture
def planner(tmp_path: Path) -> Iterator[tuple[Planner, JobRegistry]]:
    storage = Storage(tmp_path / "db.sqlite")
    jobs = JobRegistry(storage, lambda _: None)
    planner = Planner(jobs)
    yield planner, jobs
    planner.close()
    storage.close()


def test_a_third_optimization_is_refused_while_two_are_under_way_and_a_cancel_ends_one(
    planner: tuple[Planner, JobRegistry],
    rig_config: RigConfig,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    held = HeldOptimizer()
    monkeypatch.setattr(planning, "optimize", held)
    p, jobs = planner
    first, first_done = p.submit(rig_config, 60.0, None, 2)
    assert held.started.acquire(timeout=HUNG_S)  # the first runs; the second waits for it
    second, second_done = p.submit(rig_config, 60.0, None, 2)
    assert jobs.view(second.id).status == JobStatus.QUEUED
    with pytest.raises(BusyError, match="already queued or running"):
        p.submit(rig_config, None, 0.1, 2)
    assert jobs.view(first.id).progress.done == 50  # the optimizer's own progress
    jobs.cancel(first.id)
    held.release.set()
    with pytest.raises(JobCancelled):
        first_done.result(HUNG_S)
    assert jobs.view(first.id).status == JobStatus.CANCELLED
    result = second_done.result(HUNG_S)
    done = jobs.view(second.id)
    assert done.status == JobStatus.COMPLETED and done.progress.done == 100
    assert done.detail["result"]["check"]["duration_s"] == pytest.approx(result.check.duration_s)
    assert result.seed_grid.poses == 1736 and result.check.poses == 48


def test_a_failed_optimization_keeps_its_reason_and_closing_cancels_what_waits(
    planner: tuple[Planner, JobRegistry],
    rig_config: RigConfig,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    p, jobs = planner
    failing, failed = p.submit(rig_config, 60.0, None, 9)  # the rig defines 2 mounts
    with pytest.raises(PlanError, match="defines 2 mount"):
        failed.result(HUNG_S)
    view = jobs.view(failing.id)
    assert view.status == JobStatus.FAILED and "defines 2 mount" in view.detail["error"]
    held = HeldOptimizer()
    monkeypatch.setattr(planning, "optimize", held)
    running, _ = p.submit(rig_config, 60.0, None, 2)
    assert held.started.acquire(timeout=HUNG_S)
    waiting, _ = p.submit(rig_config, 60.0, None, 2)
    closer = threading.Thread(target=p.close)
    closer.start()  # cancels both; the running one stops at its next progress report
    held.release.set()
    closer.join(HUNG_S)
    assert not closer.is_alive()
    assert jobs.view(running.id).status == JobStatus.CANCELLED
    assert jobs.view(waiting.id).status == JobStatus.CANCELLED
