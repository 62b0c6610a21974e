"""Overlapping Allan deviation and a fit of the standard noise terms (IEEE Std 952).

For a rate signal x sampled at f Hz (a gyroscope's °/s, an accelerometer's g), with
θ(t) = ∫x the integrated signal, the overlapping Allan variance at τ = m/f is

    σ²(τ) = Σₖ (θₖ₊₂ₘ − 2θₖ₊ₘ + θₖ)² / (2 τ² (N − 2m))

and the noise terms add to it as

    σ²(τ) = N²/τ  +  (2 ln 2/π) B²  +  K² τ/3  +  R² τ²/2

with N the white noise density (units/√Hz: the angle or velocity random walk), B a flicker
floor (units), K the bias random walk (units·√Hz = units/s/√Hz) and R a rate ramp (units/s,
a slow drift such as a warm-up). The terms are fitted to the whole curve (a non-negative
least-squares fit weighted by each point's confidence), not read off single points; the bias
instability reported is the fitted curve's minimum over √(2 ln 2/π), at the τ where it lies
(a real part's floor is rarely pure flicker: a Gauss–Markov bias, or white noise meeting the
random walk, makes it too).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import nnls

Arr = NDArray[np.float64]
BIAS_FACTOR = 2.0 * np.log(2.0) / np.pi  # σ² of a flat 1/f floor of bias instability B
POINTS_PER_DECADE = 4
MIN_CLUSTERS = 9  # the longest τ keeps at least this many independent clusters
DETERMINED_REL_STD = 0.5  # a term whose σ is under half its value is determined
# The one rule for how long a noise capture must be (README, the Sweep page, `imulab noise`):
# a random walk K is seen once the longest τ (a ninth of the capture) reaches twice the τ
# where K's line overtakes the white noise N's (τ = √3 N / K): 18 √3 N / K seconds.
WALK_SEEN_AT_CROSSOVERS = 2.0
# Neighbouring τ share samples, so the curve's points are not independent and a fit that
# takes them as such is too sure of itself: on simulated captures (white noise and random
# walk, 30 parts each of three settings) the RMS of the errors in reported σ was 1.6–2.2
# without this factor and 0.9–1.1 with it (the white noise's σ then errs high: RMS 0.7).
SHARED_SAMPLES = 2.6


@dataclass(frozen=True)
class AllanCurve:
    """Overlapping Allan deviation on log-spaced τ (s), with ±1σ confidence bounds."""

    tau_s: Arr
    adev: Arr
    rel_std: Arr  # the deviation's relative 1σ at each τ

    @property
    def lower(self) -> Arr:
        return self.adev * (1.0 - self.rel_std)

    @property
    def upper(self) -> Arr:
        return self.adev * (1.0 + self.rel_std)


@dataclass(frozen=True)
class NoiseTerms:
    """One axis's noise terms with their 1σ (0 where the fit put a term at zero)."""

    white: float  # N, units/√Hz
    white_std: float
    bias_instability: float  # units: the fitted curve's minimum / 0.664 (IEEE 952's B)
    bias_instability_tau_s: float  # where the fitted curve is lowest
    random_walk: float  # K, units·√Hz
    random_walk_std: float
    ramp: float  # R, units/s
    longest_tau_s: float
    # the largest K the curve allows: its line stays under the deviation's 2σ upper bound
    random_walk_upper: float = math.inf

    @property
    def random_walk_determined(self) -> bool:
        return self.random_walk > 0 and self.random_walk_std < DETERMINED_REL_STD * self.random_walk

    @property
    def random_walk_figure(self) -> float:
        """K where the capture determined it, else the largest K it allows (a bound)."""
        return self.random_walk if self.random_walk_determined else self.random_walk_upper


def capture_needed_s(white: float, walk: float) -> float:
    """How long a static capture must last to see a random walk `walk` over white noise
    `white` (same units, per √Hz and per √s): WALK_SEEN_AT_CROSSOVERS × the crossover τ as
    its longest τ, a ninth of the capture."""
    if walk <= 0:
        return math.inf
    return MIN_CLUSTERS * WALK_SEEN_AT_CROSSOVERS * math.sqrt(3.0) * white / walk


