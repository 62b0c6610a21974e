"""An IMU mounted obliquely on the bracket (issue 24.6): tilted tens of degrees about two
axes, the full fit finds the true mount and calibrates the IMU as well as a fit told the
true mount (its nominal and its prior's centre at the simulator's truth) does on the same
sweep, on a perfect rig and on a bracket-built one with servo 2's magnets."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imulab.calibration.contract import Calibration
from imulab.calibration.fit import fit
from imulab.data.plans import GridAxis, SweepPlan
from imulab.data.sweep_csv import SweepData
from imulab.devices.sim.rig import SimRig
from imulab.devices.sim.truth import held_out_orientation_errors_deg, truth_in_fit_frame
from imulab.rig.config import RigConfig, load_rig_config

from .conftest import run_sim_sweep

OBLIQUE_RPY = ([35.0, -30.0, 0.0], [125.0, 20.0, 15.0])  # tens of degrees about two axes
SMALL = SweepPlan(
    name="small",
    q1=GridAxis(start_deg=0, stop_deg=270, step_deg=90),
    q2=GridAxis(start_deg=0, stop_deg=300, step_deg=75),
    samples_per_pose=5,
    settle_s=0.5,
    mounts=2,
)


def mounted(config: RigConfig, rpys: list[list[float]] | tuple[list[float], ...]) -> RigConfig:
    """`config` with its mounts' nominal rotations (intrinsic xyz, degrees) as given."""
    mounts = [
        m.model_copy(update={"rpy_deg": list(r)}) for m, r in zip(config.mounts, rpys, strict=True)
    ]
    return config.model_copy(update={"mounts": mounts})


def told_the_truth(config: RigConfig, rig: SimRig) -> RigConfig:
    """`config` whose nominal mounts are the simulated rig's true ones."""
    rpys = [
        Rotation.from_matrix(T[:3, :3]).as_euler("xyz", degrees=True).tolist()
        for T in rig.true_T_tool_imu
    ]
    return mounted(config, rpys)


def rms(errors: np.ndarray) -> float:
    return float(np.sqrt(np.mean(errors**2)))


def _swept(name: str) -> tuple[RigConfig, SimRig, SweepData, Calibration]:
    config = mounted(load_rig_config(name), OBLIQUE_RPY)
    rig, data = run_sim_sweep(config, SMALL, seed=41)
    return config, rig, data, fit([data], "full", rig=config)


@pytest.fixture(scope="module")
def perfect() -> tuple[RigConfig, SimRig, SweepData, Calibration]:
    return _swept("seed")


@pytest.fixture(scope="module")
def bracket() -> tuple[RigConfig, SimRig, SweepData, Calibration]:
    """Servo 2 off square, the base off level, the pots off, servo 2's magnets."""
    return _swept("bracket-rig")


def _as_good_as_told_the_truth(swept: tuple[RigConfig, SimRig, SweepData, Calibration]) -> None:
    config, rig, data, cal = swept
    reference = fit([data], "full", rig=told_the_truth(config, rig))
    error, ref_error = (rms(held_out_orientation_errors_deg(rig, c)) for c in (cal, reference))
    assert error <= 1.05 * ref_error, (error, ref_error)
    assert error < 0.15, error  # degrees: 40 poses of 5 samples


def test_an_oblique_mount_calibrates_as_a_fit_told_the_true_mount(
    perfect: tuple[RigConfig, SimRig, SweepData, Calibration],
) -> None:
    _as_good_as_told_the_truth(perfect)


def test_an_oblique_mount_on_a_bracket_rig_calibrates_as_a_fit_told_the_true_mount(
    bracket: tuple[RigConfig, SimRig, SweepData, Calibration],
) -> None:
    _as_good_as_told_the_truth(bracket)


def test_an_oblique_mount_is_found_within_its_sigma(
    perfect: tuple[RigConfig, SimRig, SweepData, Calibration],
) -> None:
    _, rig, _, cal = perfect
    truth = truth_in_fit_frame(rig)
    assert cal.mounts is not None
    for mount, true_R in zip(cal.mounts, truth.R_tool_imu, strict=True):
        found = np.asarray(mount.R_tool_imu)
        off_deg = np.degrees(np.linalg.norm(Rotation.from_matrix(found.T @ true_R).as_rotvec()))
        assert mount.rotation_std_deg is not None
        sigma = float(np.linalg.norm(mount.rotation_std_deg))
        assert off_deg < 3 * sigma, (mount.name, off_deg, sigma)
        # the tilt is the nominal's, tens of degrees from square, not folded into a square mount
        nominal = Rotation.from_euler("xyz", OBLIQUE_RPY[mount.mount], degrees=True).as_matrix()
        assert np.degrees(np.linalg.norm(Rotation.from_matrix(nominal.T @ found).as_rotvec())) < 3
