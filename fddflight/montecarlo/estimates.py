"""Estimates with bounds from a table of Monte Carlo draws (pure: a table in, records out).

The input is the long table of the stage (one row per draw and eta, see
:func:`estimate`); the output one record per (eta, group), where the groups are the
whole sample (``overall``), each flight condition (``point``), each disturbance
(``disturbance``), each maneuver (``maneuver``; a fault draw counts under the
maneuver its fault is flown with) and each case (``case``: maneuver x disturbance, or
fault x disturbance). Per record:

- false alarms: fault-free draws whose max theta reaches ``J_th``, the per-run
  probability with exact bounds and the rate per flight hour
  (:func:`fddflight.stats.rate_per_hour`; exposure: the run length);
- the tail: Gumbel/GEV fit of the fault-free per-run max theta, its goodness of fit,
  and the extrapolated probability and rate at ``J_th``
  (:func:`fddflight.stats.tail_summary`; one block = one run). Pooling draws of
  different maneuvers (and points) fits a mixture: the goodness of fit says whether
  that is acceptable, and the per-point groups show the spread. The ``overall``
  record adds ``tail_by_case``: the per-case fits (homogeneous strata) combined with
  their draw weights, which is the better estimate for a mixed sample;
- missed detection within ``t_d`` (:func:`fddflight.stats.missed_detection`), late
  detection (after ``requirements.detection_time_s``), and the detection-time
  quantiles 50/95/99 % with bootstrap intervals (:func:`fddflight.stats.time_quantiles`).

Every random number (Anderson-Darling Monte Carlo, bootstraps) comes from a seed
derived from the scenario seed, the eta and the group, so the estimates are the same
whatever the number of workers that flew the draws.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats

from fddflight.execution.expand import derive_seed
from fddflight.scenario import ENVELOPE_AXES
from fddflight.stats import (
    missed_detection,
    proportion,
    rate_per_hour,
    tail_summary,
    time_quantiles,
)

__all__ = ["QUANTILES", "Settings", "estimate", "flat_rows"]

#: detection-time quantile levels reported
QUANTILES = (0.5, 0.95, 0.99)
#: Monte Carlo samples of the Anderson-Darling test and bootstrap refits of the tail bound
AD_SAMPLES = 199
TAIL_BOOT = 200


@dataclass(frozen=True)
class Settings:
    """What the estimates need besides the draws.

    Attributes
    ----------
    confidence : float
    run_hours : float
        Length of one run [h] (the exposure of one fault-free draw).
    t_d : float
        Detection window [s] of the missed-detection probability.
    detection_time_s : float
        Required detection time [s].
    bootstrap_resamples : int
    seed : int
        Scenario seed (every stats seed derives from it).
    """

    confidence: float
    run_hours: float
    t_d: float
    detection_time_s: float
    bootstrap_resamples: int
    seed: int


def _finite(v: Any) -> Any:
    """JSON-safe: inf/nan become strings the reader maps back (``"inf"``)."""
    if isinstance(v, float) and not math.isfinite(v):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_finite(x) for x in v]
    if isinstance(v, np.floating | np.integer):
        return _finite(v.item())
    return v


def _groups(df: pd.DataFrame) -> list[tuple[str, str, pd.DataFrame]]:
    out = [("overall", "all", df)]
    for p_i, sub in df.groupby("point_index", sort=True):
        out.append(("point", str(int(p_i)), sub))
    for d_id, sub in df.groupby("disturbance_id", sort=True):
        out.append(("disturbance", str(d_id), sub))
    for m_id, sub in df.groupby("maneuver_id", sort=True):
        out.append(("maneuver", str(m_id), sub))
    if "case" in df.columns:
        for c_id, sub in df.groupby("case", sort=True):
            out.append(("case", str(c_id), sub))
    return out


def _per_hour(p: float, run_hours: float) -> tuple[float, float]:
    if p >= 1.0:
        return 1.0, math.inf
    rate = -math.log1p(-p) / run_hours
    return -math.expm1(-rate), rate


def _preferred_p(rec: dict[str, Any]) -> float:
    ex = rec["tail"]["exceedance"]
    return float(ex[ex["preferred"]]["p_block"])


def _tail_by_case(records: list[dict[str, Any]], s: Settings) -> dict[str, Any] | None:
    """The stratified tail: the case fits' exceedance at J_th, weighted by their draws.

    Each fault-free case (maneuver x disturbance) is a stratum of the sample design in
    which only the flight condition and the random draw vary; the pooled sample is a
    mixture of them, whose exceedance is the draw-weighted mean of the strata's. So
    this estimate fits homogeneous samples, where one fit to the pooled maxima fits a
    mixture. Cases that could not be fitted are counted, not guessed.
    """
    cases = [r for r in records if r["group"] == "case" and r["fault_free_draws"] > 0]
    if not cases:
        return None
    fitted = [r for r in cases if (r.get("tail") or {}).get("exceedance")]
    out: dict[str, Any] = {"cases": len(cases), "fitted": len(fitted)}
    if not fitted:
        return out
    counts = np.array([r["fault_free_draws"] for r in fitted], dtype=float)
    weights = counts / counts.sum()
    observed = sum(int(r["tail"]["observed"]) for r in fitted)
    out["observed"] = observed
    for fam in ("preferred", "gumbel", "gev"):
        if fam == "preferred":
            ps = np.array([_preferred_p(r) for r in fitted])
        else:
            ps = np.array([r["tail"]["exceedance"][fam]["p_block"] for r in fitted], dtype=float)
        p = math.fsum(weights * ps)  # exactly rounded: no BLAS, whose sum order is the CPU's
        p_hour, rate = _per_hour(p, s.run_hours)
        # exceedances the fits predict in the sample against those seen (Poisson
        # approximation of the sum of the cases' binomials)
        expected = math.fsum(counts * ps)
        out[fam] = {
            "p_run": p,
            "p_hour": p_hour,
            "rate_per_hour": rate,
            "expected_in_sample": expected,
            "p_low": float(stats.poisson.cdf(observed, expected)),
        }
    worst = max(fitted, key=_preferred_p)
    ex = worst["tail"]["exceedance"]
    out["worst"] = {
        "case": worst["key"],
        "family": ex["preferred"],
        "p_run": _preferred_p(worst),
        "rate_per_hour": ex[ex["preferred"]]["rate_per_hour"],
    }
    return out


def _group_record(
    sub: pd.DataFrame, label: str, jth: float, group: str, key: str, s: Settings
) -> dict[str, Any]:
    seed = derive_seed(s.seed, f"montecarlo-stats:{label}:{group}:{key}")
    rng = np.random.default_rng(seed)
    free = sub[sub["kind"] == "free"]
    fault = sub[sub["kind"] == "fault"]
    rec: dict[str, Any] = {"eta": label, "group": group, "key": key, "J_th": jth}
    if group == "point" and len(sub):
        rec["point"] = {ax: float(sub[ax].iloc[0]) for ax in ENVELOPE_AXES}
    mt = free["max_theta"].to_numpy(dtype=float)
    rec["fault_free_draws"] = int(mt.size)
    if mt.size:
        alarms = int(np.count_nonzero(mt >= jth))
        rec["false_alarm"] = rate_per_hour(alarms, mt.size, s.run_hours, s.confidence)
        rec["max_theta"] = {"max": float(mt.max()), "median": float(np.median(mt))}
        rec["tail"] = tail_summary(
            mt,
            jth,
            1.0 / s.run_hours,
            confidence=s.confidence,
            seed=rng,
            n_mc=AD_SAMPLES,
            n_boot=TAIL_BOOT,
        )
    td = fault["t_det"].to_numpy(dtype=float)
    rec["fault_draws"] = int(td.size)
    if td.size:
        rec["missed"] = missed_detection(td, s.t_d, s.confidence)
        late = int(np.count_nonzero(td > s.detection_time_s + 1e-9))
        rec["late"] = proportion(late, td.size, s.confidence) | {"limit_s": s.detection_time_s}
        rec["detection_time"] = time_quantiles(
            td,
            QUANTILES,
            confidence=s.confidence,
            n_resamples=s.bootstrap_resamples,
            seed=rng,
        )
    return rec


def estimate(
    draws: pd.DataFrame, jth: Mapping[str, float], settings: Settings
) -> list[dict[str, Any]]:
    """Estimates per eta and group from the draws table.

    Parameters
    ----------
    draws : pandas.DataFrame
        One row per ok draw and eta: ``eta``, ``kind`` (``free`` / ``fault``),
        ``point_index``, the envelope axes, ``disturbance_id``, ``maneuver_id``,
        ``max_theta`` and, for
        fault draws, ``t_det`` (``inf`` when never detected).
    jth : mapping
        ``J_th`` per eta label (the etas estimated, in this order).
    settings : Settings

    Returns
    -------
    list of dict
        JSON-safe records (``inf`` as the string ``"inf"``), eta by eta, groups in
        the order overall, points, disturbances, maneuvers, cases.
    """
    out = []
    for label, thr in jth.items():
        df = draws[draws["eta"] == label]
        recs = [
            _group_record(sub, label, float(thr), group, key, settings)
            for group, key, sub in _groups(df)
        ]
        strat = _tail_by_case(recs, settings)
        if strat is not None:
            recs[0]["tail_by_case"] = strat
        out += [_finite(r) for r in recs]
    return out


def _num(v: Any) -> float:
    if isinstance(v, str):
        return float(v)
    return math.nan if v is None else float(v)


def flat_rows(records: list[dict[str, Any]]) -> pd.DataFrame:
    """One row per record with the headline numbers (the CSV / Parquet table)."""
    rows = []
    for r in records:
        row: dict[str, Any] = {"eta": r["eta"], "group": r["group"], "key": r["key"]}
        row.update({ax: (r.get("point") or {}).get(ax, math.nan) for ax in ENVELOPE_AXES})
        row["J_th"] = _num(r["J_th"])
        row["fault_free_draws"] = r["fault_free_draws"]
        fa = r.get("false_alarm") or {}
        pr = fa.get("per_run") or {}
        row["false_alarm_runs"] = pr.get("k")
        row["p_false_alarm"] = _num(pr.get("estimate"))
        row["p_false_alarm_upper"] = _num(pr.get("upper_one_sided"))
        row["false_alarm_per_hour"] = _num(fa.get("rate_per_hour"))
        row["false_alarm_per_hour_upper"] = _num(fa.get("rate_per_hour_upper"))
        row["max_theta_max"] = _num((r.get("max_theta") or {}).get("max"))
        tail = r.get("tail") or {}
        fit = tail.get("fit") or {}
        ex = tail.get("exceedance") or {}
        row["tail_preferred"] = fit.get("preferred")
        row["gumbel_ad_pvalue"] = _num((fit.get("gumbel") or {}).get("ad_pvalue"))
        row["gev_c"] = _num((fit.get("gev") or {}).get("c"))
        row["gumbel_vs_gev_lr_pvalue"] = _num(fit.get("lr_pvalue"))
        for fam in ("gumbel", "gev"):
            e = ex.get(fam) or {}
            row[f"tail_{fam}_p_run"] = _num(e.get("p_block"))
            row[f"tail_{fam}_per_hour"] = _num(e.get("rate_per_hour"))
        row["tail_gumbel_per_hour_upper"] = _num(
            (ex.get("gumbel") or {}).get("rate_per_hour_upper")
        )
        strat = r.get("tail_by_case") or {}
        row["tail_by_case_per_hour"] = _num((strat.get("preferred") or {}).get("rate_per_hour"))
        row["tail_worst_case"] = (strat.get("worst") or {}).get("case")
        row["tail_by_case_expected"] = _num(
            (strat.get("preferred") or {}).get("expected_in_sample")
        )
        row["tail_by_case_p_low"] = _num((strat.get("preferred") or {}).get("p_low"))
        row["fault_draws"] = r["fault_draws"]
        m = r.get("missed") or {}
        row["missed"] = m.get("k")
        row["p_missed"] = _num(m.get("estimate"))
        row["p_missed_upper"] = _num(m.get("upper_one_sided"))
        late = r.get("late") or {}
        row["late"] = late.get("k")
        row["p_late_upper"] = _num(late.get("upper_one_sided"))
        for q in r.get("detection_time") or []:
            tag = f"t{round(100 * q['q'])}"
            row[f"{tag}_s"] = _num(q["estimate"])
            row[f"{tag}_lower_s"] = _num(q["lower"])
            row[f"{tag}_upper_s"] = _num(q["upper"])
            row[f"{tag}_upper_exact_s"] = _num(q["upper_exact"])
        rows.append(row)
    return pd.DataFrame(rows)
