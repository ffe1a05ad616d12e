"""Exact binomial and Poisson confidence bounds, and rates per flight hour.

Plain functions on counts (numpy arrays broadcast), no state. Bounds are exact
(Clopper-Pearson 1934 for a binomial proportion, Garwood 1936 for a Poisson mean):
they hold at *at least* the stated confidence for every true value, which is what a
safety case needs; they are conservative, never anti-conservative as the normal
(Wald) approximation is near 0 and 1.

Rates per flight hour: the unit of a Monte Carlo verification is a run (one flight of
``T`` hours). Alarms inside a run are not independent (one gust gives a burst), runs
are. So the primary estimate is the per-run false-alarm probability ``p`` with its
Clopper-Pearson bound, converted to a rate with the constant-hazard relation

    p = 1 - exp(-lambda T)   <=>   lambda = -ln(1 - p) / T

(:func:`rate_per_hour`): the rate of a Poisson alarm process that gives per-run alarm
probability ``p``. The map is increasing, so a bound on ``p`` is a bound on
``lambda`` at the same confidence, and it counts alarmed runs, not alarms, which
makes it immune to bursts. :func:`poisson_rate_bounds` (a count of events in a total
exposure, via chi-square quantiles) is given for comparison; for few events in many
runs the two agree (0 of n at 95 %: ``-ln(0.05)/(n T) = 2.996/(n T)`` against
``chi2(0.95, 2)/2/(n T) = 2.996/(n T)``).
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
from scipy import stats

__all__ = [
    "clopper_pearson",
    "poisson_rate_bounds",
    "proportion",
    "rate_per_hour",
]

Alternative = Literal["two-sided", "upper", "lower"]


def _confidence(confidence: float) -> float:
    c = float(confidence)
    if not (math.isfinite(c) and 0.0 < c < 1.0):
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    return c


def _counts(k: npt.ArrayLike, n: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    k_arr = np.asarray(k)
    n_arr = np.asarray(n)
    for name, arr in (("k", k_arr), ("n", n_arr)):
        if arr.dtype.kind not in "iu" and not np.all(np.mod(arr, 1) == 0):
            raise ValueError(f"{name} must be whole numbers, got {arr!r}")
    k_arr, n_arr = np.broadcast_arrays(k_arr.astype(float), n_arr.astype(float))
    if np.any(n_arr < 1) or np.any(k_arr < 0) or np.any(k_arr > n_arr):
        raise ValueError("need 0 <= k <= n and n >= 1")
    return k_arr, n_arr


def clopper_pearson(
    k: npt.ArrayLike,
    n: npt.ArrayLike,
    confidence: float = 0.95,
    alternative: Alternative = "two-sided",
) -> tuple[np.ndarray | float, np.ndarray | float]:
    """Exact (Clopper-Pearson) confidence interval of a binomial proportion ``k/n``.

    With ``a = 1 - confidence`` the two-sided interval is
    ``[B(a/2; k, n-k+1), B(1-a/2; k+1, n-k)]``, ``B`` the beta quantile; the lower end
    is 0 when ``k = 0`` and the upper end 1 when ``k = n``. ``"upper"`` gives the
    one-sided bound ``[0, B(1-a; k+1, n-k)]`` (``1 - a**(1/n)`` for ``k = 0``, the
    "rule of three" ``~3/n`` at 95 %); ``"lower"`` gives ``[B(a; k, n-k+1), 1]``.

    Parameters
    ----------
    k, n : int or array_like of int
        Events and trials, ``0 <= k <= n``, ``n >= 1`` (broadcast together).
    confidence : float
        Confidence level in (0, 1).
    alternative : {"two-sided", "upper", "lower"}

    Returns
    -------
    (lower, upper)
        Floats for scalar input, arrays otherwise.

    Examples
    --------
    >>> lo, hi = clopper_pearson(3, 10)          # R: binom.test(3, 10)
    >>> round(float(lo), 8), round(float(hi), 8)
    (0.06673951, 0.65245285)
    """
    c = _confidence(confidence)
    scalar = np.ndim(k) == 0 and np.ndim(n) == 0
    kk, nn = _counts(k, n)
    a = 1.0 - c
    if alternative == "two-sided":
        a_lo = a_hi = a / 2.0
    elif alternative == "upper":
        a_lo, a_hi = 0.0, a
    elif alternative == "lower":
        a_lo, a_hi = a, 0.0
    else:
        raise ValueError(f"alternative must be two-sided, upper or lower, got {alternative!r}")
    with np.errstate(invalid="ignore", divide="ignore"):
        if a_lo > 0.0:
            lo = np.where(kk > 0, stats.beta.ppf(a_lo, np.maximum(kk, 1), nn - kk + 1), 0.0)
        else:
            lo = np.zeros_like(kk)
        if a_hi > 0.0:
            hi = np.where(kk < nn, stats.beta.ppf(1.0 - a_hi, kk + 1, np.maximum(nn - kk, 1)), 1.0)
        else:
            hi = np.ones_like(kk)
    if scalar:
        return float(lo), float(hi)
    return lo, hi


def proportion(k: int, n: int, confidence: float = 0.95) -> dict[str, Any]:
    """Estimate and exact bounds of a proportion, as one JSON-able record.

    Returns
    -------
    dict
        ``k, n, confidence, estimate`` (``k/n``), ``lower, upper`` (two-sided
        Clopper-Pearson) and ``upper_one_sided`` (the one-sided bound a requirement
        ``p <= p_max`` is gated on).
    """
    k, n = int(k), int(n)
    lo, hi = clopper_pearson(k, n, confidence)
    _, up1 = clopper_pearson(k, n, confidence, "upper")
    return {
        "k": k,
        "n": n,
        "confidence": float(confidence),
        "estimate": k / n,
        "lower": float(lo),
        "upper": float(hi),
        "upper_one_sided": float(up1),
    }


def poisson_rate_bounds(
    count: npt.ArrayLike,
    exposure: npt.ArrayLike,
    confidence: float = 0.95,
    alternative: Alternative = "two-sided",
) -> tuple[np.ndarray | float, np.ndarray | float]:
    """Exact (Garwood) bounds of a Poisson rate: ``count`` events in ``exposure``.

    ``lower = chi2(a/2; 2k) / (2 E)`` (0 for ``k = 0``), ``upper = chi2(1 - a/2;
    2k + 2) / (2 E)``; one-sided with ``a`` in place of ``a/2``. The rate is in
    events per unit of ``exposure`` (hours: per flight hour).

    Examples
    --------
    >>> lo, hi = poisson_rate_bounds(0, 1.0, 0.95, "upper")     # -ln(0.05)
    >>> round(float(hi), 6)
    2.995732
    """
    c = _confidence(confidence)
    scalar = np.ndim(count) == 0 and np.ndim(exposure) == 0
    k = np.asarray(count, dtype=float)
    e = np.asarray(exposure, dtype=float)
    if np.any(k < 0) or np.any(np.mod(k, 1) != 0):
        raise ValueError(f"count must be whole numbers >= 0, got {count!r}")
    if np.any(~(e > 0)) or np.any(~np.isfinite(e)):
        raise ValueError(f"exposure must be positive and finite, got {exposure!r}")
    k, e = np.broadcast_arrays(k, e)
    a = 1.0 - c
    a_lo, a_hi = {"two-sided": (a / 2, a / 2), "upper": (0.0, a), "lower": (a, 0.0)}[alternative]
    with np.errstate(invalid="ignore", divide="ignore"):
        if a_lo > 0:
            lo = np.where(k > 0, stats.chi2.ppf(a_lo, 2 * np.maximum(k, 1)) / (2 * e), 0.0)
        else:
            lo = np.zeros_like(k)
        hi = stats.chi2.ppf(1 - a_hi, 2 * k + 2) / (2 * e) if a_hi > 0 else np.full_like(k, np.inf)
    if scalar:
        return float(lo), float(hi)
    return lo, hi


def _per_hour(p: float, run_hours: float) -> float:
    if p >= 1.0:
        return math.inf
    return -math.log1p(-p) / run_hours


def rate_per_hour(k: int, n: int, run_hours: float, confidence: float = 0.95) -> dict[str, Any]:
    """False alarms per flight hour from ``k`` alarmed runs of ``n``, each ``run_hours`` long.

    The per-run probability and its one-sided Clopper-Pearson upper bound are mapped
    through ``lambda = -ln(1 - p) / T`` (see the module docstring: the rate of a
    constant-hazard alarm process with that per-run probability; exact, not an
    approximation, under that model). The Poisson bound on ``k`` events in ``n T``
    hours is added for comparison.

    Parameters
    ----------
    k : int
        Runs with at least one alarm.
    n : int
        Runs.
    run_hours : float
        Exposure of one run [h] (a 60 s run: 1/60).
    confidence : float

    Returns
    -------
    dict
        ``k, n, run_hours, exposure_hours`` (``n T``), ``confidence``,
        ``per_run`` (:func:`proportion`), ``rate_per_hour`` (point estimate),
        ``rate_per_hour_upper`` (from the one-sided per-run bound: the gated value),
        ``poisson_rate_per_hour_upper`` and ``method``.

    Examples
    --------
    >>> r = rate_per_hour(0, 600, run_hours=1 / 60)
    >>> round(r["rate_per_hour_upper"], 4), round(r["poisson_rate_per_hour_upper"], 4)
    (0.2996, 0.2996)
    """
    t = float(run_hours)
    if not (math.isfinite(t) and t > 0):
        raise ValueError(f"run_hours must be positive and finite, got {run_hours!r}")
    per_run = proportion(k, n, confidence)
    _, pois_up = poisson_rate_bounds(int(k), int(n) * t, confidence, "upper")
    return {
        "k": int(k),
        "n": int(n),
        "run_hours": t,
        "exposure_hours": int(n) * t,
        "confidence": float(confidence),
        "per_run": per_run,
        "rate_per_hour": _per_hour(per_run["estimate"], t),
        "rate_per_hour_upper": _per_hour(per_run["upper_one_sided"], t),
        "poisson_rate_per_hour_upper": float(pois_up),
        "method": "one-sided Clopper-Pearson bound on the per-run alarm probability p, "
        "lambda = -ln(1 - p) / T_run",
    }
