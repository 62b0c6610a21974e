"""The biases' temperature dependence in the full fit: checking a sweep's `temp` column,
choosing the polynomial's order from the span, and the polynomial's design.

Each bias is modelled as b(T) = b + Σₖ cₖ (T − T₀)^k, k = 1 … order, T the die's temperature
(°C) and T₀ the middle of the span the sweep covered (the calibration's `t_ref_c`). Outside
the span the polynomial is held at its ends (calibration/contract.ThermalModel).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from imulab.calibration.contract import MAX_THERMAL_ORDER, ThermalModel
from imulab.calibration.poses import FitError, PoseStats
from imulab.data.sweep_csv import SweepData

Arr = NDArray[np.float64]
# Below this span of the poses' temperatures there is nothing to model: the die held.
MIN_SPAN_C = 0.5
# The span each order needs to be determined (rather than held near its prior).
SPAN_FOR_ORDER_C = {1: 2.0, 2: 6.0, 3: 12.0}
# A die warms and cools over minutes: faster than this between samples is a bad reading.
MAX_JUMP_C = 2.0
MAX_RATE_C_PER_S = 0.5
DIE_RANGE_C = (-40.0, 125.0)  # the MPU-9250's operating range, with margin
STUCK_MIN_ROWS = 200  # a reading this many samples long that never changes is stuck
SIGNIFICANT = 3.0  # |c/σ| of the highest order's coefficients that keeps the order
# Priors (1σ) of the linear coefficients: a little beyond the datasheet's worst cases.
ACC_LINEAR_SIGMA_G_PER_C = 3e-3
GYRO_LINEAR_SIGMA_DPS_PER_C = 0.1
POINTS = 40  # temperature bins the report plots


@dataclass(frozen=True)
class ThermalDesign:
    """How the fit models temperature: the reference, the order, the span it saw."""

    t_ref_c: float
    order: int
    t_min_c: float
    t_max_c: float
    determined: bool  # the span determines this order (else it leans on the prior)

    @property
    def half_span_c(self) -> float:
        return max((self.t_max_c - self.t_min_c) / 2.0, MIN_SPAN_C / 2.0)

    def powers(self, temp_c: Arr) -> Arr:
        """(n, order): (T − T₀)^k, k = 1 … order, clamped to the span; 0 where T is NaN."""
        d = np.nan_to_num(np.clip(temp_c, self.t_min_c, self.t_max_c) - self.t_ref_c, nan=0.0)
        return np.column_stack([d ** (k + 1) for k in range(self.order)])

    def prior_sigma(self, linear: float) -> Arr:
        """(order,) prior σ per coefficient: each order may move the bias across the half
        span as far as the linear one may."""
        return np.array([linear / self.half_span_c**k for k in range(self.order)])

    def lower(self) -> ThermalDesign:
        return ThermalDesign(
            self.t_ref_c, self.order - 1, self.t_min_c, self.t_max_c, self.determined
        )

    def model(self, coeffs: Arr, std: Arr) -> ThermalModel:
        """The calibration JSON's `thermal` section for (order, 3) coefficients and σ."""

        def rows(a: Arr) -> list[list[float]]:
            return [[float(x) for x in row] for row in a]

        return ThermalModel(
            t_ref_c=self.t_ref_c,
            coeffs=rows(coeffs),
            coeffs_std=rows(std),
            t_min_c=self.t_min_c,
            t_max_c=self.t_max_c,
        )


def bias_at(bias: Arr, design: ThermalDesign | None, coeffs: Arr | None, temp_c: Arr) -> Arr:
    """(n, 3) a fitted bias at each temperature (°C): its polynomial where the fit has one,
    else the constant."""
    if design is None or coeffs is None:
        return np.broadcast_to(bias, (len(temp_c), 3))
    return bias + design.powers(temp_c) @ coeffs


