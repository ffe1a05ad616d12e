"""Figures of the Monte Carlo estimates: the data in one function, the drawing in another.

- :func:`max_theta_data` / :func:`draw_max_theta`: the fault-free per-run max theta
  as an empirical exceedance curve ``P(max theta > x)`` (log scale), the fitted
  Gumbel and GEV tails, and the threshold ``J_th``;
- :func:`detection_time_data` / :func:`draw_detection_time`: the distribution of
  the detection times of the fault draws (empirical CDF, misses at the top), the
  required detection time and ``t_d``, and the 50/95/99 % quantiles.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats

__all__ = ["detection_time_data", "draw_detection_time", "draw_max_theta", "max_theta_data"]


def _f(v: Any) -> float:
    return float(v) if v is not None else math.nan


def max_theta_data(draws: pd.DataFrame, overall: dict[str, Any]) -> dict[str, Any]:
    """Data of the max-theta figure for one eta.

    Parameters
    ----------
    draws : pandas.DataFrame
        The stage's draws table restricted to one eta (``kind``, ``max_theta``).
    overall : dict
        That eta's ``overall`` estimate record.

    Returns
    -------
    dict
        ``x`` (sorted maxima), ``p_emp`` (Weibull plotting position ``P(M > x_i) =
        rank_desc / (n + 1)``), ``J_th``, ``above`` (maxima ``>= J_th``), ``levels``
        and ``gumbel`` / ``gev`` (fitted survival on ``levels``, None without a fit),
        ``p_at_jth`` (fitted per family at J_th), ``title``.
    """
    x = np.sort(draws.loc[draws["kind"] == "free", "max_theta"].to_numpy(dtype=float))
    n = x.size
    jth = _f(overall["J_th"])
    p_emp = (n - np.arange(n)) / (n + 1.0)
    out: dict[str, Any] = {
        "x": x,
        "p_emp": p_emp,
        "J_th": jth,
        "above": int(np.count_nonzero(x >= jth)),
        "gumbel": None,
        "gev": None,
        "p_at_jth": {},
        "title": f"eta {overall['eta']}: {n} fault-free draws",
    }
    fit = (overall.get("tail") or {}).get("fit")
    if n == 0 or fit is None:
        out["levels"] = np.array([])
        return out
    hi = max(jth, float(x[-1])) * 1.15
    levels = np.linspace(float(x[0]), hi, 200)
    g, v = fit["gumbel"], fit["gev"]
    out["levels"] = levels
    out["gumbel"] = stats.gumbel_r.sf(levels, g["loc"], g["scale"])
    out["gev"] = stats.genextreme.sf(levels, v["c"], v["loc"], v["scale"])
    out["p_at_jth"] = {
        "gumbel": float(stats.gumbel_r.sf(jth, g["loc"], g["scale"])),
        "gev": float(stats.genextreme.sf(jth, v["c"], v["loc"], v["scale"])),
    }
    out["preferred"] = fit["preferred"]
    return out


def draw_max_theta(data: dict[str, Any], ax: Any = None) -> Any:
    """Draw :func:`max_theta_data` (log probability against max theta); the figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = None
    if ax is None:
        fig, ax = plt.subplots(figsize=(6, 4))
    ax.semilogy(data["x"], data["p_emp"], "o", ms=3, color="0.3", label="draws (empirical)")
    floor = 1e-12
    for fam, style in (("gumbel", "-"), ("gev", "--")):
        if data[fam] is not None:
            tag = " (preferred)" if data.get("preferred") == fam else ""
            p = np.maximum(data[fam], floor)
            ax.semilogy(data["levels"], p, style, label=f"{fam} tail{tag}")
    ax.axvline(data["J_th"], color="red", lw=1.5, label=f"J_th = {data['J_th']:.4g}")
    for fam, p in data["p_at_jth"].items():
        if p > floor:
            ax.plot([data["J_th"]], [p], "x", color="red", ms=8)
            ax.annotate(
                f"{fam} {p:.2g}",
                (data["J_th"], p),
                fontsize=7,
                xytext=(4, 4),
                textcoords="offset points",
            )
    ax.set_xlabel("max theta of a fault-free run")
    ax.set_ylabel("P(max theta > x) per run")
    ax.set_title(data["title"] + f", {data['above']} reach J_th", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(True, which="both", alpha=0.3)
    return fig if fig is not None else ax.figure


def detection_time_data(
    draws: pd.DataFrame, overall: dict[str, Any], *, t_d: float, required_s: float
) -> dict[str, Any]:
    """Data of the detection-time figure for one eta.

    Returns
    -------
    dict
        ``t`` (sorted finite detection times), ``cdf`` (fraction of *all* fault draws
        detected by ``t``), ``n``, ``never`` (misses), ``late`` (``> required_s``),
        ``required_s``, ``t_d``, ``quantiles`` (``[(q, estimate, lower, upper)]``),
        ``title``.
    """
    td = draws.loc[draws["kind"] == "fault", "t_det"].to_numpy(dtype=float)
    n = td.size
    fin = np.sort(td[np.isfinite(td)])
    cdf = np.arange(1, fin.size + 1) / max(n, 1)
    qs = [
        (q["q"], _f(q["estimate"]), _f(q["lower"]), _f(q["upper"]))
        for q in overall.get("detection_time") or []
    ]
    return {
        "t": fin,
        "cdf": cdf,
        "n": int(n),
        "never": int(n - fin.size),
        "late": int(np.count_nonzero(td > required_s + 1e-9)),
        "required_s": float(required_s),
        "t_d": float(t_d),
        "quantiles": qs,
        "title": f"eta {overall['eta']}: {n} fault draws",
    }


def draw_detection_time(data: dict[str, Any], ax: Any = None) -> Any:
    """Draw :func:`detection_time_data` (empirical CDF); the figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = None
    if ax is None:
        fig, ax = plt.subplots(figsize=(6, 4))
    if data["t"].size:
        ax.step(np.r_[0.0, data["t"]], np.r_[0.0, data["cdf"]], where="post", label="draws")
    ax.axvline(data["required_s"], color="red", lw=1.5, label=f"required {data['required_s']:g} s")
    ax.axvline(data["t_d"], color="orange", ls=":", label=f"t_d {data['t_d']:g} s")
    for q, est, lo, hi in data["quantiles"]:
        if math.isfinite(est):
            ax.plot([est], [q], "s", color="k", ms=4)
            if math.isfinite(lo) and math.isfinite(hi):
                ax.plot([lo, hi], [q, q], color="k", lw=1)
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("detection time after fault onset [s]")
    ax.set_ylabel("fraction of fault draws detected")
    ax.set_title(
        data["title"] + f", {data['late']} later than required, {data['never']} never",
        fontsize=9,
    )
    ax.legend(fontsize=7, loc="lower right")
    ax.grid(True, alpha=0.3)
    return fig if fig is not None else ax.figure
