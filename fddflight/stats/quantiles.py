"""Detection-time quantiles with bootstrap intervals, and missed detection within t_d.

A detection time is ``inf`` for a run whose theta never reaches ``J_th``. Quantiles
are therefore order statistics (numpy's ``method="inverted_cdf"``: the smallest
sample value whose empirical CDF reaches ``q``), never interpolations, so a
quantile that falls on a missed run is ``inf`` rather than ``nan``.

Intervals are bootstrap percentile intervals (``scipy.stats.bootstrap``, method
``percentile``, which is valid with ``inf`` values where BCa is not). For a high
quantile of a small sample the bootstrap interval is optimistic (it cannot go past
the sample maximum); :func:`quantile_upper_bound` gives the exact distribution-free
one-sided bound (an order statistic chosen with the binomial law), ``inf`` when the
sample is too small to bound the quantile at all (for the 95 % quantile at 95 %
confidence: fewer than 59 runs).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy import stats

from fddflight.stats.binomial import proportion

__all__ = ["missed_detection", "quantile_upper_bound", "time_quantiles"]

#: a detection time within this of t_d counts as inside the window (float noise of n dt)
T_D_TOL = 1e-9


def _q(x: np.ndarray, q: float, axis: int = -1) -> np.ndarray:
    return np.quantile(x, q, axis=axis, method="inverted_cdf")


def quantile_upper_bound(values: npt.ArrayLike, q: float, confidence: float = 0.95) -> float:
    """Exact distribution-free one-sided upper confidence bound of the ``q`` quantile.

    The ``k``-th order statistic ``x_(k)`` bounds the quantile from above with
    confidence ``P(Binomial(n, q) < k)``; the smallest ``k`` reaching ``confidence``
    is used. ``inf`` when even ``k = n`` does not (``q^n > 1 - confidence``).

    Examples
    --------
    >>> quantile_upper_bound(range(1, 60), 0.95), quantile_upper_bound(range(1, 59), 0.95)
    (59.0, inf)
    """
    x = np.sort(np.asarray(values, dtype=float).ravel())
    n = x.size
    if n == 0:
        raise ValueError("no values")
    ks = np.arange(1, n + 1)
    cover = stats.binom.cdf(ks - 1, n, float(q))  # P(Bin(n, q) <= k - 1)
    ok = np.flatnonzero(cover >= float(confidence))
    return float(x[ok[0]]) if ok.size else math.inf


def time_quantiles(
    times: npt.ArrayLike,
    qs: Sequence[float] = (0.5, 0.95, 0.99),
    *,
    confidence: float = 0.95,
    n_resamples: int = 2000,
    seed: int | np.random.Generator | None = 0,
) -> list[dict[str, Any]]:
    """Quantiles of detection times with bootstrap percentile intervals.

    Parameters
    ----------
    times : array_like
        Detection times [s], ``inf`` for a miss.
    qs : sequence of float
        Quantile levels in (0, 1).
    confidence : float
        Of the two-sided bootstrap intervals and the one-sided exact bound.
    n_resamples : int
        Bootstrap resamples.
    seed : int or numpy.random.Generator
        The same seed gives the same intervals.

    Returns
    -------
    list of dict
        One per level: ``q, estimate, lower, upper`` (bootstrap) and ``upper_exact``
        (:func:`quantile_upper_bound`); ``inf`` where a miss is reached.
    """
    x = np.asarray(times, dtype=float).ravel()
    if x.size == 0:
        raise ValueError("no detection times")
    if np.any(np.isnan(x)):
        raise ValueError("detection times must not be NaN (a miss is inf)")
    rng = np.random.default_rng(seed)
    out = []
    for q in qs:
        q = float(q)
        if not 0.0 < q < 1.0:
            raise ValueError(f"quantile level must be in (0, 1), got {q}")
        est = float(_q(x, q))
        if np.unique(x).size > 1:
            with np.errstate(invalid="ignore"):
                res = stats.bootstrap(
                    (x,),
                    lambda s, axis=-1, q=q: _q(s, q, axis),
                    vectorized=True,
                    n_resamples=int(n_resamples),
                    confidence_level=float(confidence),
                    method="percentile",
                    rng=rng,
                )
            lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
        else:  # one value, or all equal: the bootstrap distribution is a point
            lo = hi = est
        out.append(
            {
                "q": q,
                "estimate": est,
                "lower": lo,
                "upper": hi,
                "upper_exact": quantile_upper_bound(x, q, confidence),
            }
        )
    return out


def missed_detection(times: npt.ArrayLike, t_d: float, confidence: float = 0.95) -> dict[str, Any]:
    """Probability that a fault is not detected within ``t_d`` of onset, with exact bounds.

    A run counts as missed when its detection time exceeds ``t_d`` (``inf``: never
    detected). Returns :func:`fddflight.stats.binomial.proportion` of the misses plus
    ``t_d`` and ``never`` (runs never detected at all).
    """
    x = np.asarray(times, dtype=float).ravel()
    if x.size == 0:
        raise ValueError("no detection times")
    late = x > float(t_d) + T_D_TOL
    out = proportion(int(np.count_nonzero(late)), x.size, confidence)
    out.update(t_d=float(t_d), never=int(np.count_nonzero(np.isinf(x))))
    return out