def check_temperature(data: SweepData) -> list[str]:
    """FitError naming the problem where a `temp` column cannot be trusted (gaps, jumps,
    impossible values); notes for one that says nothing (absent, stuck)."""
    temp = data.temp_c
    missing = ~np.isfinite(temp)
    if missing.all():
        return []
    fix = "fix the column, or fit with thermal_order = 0 (--thermal-order 0) to ignore it"
    if missing.any():
        first = int(np.flatnonzero(missing)[0])
        raise FitError(
            f"{data.source}: temp is empty in {int(missing.sum())} of {len(temp)} rows (first "
            f"at data row {first + 1}, t = {data.t[first]:.2f} s): a temperature column must be "
            f"filled in every row; {fix}"
        )
    lo, hi = DIE_RANGE_C
    bad = np.flatnonzero((temp < lo) | (temp > hi))
    if len(bad):
        k = int(bad[0])
        raise FitError(
            f"{data.source}: temp = {temp[k]:g} °C at data row {k + 1} is outside a die's "
            f"{lo:g}–{hi:g} °C (not °C? a raw TEMP_OUT count?); {fix}"
        )
    if len(temp) >= 2:
        step = np.abs(np.diff(temp))
        allowed = MAX_JUMP_C + MAX_RATE_C_PER_S * np.abs(np.diff(data.t))
        jumps = np.flatnonzero(step > allowed)
        if len(jumps):
            k = int(jumps[0])
            raise FitError(
                f"{data.source}: temp jumps {temp[k]:.2f} → {temp[k + 1]:.2f} °C between data "
                f"rows {k + 1} and {k + 2} ({data.t[k + 1] - data.t[k]:.2f} s apart): a die "
                f"cannot change that fast; {len(jumps)} such jump(s) in all; {fix}"
            )
    if len(temp) >= STUCK_MIN_ROWS and np.ptp(temp) == 0.0:
        return [
            f"temperature: temp reads {temp[0]:.2f} °C in every one of {len(temp)} rows — a "
            "stuck sensor, or a constant another tool wrote: the biases are fitted without a "
            "temperature model"
        ]
    return []


def plan_thermal(stats: PoseStats, asked: str | int) -> tuple[ThermalDesign | None, list[str]]:
    """The design the poses' temperatures allow for the order asked ("auto": the span's), and
    notes saying what was chosen and why."""
    temps = stats.temp_c
    if asked == 0 or not np.isfinite(temps).all():
        return None, []
    lo, hi = float(temps.min()), float(temps.max())
    span = hi - lo
    t_ref = round((lo + hi) / 2.0, 2)
    if span < MIN_SPAN_C:  # the usual case: nothing to say beyond the report's span
        return None, []
    by_span = max([k for k, need in SPAN_FOR_ORDER_C.items() if span >= need], default=0)
    if asked == "auto":
        order, determined = max(by_span, 1), by_span >= 1
    else:
        order = min(int(asked), MAX_THERMAL_ORDER)
        determined = by_span >= order
    design = ThermalDesign(t_ref, order, lo, hi, determined)
    notes = []
    if not determined:
        need = SPAN_FOR_ORDER_C[order]
        can = f"order {by_span}" if by_span else "no order"
        notes.append(
            f"temperature: the poses span {span:.1f} °C ({lo:.1f}–{hi:.1f} °C), too little to "
            f"determine a temperature polynomial of order {order} (it needs {need:g} °C; this "
            f"span determines {can}): the fit still corrects the biases' drift within the "
            "sweep (the coefficients lean on their datasheet priors), and the calibration holds "
            "them at the span's ends outside it"
        )
    return design, notes


def binned(temp_c: Arr, values: Arr, bins: int = POINTS) -> tuple[Arr, Arr]:
    """(temperatures, mean values) of up to `bins` equal-width temperature bins that hold
    data: what the Results page plots against the fitted curve."""
    edges = np.linspace(temp_c.min(), temp_c.max() + 1e-9, bins + 1)
    which = np.clip(np.digitize(temp_c, edges) - 1, 0, bins - 1)
    t_out, v_out = [], []
    for b in range(bins):
        inside = which == b
        if inside.any():
            t_out.append(temp_c[inside].mean())
            v_out.append(values[inside].mean(axis=0))
    return np.array(t_out), np.array(v_out)
