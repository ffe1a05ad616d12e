"""Extreme-value fit of block maxima and extrapolated exceedance of a threshold.

The fault-free max theta of a run is a block maximum (the block: one run, or one
flight hour of runs, :func:`block_maxima`). By the Fisher-Tippett-Gnedenko theorem
block maxima of a stationary signal tend to a generalised extreme value (GEV)
distribution; Gumbel is its shape-0 member. When no run of the sample reached the
threshold ``J_th`` the empirical false-alarm rate is 0 and only its upper bound is
known (:mod:`fddflight.stats.binomial`); the fitted tail then says how far out the
threshold lies: ``P(max > J_th)`` per block.

:func:`fit_maxima` fits both families by maximum likelihood (``scipy.stats.gumbel_r``
and ``genextreme``; note scipy's GEV shape ``c`` is minus the usual ``xi``: ``c > 0``
is a bounded upper tail, ``c < 0`` a heavy one) and reports goodness of fit:

- ``ad_pvalue``: Anderson-Darling test of the Gumbel family with the parameters
  re-estimated in every Monte Carlo sample (what ``scipy.stats.goodness_of_fit``
  does; vectorised in :func:`gumbel_ad_test`), so the p-value is honest for fitted
  parameters;
- ``ks_statistic`` / ``ks_pvalue``: Kolmogorov-Smirnov against the fitted
  distribution (p-value optimistic, since the parameters come from the same data);
- ``ppcc``: probability-plot correlation coefficient (1 is a perfect fit);
- ``lr_pvalue``: likelihood-ratio test of Gumbel against GEV (``chi2`` with one
  degree of freedom): small means the shape is not 0 and the GEV tail is preferred.

Exceedance at a level (:func:`exceedance`) is given per block and per hour, with
``m`` blocks per hour: ``P_hour = 1 - (1 - p)^m`` and the rate ``-m ln(1 - p)``.
The Gumbel tail gets a one-sided upper bound by parametric bootstrap (refit on
samples of the fitted law): a statement about the fit's sampling error, not about
whether the family is right, which the goodness of fit addresses.
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy import stats

__all__ = [
    "block_maxima",
    "consistency",
    "exceedance",
    "fit_maxima",
    "gumbel_ad_test",
    "gumbel_mle",
    "tail_summary",
]

#: smallest sample the fits accept
MIN_SAMPLES = 10


def block_maxima(values: npt.ArrayLike, block: int) -> np.ndarray:
    """Maxima of consecutive blocks of ``block`` values (an incomplete last block is dropped).

    Examples
    --------
    >>> block_maxima([1, 5, 2, 2, 9, 0, 4], 3)
    array([5., 9.])
    """
    x = np.asarray(values, dtype=float).ravel()
    block = int(block)
    if block < 1:
        raise ValueError(f"block must be >= 1, got {block}")
    m = x.size // block
    if m == 0:
        raise ValueError(f"{x.size} values make no complete block of {block}")
    return x[: m * block].reshape(m, block).max(axis=1)


def _sample(maxima: npt.ArrayLike) -> np.ndarray:
    x = np.asarray(maxima, dtype=float).ravel()
    if x.size < MIN_SAMPLES:
        raise ValueError(f"need at least {MIN_SAMPLES} maxima to fit a tail, got {x.size}")
    if not np.all(np.isfinite(x)):
        raise ValueError("maxima must be finite")
    if np.ptp(x) <= 0:
        raise ValueError("maxima are all equal: no tail to fit")
    return x


def gumbel_mle(x: npt.ArrayLike, *, iterations: int = 100, tol: float = 1e-12) -> tuple:
    """Maximum-likelihood Gumbel ``(loc, scale)`` of each row of ``x`` (vectorised).

    The scale solves ``b = mean(x) - sum(x w) / sum(w)`` with ``w = exp(-x / b)``
    (Newton: the derivative of the weighted mean in ``b`` is ``var_w(x) / b^2``), the
    location is ``-b ln(mean(exp(-x / b)))``; rows are standardised first and
    exponentials shifted by the row minimum, so any units work. The same MLE as
    ``scipy.stats.gumbel_r.fit``, for thousands of samples at once (the bootstraps).

    Returns
    -------
    (loc, scale)
        Arrays of shape ``x.shape[:-1]`` (floats for a 1-d ``x``).
    """
    a = np.asarray(x, dtype=float)
    one = a.ndim == 1
    a = np.atleast_2d(a)
    mu0 = a.mean(axis=-1, keepdims=True)
    sd0 = a.std(axis=-1, keepdims=True)
    sd0 = np.where(sd0 > 0, sd0, 1.0)
    z = (a - mu0) / sd0
    zmin = z.min(axis=-1, keepdims=True)
    zs = z - zmin  # >= 0: exp(-zs / b) <= 1
    b = np.full(z.shape[:-1] + (1,), math.sqrt(6.0) / math.pi)
    mean = zs.mean(axis=-1, keepdims=True)
    for _ in range(iterations):
        w = np.exp(-zs / b)
        sw = w.sum(axis=-1, keepdims=True)
        m1 = (zs * w).sum(axis=-1, keepdims=True) / sw
        var = (zs * zs * w).sum(axis=-1, keepdims=True) / sw - m1 * m1
        g = b - mean + m1
        step = g / (1.0 + var / (b * b))
        b = np.maximum(b - step, 0.5 * b)  # Newton, never more than halving
        if np.all(np.abs(step) <= tol * b):
            break
    w = np.exp(-zs / b)
    loc = zmin - b * np.log(w.mean(axis=-1, keepdims=True))
    loc = (mu0 + sd0 * loc)[..., 0]
    scale = (sd0 * b)[..., 0]
    if one:
        return float(loc[0]), float(scale[0])
    return loc, scale


def _gumbel_ad(x: np.ndarray, loc: Any, scale: Any) -> np.ndarray:
    """Anderson-Darling statistic of each row of ``x`` against Gumbel(loc, scale)."""
    xs = np.sort(np.atleast_2d(x), axis=-1)
    n = xs.shape[-1]
    s = (xs - np.reshape(loc, (-1, 1))) / np.reshape(scale, (-1, 1))
    log_f = -np.exp(-s)  # ln F
    log_sf = np.log(-np.expm1(log_f))  # ln (1 - F)
    i = np.arange(1, n + 1)
    return -n - np.sum((2 * i - 1) * (log_f + log_sf[:, ::-1]), axis=-1) / n


def gumbel_ad_test(
    x: npt.ArrayLike, n_mc: int = 499, seed: int | np.random.Generator | None = 0
) -> tuple[float, float]:
    """Anderson-Darling test of the Gumbel family with estimated parameters.

    The statistic's null distribution comes from ``n_mc`` samples of the fitted law,
    each refitted (as ``scipy.stats.goodness_of_fit`` does, vectorised here);
    p-value ``(1 + #{A_sim >= A_obs}) / (n_mc + 1)``.

    Returns
    -------
    (statistic, pvalue)
    """
    a = np.asarray(x, dtype=float).ravel()
    loc, scale = gumbel_mle(a)
    stat = float(_gumbel_ad(a, loc, scale)[0])
    rng = np.random.default_rng(seed)
    sims = stats.gumbel_r.rvs(loc, scale, size=(int(n_mc), a.size), random_state=rng)
    ls, ss = gumbel_mle(sims)
    null = _gumbel_ad(sims, ls, ss)
    return stat, float((1 + np.count_nonzero(null >= stat)) / (int(n_mc) + 1))


def _ppcc(x: np.ndarray, dist: Any, params: tuple[float, ...]) -> float:
    (_, _), (_, _, r) = stats.probplot(x, sparams=params[:-2], dist=dist, fit=True)
    return float(r)


def fit_maxima(
    maxima: npt.ArrayLike,
    *,
    n_mc: int = 499,
    seed: int | np.random.Generator | None = 0,
) -> dict[str, Any]:
    """Fit Gumbel and GEV laws to block maxima and report goodness of fit.

    Parameters
    ----------
    maxima : array_like
        Block maxima (at least :data:`MIN_SAMPLES`, finite, not all equal).
    n_mc : int
        Monte Carlo samples of the Anderson-Darling test.
    seed : int or numpy.random.Generator
        For the Anderson-Darling test.

    Returns
    -------
    dict
        ``n``, ``gumbel``: ``{loc, scale, loglik, ad_statistic, ad_pvalue,
        ks_statistic, ks_pvalue, ppcc}``, ``gev``: ``{c, loc, scale, loglik,
        ks_statistic, ks_pvalue, ppcc}``, ``lr_statistic``, ``lr_pvalue``,
        ``gev_regular`` (``|c| < 1``, where the GEV likelihood is regular) and
        ``preferred``: ``"gev"`` when the likelihood ratio rejects Gumbel at 5 %, the
        GEV is regular and its KS distance is not larger; ``"gumbel"`` otherwise.
    """
    x = _sample(maxima)
    rng = np.random.default_rng(seed)
    loc, scale = gumbel_mle(x)
    ll_g = float(np.sum(stats.gumbel_r.logpdf(x, loc, scale)))
    ks_g = stats.kstest(x, stats.gumbel_r(loc, scale).cdf)
    ad_stat, ad_p = gumbel_ad_test(x, n_mc, rng)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        c, gloc, gscale = (float(v) for v in stats.genextreme.fit(x, 0.0, loc=loc, scale=scale))
    ll_gev = float(np.sum(stats.genextreme.logpdf(x, c, gloc, gscale)))
    if not math.isfinite(ll_gev) or ll_gev < ll_g:  # the optimiser may stop short of c = 0
        c, gloc, gscale, ll_gev = 0.0, loc, scale, ll_g
    ks_v = stats.kstest(x, stats.genextreme(c, gloc, gscale).cdf)
    lr = max(0.0, 2.0 * (ll_gev - ll_g))
    lr_p = float(stats.chi2.sf(lr, 1))
    # the GEV likelihood is irregular for |c| >= 1 (and unbounded on tied samples): a
    # better likelihood there is no better tail; prefer GEV only when it also fits the
    # sample's distribution better
    gev_ok = abs(c) < 1.0 and ks_v.statistic <= ks_g.statistic
    return {
        "n": int(x.size),
        "gumbel": {
            "loc": loc,
            "scale": scale,
            "loglik": ll_g,
            "ad_statistic": ad_stat,
            "ad_pvalue": ad_p,
            "ks_statistic": float(ks_g.statistic),
            "ks_pvalue": float(ks_g.pvalue),
            "ppcc": _ppcc(x, stats.gumbel_r, (loc, scale)),
        },
        "gev": {
            "c": c,
            "loc": gloc,
            "scale": gscale,
            "loglik": ll_gev,
            "ks_statistic": float(ks_v.statistic),
            "ks_pvalue": float(ks_v.pvalue),
            "ppcc": _ppcc(x, stats.genextreme, (c, gloc, gscale)),
        },
        "lr_statistic": lr,
        "lr_pvalue": lr_p,
        "gev_regular": bool(abs(c) < 1.0),
        "preferred": "gev" if lr_p < 0.05 and gev_ok else "gumbel",
    }


def _per_hour(p: float, blocks_per_hour: float) -> tuple[float, float]:
    if p >= 1.0:
        return 1.0, math.inf
    rate = -blocks_per_hour * math.log1p(-p)
    return -math.expm1(-rate), rate


def exceedance(
    fit: dict[str, Any],
    level: float,
    blocks_per_hour: float,
    *,
    confidence: float = 0.95,
    n_boot: int = 300,
    seed: int | np.random.Generator | None = 0,
) -> dict[str, Any]:
    """``P(block max > level)`` per block and per hour from a :func:`fit_maxima` result.

    Parameters
    ----------
    fit : dict
        From :func:`fit_maxima`.
    level : float
        The threshold ``J_th``.
    blocks_per_hour : float
        Blocks per flight hour (per-run maxima of 60 s runs: 60).
    confidence : float
        Of the Gumbel parametric-bootstrap upper bound.
    n_boot : int
        Bootstrap samples (0: no bound).
    seed : int or numpy.random.Generator

    Returns
    -------
    dict
        Per family (``gumbel``, ``gev``): ``p_block``, ``p_hour``, ``rate_per_hour``;
        ``gumbel`` also ``p_block_upper`` and ``rate_per_hour_upper``; and
        ``preferred`` (copied from the fit).
    """
    level = float(level)
    m = float(blocks_per_hour)
    if not (m > 0 and math.isfinite(m)):
        raise ValueError(f"blocks_per_hour must be positive, got {blocks_per_hour!r}")
    g, v = fit["gumbel"], fit["gev"]
    out: dict[str, Any] = {"level": level, "blocks_per_hour": m, "preferred": fit["preferred"]}
    p_g = float(stats.gumbel_r.sf(level, g["loc"], g["scale"]))
    p_v = float(stats.genextreme.sf(level, v["c"], v["loc"], v["scale"]))
    for name, p in (("gumbel", p_g), ("gev", p_v)):
        ph, rate = _per_hour(p, m)
        out[name] = {"p_block": p, "p_hour": ph, "rate_per_hour": rate}
    if v["c"] > 0:  # bounded tail: say where it ends
        out["gev"]["upper_endpoint"] = v["loc"] + v["scale"] / v["c"]
    if n_boot > 0:
        rng = np.random.default_rng(seed)
        n = int(fit["n"])
        sims = stats.gumbel_r.rvs(g["loc"], g["scale"], size=(int(n_boot), n), random_state=rng)
        lb, sb = gumbel_mle(sims)
        ps = stats.gumbel_r.sf(level, lb, sb)
        p_up = float(np.quantile(ps, float(confidence), method="inverted_cdf"))
        _, rate_up = _per_hour(p_up, m)
        out["gumbel"].update(
            p_block_upper=p_up, rate_per_hour_upper=rate_up, confidence=float(confidence)
        )
    return out


def tail_summary(
    maxima: npt.ArrayLike,
    level: float,
    blocks_per_hour: float,
    *,
    confidence: float = 0.95,
    seed: int | np.random.Generator | None = 0,
    n_mc: int = 499,
    n_boot: int = 300,
) -> dict[str, Any]:
    """:func:`fit_maxima` and :func:`exceedance` at ``level`` in one JSON-able record.

    Also ``observed``: how many maxima reach the level (``>= level``: the decision
    rule ``theta >= J_th`` of eq. 9), and per family :func:`consistency` of the
    fitted probability with that count. Fewer than :data:`MIN_SAMPLES` maxima, or all
    equal, give ``{"error": why}`` instead of a fit.
    """
    rng = np.random.default_rng(seed)
    x = np.asarray(maxima, dtype=float).ravel()
    out: dict[str, Any] = {"n": int(x.size), "observed": int(np.count_nonzero(x >= level))}
    try:
        fit = fit_maxima(x, n_mc=n_mc, seed=rng)
    except ValueError as exc:
        out["error"] = str(exc)
        return out
    out["fit"] = fit
    ex = exceedance(fit, level, blocks_per_hour, confidence=confidence, n_boot=n_boot, seed=rng)
    for fam in ("gumbel", "gev"):
        ex[fam].update(consistency(out["observed"], x.size, ex[fam]["p_block"]))
    out["exceedance"] = ex
    return out


def consistency(observed: int, n: int, p: float) -> dict[str, float]:
    """Does a fitted exceedance probability agree with the count seen in the sample?

    ``expected = n p``; ``p_low = P(K <= observed)`` and ``p_high = P(K >= observed)``
    for ``K ~ Binomial(n, p)``. A tail that predicts many exceedances where none were
    seen (``p_low`` small) is contradicted by the very sample it was fitted to.

    Examples
    --------
    >>> c = consistency(0, 100, 0.05)        # 5 expected, none seen
    >>> round(c["expected"], 3), round(c["p_low"], 4)
    (5.0, 0.0059)
    """
    return {
        "expected": float(n * p),
        "p_low": float(stats.binom.cdf(observed, n, p)),
        "p_high": float(stats.binom.sf(observed - 1, n, p)),
    }
