"""The rig's own calibration, as a fit found it: its geometry and magnets with σ, what the
sweep determined, in words, and how it moved since the rig's last calibration.

The IMU's calibration holds the IMU's own parameters only; this is the rig's, stored with
the rig (a fit's report carries it too, for provenance).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from imulab.calibration.acc_mag_fit import AccMagSolution
from imulab.calibration.observability import sensor_observability
from imulab.rig.calibration import RigCalibration

Arr = NDArray[np.float64]
DRIFT_SIGMAS = 3.0  # a rig parameter that moved more than this many σ between calibrations
DRIFT_KEYS = ("base_tilt_deg", "servo2_axis_deg", "pot_gain", "servo2_field_uT")


def _vec(v: list[float] | list[list[float]]) -> Arr:
    return np.asarray(v, dtype=float)


def _pm(value: float, std: float, unit: str) -> str:
    """`value ± std` to the σ's first significant figure."""
    decimals = int(np.clip(-np.floor(np.log10(std)), 1, 4)) if std > 0 else 2
    return f"{value:.{decimals}f}{unit} ± {std:.{decimals}f}{unit}"


NOTABLE_DEG = 0.05  # below these a rig is as good as its nominal for imulab's accuracy
NOTABLE_UT = 1.0


def _notable(value: float, std: float, floor: float) -> bool:
    return abs(value) > max(3 * std, floor)


def rig_words(cal: RigCalibration, notable_only: bool = False) -> list[str]:
    """The rig as a person reads it, for what the sweep determined; `notable_only`: only
    where it is clearly off its nominal (the fit's notes)."""
    g, s, loose = cal.geometry, cal.std, set(cal.undetermined)
    words = []

    def keep(value: float, std: float, floor: float) -> bool:
        return not notable_only or _notable(value, std, floor)

    axis = g.servo2_axis_deg[0]
    if "rig servo 2 axis x" not in loose and keep(axis, s.servo2_axis_deg[0], NOTABLE_DEG):
        words.append(
            "servo 2's axis is "
            + _pm(g.servo2_axis_deg[0], s.servo2_axis_deg[0], "°")
            + " off square (about link 1's x axis)"
        )
    if not {"rig base tilt x", "rig base tilt y"} & loose:
        tilt, tilt_std = _vec(g.base_tilt_deg), _vec(s.base_tilt_deg)
        total = float(np.hypot(*tilt))
        spread = float(np.hypot(*(tilt * tilt_std)) / total) if total > 0 else float(tilt_std.max())
        if keep(total, spread, NOTABLE_DEG):
            words.append("the base is " + _pm(total, spread, "°") + " off level")
    if not {"rig servo 2 field x", "rig servo 2 field z"} & loose:
        field, field_std = _vec(g.servo2_field_uT), _vec(s.servo2_field_uT)
        magnitude = float(np.linalg.norm(field))
        spread = float(np.linalg.norm(field * field_std) / magnitude) if magnitude > 0 else 0.0
        if keep(magnitude, spread, NOTABLE_UT):
            words.append("servo 2's magnets add " + _pm(magnitude, spread, " µT") + " at the IMU")
    if cal.holding_field_measured and any(s.holding_field_uT):  # measured by this sweep
        hold, hold_std = _vec(g.holding_field_uT), _vec(s.holding_field_uT)
        magnitude = float(np.linalg.norm(hold))
        spread = float(np.linalg.norm(hold * hold_std) / magnitude) if magnitude > 0 else 0.0
        if keep(magnitude, spread, NOTABLE_UT / 2):
            words.append("its holding current " + _pm(magnitude, spread, " µT") + " more")
    for j, gain in enumerate(g.pot_gain):
        std = s.pot_gain[j]
        if f"rig q{j + 1} gain" not in loose and abs(gain - 1) > 3 * std:
            way = "under" if gain > 1 else "over"
            words.append(
                f"q{j + 1}'s potentiometer {way}-reads the turn by "
                + _pm(100 * abs(gain - 1), 100 * std, " %")
            )
    return words


