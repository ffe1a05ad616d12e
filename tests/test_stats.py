"""fddflight.stats against known binomial cases, analytic Poisson bounds and synthetic tails."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats as st

from fddflight.stats import (
    block_maxima,
    clopper_pearson,
    exceedance,
    fit_maxima,
    missed_detection,
    poisson_rate_bounds,
    proportion,
    quantile_upper_bound,
    rate_per_hour,
    tail_summary,
    time_quantiles,
)

# --------------------------------------------------------------------------- Clopper-Pearson

#: published exact intervals, R 4.x ``binom.test(x, n)$conf.int`` (two-sided, 95 %):
#: binom.test(3, 10): 0.06673951 0.65245285 (the brief's check value);
#: binom.test(682, 925) (R's own ?binom.test example, Mendel's peas):
#: 0.7076683 0.7654066; binom.test(0, 10): 0.0000000 0.3084971;
#: binom.test(10, 10): 0.6915029 1.0000000 (the last two are also the closed forms
#: 1 - 0.025^(1/10) and 0.025^(1/10))
PUBLISHED = [
    (3, 10, 0.06673951, 0.65245285),
    (682, 925, 0.7076683, 0.7654066),
    (0, 10, 0.0, 0.3084971),
    (10, 10, 0.6915029, 1.0),
]


@pytest.mark.parametrize(("k", "n", "lo", "hi"), PUBLISHED)
def test_clopper_pearson_matches_published_r_values(k, n, lo, hi):
    got_lo, got_hi = clopper_pearson(k, n, 0.95)
    assert got_lo == pytest.approx(lo, abs=5e-8)
    assert got_hi == pytest.approx(hi, abs=5e-8)


@pytest.mark.parametrize("n", [1, 7, 59, 300, 10_000])
def test_zero_of_n_and_n_of_n_closed_forms(n):
    a = 0.05
    lo, hi = clopper_pearson(0, n, 0.95)
    assert lo == 0.0
    assert hi == pytest.approx(1 - (a / 2) ** (1 / n), rel=1e-12)
    lo, hi = clopper_pearson(n, n, 0.95)
    assert hi == 1.0
    assert lo == pytest.approx((a / 2) ** (1 / n), rel=1e-12)
    # one-sided: 1 - a^(1/n) (rule of three: ~3/n for large n)
    _, up = clopper_pearson(0, n, 0.95, "upper")
    assert up == pytest.approx(1 - a ** (1 / n), rel=1e-12)
    lo1, hi1 = clopper_pearson(n, n, 0.95, "lower")
    assert lo1 == pytest.approx(a ** (1 / n), rel=1e-12) and hi1 == 1.0
    if n >= 300:
        assert up * n == pytest.approx(-math.log(a), rel=0.01)


def test_exact_interval_covers_at_least_its_confidence():
    # coverage of the two-sided 90 % interval, computed exactly over k ~ Bin(n, p)
    n = 25
    k = np.arange(n + 1)
    lo, hi = clopper_pearson(k, n, 0.90)
    for p in np.linspace(0.001, 0.999, 199):
        cover = st.binom.pmf(k[(lo <= p) & (p <= hi)], n, p).sum()
        assert cover >= 0.90 - 1e-12, p
    _, up = clopper_pearson(k, n, 0.90, "upper")
    for p in np.linspace(0.001, 0.999, 199):
        assert st.binom.pmf(k[p <= up], n, p).sum() >= 0.90 - 1e-12


def test_arrays_broadcast_and_bad_counts_raise():
    lo, hi = clopper_pearson([0, 3, 10], 10)
    assert lo.shape == hi.shape == (3,)
    assert hi[1] == pytest.approx(0.65245285, abs=5e-8)
    for k, n in ((11, 10), (-1, 10), (0, 0), (1.5, 10)):
        with pytest.raises(ValueError):
            clopper_pearson(k, n)
    with pytest.raises(ValueError, match="confidence"):
        clopper_pearson(1, 10, 1.0)


def test_proportion_record():
    p = proportion(3, 10, 0.95)
    assert p["estimate"] == 0.3
    assert (p["lower"], p["upper"]) == pytest.approx((0.06673951, 0.65245285), abs=5e-8)
    # one-sided 95 % upper bound = two-sided 90 % upper end
    assert p["upper_one_sided"] == pytest.approx(clopper_pearson(3, 10, 0.90)[1], rel=1e-12)


# --------------------------------------------------------------------------- Poisson, per hour


def test_poisson_bounds_are_garwood_chi2():
    # zero events: upper = -ln(1 - c) / T exactly (chi2 with 2 dof is exponential)
    _, hi = poisson_rate_bounds(0, 10.0, 0.95, "upper")
    assert hi == pytest.approx(-math.log(0.05) / 10.0, rel=1e-12)
    # k events: Garwood's interval, and its relation to the gamma quantiles
    lo, hi = poisson_rate_bounds(4, 2.0, 0.95)
    assert lo == pytest.approx(st.gamma.ppf(0.025, 4) / 2.0, rel=1e-10)
    assert hi == pytest.approx(st.gamma.ppf(0.975, 5) / 2.0, rel=1e-10)
    with pytest.raises(ValueError):
        poisson_rate_bounds(1, 0.0)


def test_rate_per_hour_zero_alarms_and_conversion():
    r = rate_per_hour(0, 1200, run_hours=1 / 60, confidence=0.95)
    assert r["rate_per_hour"] == 0.0
    assert r["exposure_hours"] == pytest.approx(20.0)
    # p_U = 1 - 0.05^(1/n); lambda_U = -ln(1 - p_U)/T = -ln(0.05)/(n T), equal to Poisson's
    assert r["rate_per_hour_upper"] == pytest.approx(-math.log(0.05) / 20.0, rel=1e-9)
    assert r["poisson_rate_per_hour_upper"] == pytest.approx(r["rate_per_hour_upper"], rel=1e-9)
    r = rate_per_hour(6, 60, run_hours=0.5)
    assert r["rate_per_hour"] == pytest.approx(-math.log(0.9) / 0.5)
    assert rate_per_hour(5, 5, run_hours=1.0)["rate_per_hour"] == math.inf


# --------------------------------------------------------------------------- tails

LOC, SCALE = 1.0, 0.2


def gumbel_quantile(q: float) -> float:
    return LOC - SCALE * math.log(-math.log(q))


def test_gumbel_fit_recovers_a_known_quantile():
    # 2000 maxima of Gumbel(1, 0.2); the 0.999 quantile is 2.3815. The MLE quantile's
    # standard deviation is scale * sqrt((1.1087 + 0.514 y + 0.6079 y^2) / n) = 0.026
    # (y = 6.907; Kotz & Nadarajah 2000, eq. 2.19), so a tolerance of 0.08 is 3 sd.
    x = st.gumbel_r.rvs(LOC, SCALE, size=2000, random_state=np.random.default_rng(42))
    fit = fit_maxima(x, n_mc=199, seed=1)
    g = fit["gumbel"]
    q999 = st.gumbel_r.ppf(0.999, g["loc"], g["scale"])
    assert q999 == pytest.approx(gumbel_quantile(0.999), abs=0.08)
    # the law is Gumbel: no test rejects it, the GEV shape is near 0
    assert g["ad_pvalue"] > 0.05 and g["ppcc"] > 0.99
    assert abs(fit["gev"]["c"]) < 0.05
    # exceedance beyond every sample value: true p = 1e-4 at the 0.9999 quantile
    level = gumbel_quantile(0.9999)
    assert np.max(x) < level
    ex = exceedance(fit, level, blocks_per_hour=60, n_boot=200, seed=3)
    p = ex["gumbel"]["p_block"]
    assert 0.5e-4 < p < 2e-4
    assert ex["gumbel"]["p_block_upper"] > p
    assert ex["gumbel"]["rate_per_hour"] == pytest.approx(-60 * math.log1p(-p), rel=1e-12)
    assert ex["gumbel"]["p_hour"] == pytest.approx(1 - (1 - p) ** 60, rel=1e-9)


def test_fit_flags_a_non_gumbel_tail():
    # maxima of a bounded law (uniform): GEV shape c > 0 (Weibull type), Gumbel rejected
    x = np.random.default_rng(5).uniform(0, 1, size=(400, 20)).max(axis=1)
    fit = fit_maxima(x, n_mc=199, seed=2)
    assert fit["gev"]["c"] > 0.3
    assert fit["lr_pvalue"] < 0.01 and fit["preferred"] == "gev"
    assert fit["gumbel"]["ad_pvalue"] < 0.05
    ex = exceedance(fit, 1.2, 60, n_boot=0)
    assert ex["gev"]["p_block"] == 0.0 and ex["gev"]["upper_endpoint"] < 1.2


def test_tail_summary_reports_why_it_cannot_fit_and_counts_observed():
    assert "error" in tail_summary(np.ones(30), 2.0, 60)
    assert "error" in tail_summary(np.arange(5.0), 2.0, 60)
    s = tail_summary(np.arange(20.0), 18.0, 60, n_boot=10, n_mc=50)
    assert s["observed"] == 2 and "fit" in s


def test_block_maxima():
    assert block_maxima([1, 5, 2, 2, 9, 0, 4], 3).tolist() == [5.0, 9.0]
    with pytest.raises(ValueError):
        block_maxima([1, 2], 3)


# --------------------------------------------------------------------------- quantiles


def test_time_quantiles_bootstrap_reproducible_and_sane():
    rng = np.random.default_rng(0)
    t = rng.exponential(1.0, size=400)
    a = time_quantiles(t, seed=7, n_resamples=500)
    b = time_quantiles(t, seed=7, n_resamples=500)
    c = time_quantiles(t, seed=8, n_resamples=500)
    assert a == b
    assert a != c
    for row, q in zip(a, (0.5, 0.95, 0.99), strict=True):
        # exponential(1): quantile -ln(1 - q), density there 1 - q; the sample quantile's
        # asymptotic sd is sqrt(q (1 - q) / n) / (1 - q)
        true, sd = -math.log(1 - q), math.sqrt(q * (1 - q) / t.size) / (1 - q)
        assert row["lower"] <= row["estimate"] <= row["upper"]
        assert abs(row["estimate"] - true) < 4 * sd
        if q < 0.99:  # the bootstrap of the 99 % quantile of 400 values is lumpy
            assert 0.5 < (row["upper"] - row["lower"]) / (2 * 1.96 * sd) < 2.0
        assert row["estimate"] == np.quantile(t, q, method="inverted_cdf")
    # a Generator works as a seed too, and gives its own stream
    assert time_quantiles(t, seed=np.random.default_rng(7), n_resamples=500) == a


def test_time_quantiles_with_misses_are_inf_not_nan():
    t = np.r_[np.linspace(0.5, 2.0, 90), np.full(10, np.inf)]
    rows = time_quantiles(t, n_resamples=300)
    assert rows[0]["estimate"] == pytest.approx(np.median(t[:90]), abs=0.1)
    assert rows[1]["estimate"] == math.inf  # 10 % missed: the 95 % quantile is a miss
    assert not any(math.isnan(v) for r in rows for v in r.values())


def test_quantile_upper_bound_is_exact_order_statistic():
    x = np.arange(1.0, 101.0)
    # k: smallest with P(Bin(100, 0.5) <= k - 1) >= 0.95  ->  k = 59
    assert quantile_upper_bound(x, 0.5, 0.95) == 59.0
    assert st.binom.cdf(57, 100, 0.5) < 0.95 <= st.binom.cdf(58, 100, 0.5)
    assert quantile_upper_bound(np.arange(58.0), 0.95) == math.inf


def test_missed_detection_counts_late_and_never():
    t = np.r_[np.full(8, 1.0), 5.0 + 1e-12, 7.0, np.inf]
    m = missed_detection(t, t_d=5.0)
    assert (m["k"], m["n"], m["never"]) == (2, 11, 1)
    assert m["upper_one_sided"] == pytest.approx(clopper_pearson(2, 11, 0.95, "upper")[1])
    assert missed_detection(np.ones(59), 5.0)["upper_one_sided"] == pytest.approx(
        1 - 0.05 ** (1 / 59)
    )


@pytest.mark.parametrize("name", ["binomial", "extremes", "quantiles"])
def test_docstring_examples(name: str) -> None:
    import doctest
    import importlib

    result = doctest.testmod(importlib.import_module(f"fddflight.stats.{name}"))
    assert result.attempted > 0 and result.failed == 0


def test_vectorised_gumbel_mle_and_ad_match_scipy():
    from fddflight.stats.extremes import gumbel_ad_test, gumbel_mle

    rng = np.random.default_rng(11)
    samples = [
        st.gumbel_r.rvs(3.0, 0.05, size=50, random_state=rng),
        st.gumbel_r.rvs(-2.0, 40.0, size=400, random_state=rng),
        rng.uniform(0, 1, size=(60, 10)).max(axis=1),  # not Gumbel at all
    ]
    for x in samples:
        loc, scale = gumbel_mle(x)
        ref_loc, ref_scale = st.gumbel_r.fit(x)
        assert loc == pytest.approx(ref_loc, rel=1e-7, abs=1e-9 * abs(ref_scale))
        assert scale == pytest.approx(ref_scale, rel=1e-7)
        ref = st.goodness_of_fit(
            st.gumbel_r, x, statistic="ad", n_mc_samples=999, rng=np.random.default_rng(0)
        )
        stat, p = gumbel_ad_test(x, n_mc=999, seed=0)
        assert stat == pytest.approx(ref.statistic, rel=1e-6)
        # same null distribution, other random samples: p-values agree to Monte Carlo error
        assert abs(p - ref.pvalue) < 4 * math.sqrt(max(ref.pvalue * (1 - ref.pvalue), 1e-3) / 999)
    locs, scales = gumbel_mle(np.stack(samples[:1] * 3))
    assert locs.shape == scales.shape == (3,) and np.ptp(locs) == 0.0


def test_consistency_of_a_tail_with_the_observed_count():
    from fddflight.stats.extremes import consistency

    c = consistency(0, 100, 0.05)
    assert c["expected"] == pytest.approx(5.0)
    assert c["p_low"] == pytest.approx(0.95**100, rel=1e-12)  # P(K = 0)
    assert c["p_high"] == 1.0
    c = consistency(3, 10, 0.3)
    assert c["p_low"] + c["p_high"] == pytest.approx(1 + st.binom.pmf(3, 10, 0.3))
    s = tail_summary(np.arange(20.0), 18.0, 60, n_boot=10, n_mc=50)
    g = s["exceedance"]["gumbel"]
    assert g["expected"] == pytest.approx(20 * g["p_block"])
