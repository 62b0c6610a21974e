"""A rig that is not the one its config describes: the likely fault, named.

A full fit on a rig far from its nominal (a servo mounted a quarter turn wrong, a joint that
turns the other way, the IMU box mounted differently) cannot converge to anything sensible:
either the data stay unexplained (χ²/dof in the hundreds) or the rig's parameters run far
past their priors. Then each likely fault is tried as a hypothesis (the config corrected
that way, a quick fit on a subset of the poses) and the one that explains the sweep is named.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from imulab.calibration.acc_mag_fit import AccMagSolution, fit_acc_mag
from imulab.calibration.poses import FitError, PoseStats
from imulab.rig.config import RigConfig

Arr = NDArray[np.float64]
CHI2_IMPLAUSIBLE = 50.0  # χ²/dof past this: the model does not describe the rig
PRIOR_SIGMAS = 6.0  # a rig parameter or mount rotation this many prior σ from nominal
CHI2_EXPLAINED = 5.0  # a hypothesis that brings χ²/dof under this explains the sweep
HYPOTHESIS_POSES = 150  # poses each hypothesis is fitted on (every n-th), for speed
HYPOTHESIS_NFEV = 25  # solver evaluations per pass: a right hypothesis converges in ~10
MAIN_NFEV = 100  # per pass of the main fit: a rig that fits its config converges in ~10


TURNS = ((90.0, "a quarter turn"), (-90.0, "a quarter turn back"), (180.0, "half a turn"))


@dataclass(frozen=True)
class Hypothesis:
    fault: str  # what is wrong, in words
    fix: str  # what to check or change
    apply: Callable[[PoseStats, RigConfig], tuple[PoseStats, RigConfig]]


def _reversed(j: int) -> Callable[[PoseStats, RigConfig], tuple[PoseStats, RigConfig]]:
    def apply(stats: PoseStats, rig: RigConfig) -> tuple[PoseStats, RigConfig]:
        q = stats.q_deg.copy()
        q[:, j] = -q[:, j]
        return replace(stats, q_deg=q), rig

    return apply


def _link(j: int, **change: float) -> Callable[[PoseStats, RigConfig], tuple[PoseStats, RigConfig]]:
    def apply(stats: PoseStats, rig: RigConfig) -> tuple[PoseStats, RigConfig]:
        links = list(rig.links)
        update = {k: getattr(links[j], k) + v for k, v in change.items()}
        links[j] = links[j].model_copy(update=update)
        return stats, rig.model_copy(update={"links": links})

    return apply


def _mount(m: int, yaw_deg: float) -> Callable[[PoseStats, RigConfig], tuple[PoseStats, RigConfig]]:
    def apply(stats: PoseStats, rig: RigConfig) -> tuple[PoseStats, RigConfig]:
        mounts = list(rig.mounts)
        R = Rotation.from_euler("xyz", mounts[m].rpy_deg, degrees=True) * Rotation.from_euler(
            "z", yaw_deg, degrees=True
        )
        with warnings.catch_warnings():  # gimbal lock: any of the equivalent angle sets does
            warnings.simplefilter("ignore", UserWarning)
            rpy = R.as_euler("xyz", degrees=True).tolist()
        mounts[m] = mounts[m].model_copy(update={"rpy_deg": rpy})
        return stats, rig.model_copy(update={"mounts": mounts})

    return apply


def hypotheses(rig: RigConfig, mount_ids: NDArray[np.int64]) -> list[Hypothesis]:
    quarter = np.pi / 2
    out = [
        Hypothesis(
            f"joint {j.name} turns the other way",
            f"joint {j.name}'s `sign` in the rig config (or the servo is mounted the other "
            "way round)",
            _reversed(i),
        )
        for i, j in enumerate(rig.joints)
    ]
    out += [
        Hypothesis(
            f"servo 2 is mounted a quarter turn {way} about link 1's x axis",
            "servo 2's bracket, or links[0].alpha_rad in the rig config",
            _link(0, alpha_rad=sign * quarter),
        )
        for sign, way in ((1, "forward"), (-1, "back"))
    ]
    out += [
        Hypothesis(
            f"servo 2's horn (the tool) is {turn} off",
            f"the horn's spline position, or links[1].theta_offset_deg (try {deg:+g}°)",
            _link(1, theta_offset_deg=deg),
        )
        for deg, turn in TURNS
    ]
    out += [
        Hypothesis(
            f"the IMU box on mount {m} ({rig.mounts[m].name}) sits {turn} about the tool's z axis",
            f"how the box is fixed on mount {m}, or mounts[{m}].rpy_deg in the rig config",
            _mount(int(m), deg),
        )
        for m in mount_ids
        for deg, turn in TURNS
    ]
    return out


def _subset(stats: PoseStats, n: int) -> PoseStats:
    if len(stats) <= n:
        return stats
    idx = np.linspace(0, len(stats) - 1, n).round().astype(int)
    fields = {
        name: getattr(stats, name)[idx]
        for name in (
            "pose", "mount", "q_deg", "acc_g", "gyro_dps", "mag_uT", "n_samples", "torque",
            "temp_c",
        )
    }  # fmt: skip
    return replace(stats, **fields)


def implausibility(sol: AccMagSolution) -> str | None:
    """Why this fit cannot be the rig's, or None."""
    if sol.chi2_per_dof > CHI2_IMPLAUSIBLE:
        chi2 = sol.chi2_per_dof
        return f"the model leaves the sweep unexplained (χ²/dof {chi2:.0f}, about 1 expected)"
    prior_mean = sol.prior_mean
    z = np.abs(sol.params - prior_mean) / sol.prior_sigma
    rig_like = [i for i, n in enumerate(sol.names) if n.startswith(("rig ", "mount "))]
    far = [i for i in rig_like if z[i] > PRIOR_SIGMAS]
    if far:
        worst = max(far, key=lambda i: z[i])
        return (
            f"the fit needs {sol.names[worst]} {z[worst]:.0f}σ of its prior away from the "
            "rig config"
        )
    return None


