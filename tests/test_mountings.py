"""Several sweeps fitted as one data set: their mounts are joined into physical mountings of
the IMU (one rotation each) where nothing remounted it in between, kept apart where
something did, and an option overrides it (issue 27, item 1)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from imulab.calibration.fit import fit
from imulab.calibration.ground_truth import GroundTruth
from imulab.cli import main
from imulab.data.mountings import join_sweeps
from imulab.data.plans import PRESETS
from imulab.data.sweep_csv import SweepData, parse_sweep_csv, write_sweep_csv
from imulab.rig.config import RigConfig
from tests.conftest import run_sim_sweep
from tests.test_api import connect
from tests.test_operator_flow import served, sweep_through_remounts

# Its module-scoped fixtures are built once: all its tests on one worker.
pytestmark = pytest.mark.xdist_group("mountings")

HEADER = "t,mount,pose,q1_cmd,q2_cmd,q1,q2,ax,ay,az,gx,gy,gz,mx,my,mz,mounting"


def tiny(source: str, *mounts: tuple[int, str]) -> SweepData:
    rows = [
        f"{k},{m},{k},0,0,0,0,0,0,1,0,0,0,20,0,-40,{name}" for k, (m, name) in enumerate(mounts)
    ]
    return parse_sweep_csv("\n".join([HEADER, *rows]) + "\n", source)


def test_mounts_of_one_mounting_join_and_the_others_keep_their_own_rotation() -> None:
    a = tiny("a.csv", (0, "rig#1"), (1, "rig#2"))
    b = tiny("b.csv", (1, "rig#2"), (0, "rig#3"))  # still on a's mount 1, then remounted
    joined = join_sweeps([a, b], first_extra=2)
    # a's mount 1 and b's first rows: one mounting; b's mount 0 a second mounting of mount 0
    assert joined.data.mount.tolist() == [0, 1, 1, 2]
    assert joined.nominal == {0: 0, 1: 1, 2: 0}
    assert list(joined.data.pose) == [0, 1, 2, 3]  # poses still unique across the files
    assert (
        "joined as one mounting" in joined.notes[0]
        and "a.csv mount 1, b.csv mount 1" in joined.notes[0]
    )
    assert "mount 0 kept apart as 2 mountings" in joined.notes[1]
    # the operator knows better: every mount m is one mounting, or every file its own
    assert join_sweeps([a, b], "same").data.mount.tolist() == [0, 1, 1, 0]
    assert join_sweeps([a, b], "new", first_extra=2).data.mount.tolist() == [0, 1, 3, 2]


def test_files_without_mounting_names_are_kept_apart_unless_told() -> None:
    a, b = tiny("a", (0, "")), tiny("b", (0, ""))
    assert join_sweeps([a, b]).data.mount.tolist() == [0, 1]
    assert "--same-mounts joins them" in join_sweeps([a, b]).notes[0]
    assert join_sweeps([a, b], "same").data.mount.tolist() == [0, 0]


@pytest.fixture(scope="module")
def two_sweeps(rig_config: RigConfig) -> tuple[GroundTruth, SweepData, SweepData]:
    """Two quick two-mount sweeps of one simulated IMU (its truth), the IMU never remounted
    between them in the simulator (its mounts keep their true rotations)."""
    plan = PRESETS["quick"].model_copy(update={"mounts": 2})
    rig, a = run_sim_sweep(rig_config, plan, seed=3, run_seed=1)
    _, b = run_sim_sweep(rig_config, plan, seed=3, run_seed=2)
    return rig.truth(), replace(a, source="a.csv"), replace(b, source="b.csv")


def test_two_two_mount_sweeps_fit_together_either_way(
    two_sweeps: tuple[GroundTruth, SweepData, SweepData], rig_config: RigConfig
) -> None:
    truth, a, b = two_sweeps
    true_bias = np.asarray(truth.calibration.accelerometer.bias)
    apart = fit([a, b], "full", rig=rig_config)  # nothing names the mountings: kept apart
    joined = fit([a, b], "full", rig=rig_config, mounts="same")
    assert [m.name for m in apart.mounts or []][2:] == [
        "flat (mounting 2)",
        "quarter turn about tool x (mounting 2)",
    ]
    assert len(joined.mounts or []) == 2
    assert apart.report is not None and joined.report is not None
    assert "kept apart" in apart.report.model_dump()["mountings"][0]
    assert "joined as one mounting" in joined.report.model_dump()["mountings"][0]
    for cal in (apart, joined):
        error = np.asarray(cal.accelerometer.bias) - true_bias
        assert np.all(np.abs(error) < 4 * np.asarray(cal.accelerometer.bias_std))


def test_fit_of_two_csv_files_says_what_it_joined(
    two_sweeps: tuple[GroundTruth, SweepData, SweepData],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    _, a, b = two_sweeps
    paths = []
    for name, sweep in (("a.csv", a), ("b.csv", b)):
        paths.append(str(tmp_path / name))
        write_sweep_csv(paths[-1], sweep.rows(), mountings={0: "jig#1", 1: "jig#2"})
    assert main(["fit", *paths, "--out", str(tmp_path / "cal.json")]) == 0
    assert "mounts: joined as one mounting (their mounting names agree" in capsys.readouterr().err
    assert main(["fit", *paths, "--new-mounts", "--out", str(tmp_path / "cal.json")]) == 0
    assert "mount 0 kept apart as 2 mountings (--new-mounts)" in capsys.readouterr().err


def test_the_server_names_each_runs_mountings_and_fits_runs_together(tmp_path: Path) -> None:
    with served(tmp_path / "db.sqlite") as client:
        connect(client, seed=11)
        first, _ = sweep_through_remounts(client, {"plan": "quick"})
        again, _ = sweep_through_remounts(client, {"plan": "quick"})  # the IMU untouched
        assert client.post("/api/rig/mount", json={"mount": 0}).status_code == 200  # remounted
        later, _ = sweep_through_remounts(client, {"plan": "quick"})
        names = [
            set(np.asarray(parse_sweep_csv(client.get(f"/api/runs/{r}/csv").text).mounting))
            for r in (first, again, later)
        ]
        assert names[0] == names[1] and len(names[0]) == 1 and names[2].isdisjoint(names[0])
        body = {"method": "full", "with_runs": [again, later]}
        answer = client.post(f"/api/runs/{first}/fit", json=body)
        assert answer.status_code == 201, answer.text
        cal = answer.json()["calibration"]
        said = cal["report"]["mountings"]
        assert f"run {first} mount 0, run {again} mount 0" in said[0]
        assert "mount 0 kept apart as 2 mountings" in said[1] and f"run {later}" in said[1]
        assert [s["name"] for s in cal["sources"]] == [f"run {r}" for r in (first, again, later)]
        same = client.post(
            f"/api/runs/{first}/fit", json={**body, "method": "seed", "mounts": "same"}
        ).json()
        assert (
            "joined as one mounting (--same-mounts)"
            in same["calibration"]["report"]["mountings"][0]
        )