def drift(previous: RigCalibration, current: RigCalibration) -> list[str]:
    """What moved between two calibrations of one rig by more than DRIFT_SIGMAS combined σ
    (a loosened bracket, a knocked table), in words."""
    notes = []
    for key in DRIFT_KEYS:
        a, b = _vec(getattr(previous.geometry, key)), _vec(getattr(current.geometry, key))
        sa, sb = _vec(getattr(previous.std, key)), _vec(getattr(current.std, key))
        sigma = np.sqrt(sa**2 + sb**2)
        z = np.abs(b - a) / np.where(sigma > 0, sigma, np.inf)
        if np.max(z) > DRIFT_SIGMAS:
            i = int(np.argmax(z))
            notes.append(
                f"{key.replace('_', ' ')}[{i}] moved from {a[i]:.3g} to {b[i]:.3g} "
                f"({z[i]:.1f}σ) since the rig's last calibration: a loosened bracket?"
            )
    return notes


def prior_conflict(sol: AccMagSolution) -> float:
    """How far, in σ, what this sweep's data say of the rig's parameters is from their
    prior (the rig's last calibration): past a few σ the prior no longer describes the rig.

    Per parameter, the data's own estimate is recovered from the posterior and the prior
    (Gaussian: 1/σ_data² = 1/σ_post² − 1/σ_prior²), and compared with the prior in their
    combined σ; a parameter the data say nothing about cannot conflict.
    """
    block = sol.rig_block
    if block.stop == block.start:
        return 0.0
    post, prior = sol.params[block], sol.prior_mean[block]
    var_post, var_prior = sol.std()[block] ** 2, sol.prior_sigma[block] ** 2
    info = 1 / np.maximum(var_post, 1e-300) - 1 / var_prior
    seen = info > 1e-3 / var_prior  # the data narrowed it by more than a rounding
    if not seen.any():
        return 0.0
    var_data = 1 / info[seen]
    shift = (post - prior)[seen] * var_data / var_post[seen]  # the data's estimate − prior
    return float(np.max(np.abs(shift) / np.sqrt(var_data + var_prior[seen])))


def forgetting_sigma(previous: RigCalibration) -> RigCalibration:
    """The rig's last calibration as a prior that keeps its values but not its σ (the
    config's instead): for a rig that moved since. What a sweep cannot see (servo 2's axial
    field with one mount, its coils' field without a torque check) is still held at it."""
    held = {"rig servo 2 field z"} & set(previous.determined)
    names = [*previous.determined, *previous.undetermined]
    return previous.model_copy(update={"undetermined": [n for n in names if n not in held]})


def rig_calibration(sol: AccMagSolution, rig_name: str | None) -> RigCalibration | None:
    """The rig's block of a full fit as the rig's calibration; None where the fit took the
    nominal chain as exact (fit.rig_model = false)."""
    if sol.rig.size == 0:
        return None
    std = sol.std()
    block = sol.rig_block
    obs = sensor_observability(sol.names, sol.fisher_data, sol.prior_sigma, std, "rig ")
    undetermined = list(obs.undetermined)
    if not sol.rig.axial_fitted:
        undetermined.append("rig servo 2 field z")  # held (one mount): not this sweep's
    names = sol.names[block]
    cal = RigCalibration(
        rig=rig_name,
        geometry=sol.rig_geometry,
        std=sol.rig.geometry(std[block], as_std=True),
        determined=[n for n in names if n not in undetermined],
        undetermined=undetermined,
        holding_field_measured=(
            sol.rig.has_holding_field
            and not any(n.startswith("rig holding field") for n in undetermined)
        )
        or (not sol.rig.has_holding_field and sol.rig.holding_held),
    )
    cal.words = rig_words(cal)
    return cal