def diagnose(
    sol: AccMagSolution, stats: PoseStats, rig: RigConfig, acc_noise: float, mag_noise: float
) -> list[str]:
    """Raise FitError naming the fault when the fit is implausible and a hypothesis explains
    the sweep, or when it is far off (or did not converge) and none does; notes (possibly
    empty) otherwise."""
    why = implausibility(sol)
    if why is None and not sol.converged:
        why = f"the fit did not converge in {sol.nfev} evaluations"
    if why is None:
        return []
    subset = _subset(stats, HYPOTHESIS_POSES)
    results: list[tuple[float, Hypothesis]] = []
    for h in hypotheses(rig, sol.rig.mount_ids):
        s, r = h.apply(subset, rig)
        try:
            trial = fit_acc_mag(
                s, r, acc_noise, mag_noise, max_nfev=HYPOTHESIS_NFEV, thermal=sol.thermal
            )
        except (FitError, ValueError, ArithmeticError, np.linalg.LinAlgError):
            continue
        if implausibility(trial) is None:
            results.append((trial.chi2_per_dof, h))
            if trial.chi2_per_dof < CHI2_EXPLAINED:
                break  # the likeliest faults come first
    if results and results[0][0] < CHI2_EXPLAINED:
        chi2, best = results[0]
        raise FitError(
            f"this sweep does not fit rig {rig.name!r}: {why}. It fits (χ²/dof {chi2:.1f}) if "
            f"{best.fault}: check {best.fix}"
        )
    if (sol.chi2_per_dof > 10 * CHI2_IMPLAUSIBLE and rig.fit.rig_model) or not sol.converged:
        raise FitError(
            f"this sweep does not fit rig {rig.name!r}: {why}, and no single likely fault "
            "(a joint reversed, servo 2 or the box a quarter turn off) explains it: check the "
            "rig config's links, joints (sign, zero_unit) and mounts against the rig"
        )
    without = "" if rig.fit.rig_model else " (this fit takes the rig's nominal chain as exact)"
    return [
        f"Check the rig{without}: {why}; no single likely fault (a joint reversed, servo 2 "
        "or the box a quarter turn off) explains it, so this calibration is suspect"
    ]