def allan_deviation(x: Arr, rate_hz: float) -> AllanCurve:
    """Overlapping Allan deviation of a rate signal `x` (n,) sampled uniformly at `rate_hz`."""
    n = len(x)
    theta = np.concatenate([[0.0], np.cumsum(x)]) / rate_hz
    longest = n // MIN_CLUSTERS
    if longest < 1:
        raise ValueError(f"{n} samples are too few for an Allan deviation")
    m = np.unique(np.logspace(0, np.log10(longest), POINTS_PER_DECADE * 8).astype(int))
    m = m[m <= longest]
    tau = m / rate_hz
    avar = np.empty(len(m))
    for i, mi in enumerate(m):
        d = theta[2 * mi :] - 2.0 * theta[mi:-mi] + theta[: -2 * mi]
        avar[i] = np.mean(d**2) / (2.0 * tau[i] ** 2)
    # IEEE 952's relative error of the deviation for K = n/m clusters (conservative for the
    # overlapping estimator).
    rel_std = 1.0 / np.sqrt(2.0 * (n / m - 1.0))
    return AllanCurve(tau_s=tau, adev=np.sqrt(avar), rel_std=rel_std)


def _fit_terms(A: Arr, b: Arr) -> Arr:
    """Non-negative (N², B², K², R²) of the simplest model the curve needs (AIC, each extra
    term costing 2 SHARED_SAMPLES²): a floor B or a ramp R the data do not ask for would
    trade against N and K (a random walk over a finite record looks partly like a ramp)."""
    best, best_cost = np.zeros(4), np.inf
    for terms in ([0, 2], [0, 1, 2], [0, 2, 3], [0, 1, 2, 3]):
        fitted, _ = nnls(A[:, terms], b)
        cost = float(np.sum((A[:, terms] @ fitted - b) ** 2)) + 2.0 * SHARED_SAMPLES**2 * len(terms)
        if cost < best_cost:
            best, best_cost = np.zeros(4), cost
            best[terms] = fitted
    return best


def fit_noise_terms(curve: AllanCurve) -> NoiseTerms:
    """N, B, K and R fitted to σ²(τ) by non-negative least squares, each point weighted by
    its confidence; σ of N and K from the fit's covariance on the terms it kept."""
    tau, avar = curve.tau_s, curve.adev**2
    basis = np.column_stack([1.0 / tau, np.full_like(tau, BIAS_FACTOR), tau / 3.0, tau**2 / 2.0])
    # Weights from the model's σ², not the measured one: a point that came out low would
    # otherwise weigh more and pull the fit down (σ² at long τ is skewed, χ²-like).
    model = avar
    for _ in range(4):
        sigma_avar = 2.0 * curve.rel_std * model  # δ(σ²) = 2 σ δσ
        A = basis / sigma_avar[:, None]
        b = avar / sigma_avar
        coef = _fit_terms(A, b)
        model = np.maximum(basis @ coef, 1e-300)
    kept = coef > 0
    std = np.zeros(4)
    if kept.any():
        residual = A @ coef - b
        chi2 = max(1.0, float(residual @ residual) / max(1, len(b) - int(kept.sum())))
        cov = np.linalg.pinv(A[:, kept].T @ A[:, kept]) * chi2 * SHARED_SAMPLES**2
        std[kept] = np.sqrt(np.diag(cov))
    white, _, walk, ramp = np.sqrt(coef)
    # B as the tools report it, the floor of the deviation, but read off the fitted curve
    # (whatever term makes the floor: a flicker floor, or white noise meeting a random walk)
    dense = np.logspace(np.log10(tau[0]), np.log10(tau[-1]), 200)
    dense_basis = np.column_stack(
        [1.0 / dense, np.full_like(dense, BIAS_FACTOR), dense / 3.0, dense**2 / 2.0]
    )
    fitted = np.sqrt(dense_basis @ coef)
    lowest = float(fitted.min())
    return NoiseTerms(
        white=float(white),
        white_std=float(std[0] / (2 * white)) if white > 0 else 0.0,
        bias_instability=float(lowest / np.sqrt(BIAS_FACTOR)),
        bias_instability_tau_s=float(dense[np.argmin(fitted)]),
        random_walk=float(walk),
        random_walk_std=float(std[2] / (2 * walk)) if walk > 0 else 0.0,
        ramp=float(ramp),
        longest_tau_s=float(tau[-1]),
        random_walk_upper=float(np.min(curve.adev * (1 + 2 * curve.rel_std) * np.sqrt(3 / tau))),
    )
