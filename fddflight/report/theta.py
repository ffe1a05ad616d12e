"""theta plots and the Pareto front.

- :func:`theta_plot_data` picks runs of a :class:`fddflight.fdd.TraceSet` for one
  ``eta`` (by default the fault-free run attaining ``J_f``, the fault run attaining
  ``J_d``, the slowest and the fastest detected fault run) and returns their
  ``theta(t)`` with the ``J_f``, ``J_d`` and ``J_th`` lines;
  :func:`draw_theta_plot` draws them (fault-free runs over the whole run, fault
  runs around the onset).
- :func:`pareto_data` normalises ``tuning/pareto.csv`` (C_RB against C_DT, and
  C_LF when present) and marks the non-dominated points; :func:`draw_pareto`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from fddflight.scenario.naming import run_name

__all__ = [
    "ThetaPlotData",
    "ThetaSeries",
    "draw_pareto",
    "draw_theta_plot",
    "pareto_data",
    "theta_plot_data",
]


@dataclass(frozen=True)
class ThetaSeries:
    """theta of one run.

    Attributes
    ----------
    run_id, role : str
        The run and why it is shown (``"J_f: worst fault-free"``, ...).
    is_fault : bool
    t_s, theta : numpy.ndarray
        Time [s] and theta over the run's valid rows.
    onset_s : float or None
        Fault onset t_f (fault runs).
    detection_time_s : float or None
        Time from onset to the first ``theta >= J_th`` (inf: missed; None: fault-free).
    max_theta : float
        Max over the run (fault-free) or over the window ``[t_f, t_f + t_d]`` (fault).
    """

    run_id: str
    role: str
    is_fault: bool
    t_s: np.ndarray
    theta: np.ndarray
    onset_s: float | None
    detection_time_s: float | None
    max_theta: float
    name: str = ""  # the run by what it is (fddflight.scenario.naming.run_name)

    @property
    def shown(self) -> str:
        return self.name or self.run_id


@dataclass(frozen=True)
class ThetaPlotData:
    """What :func:`draw_theta_plot` draws: the series and the horizontal lines."""

    series: tuple[ThetaSeries, ...]
    lines: Mapping[str, float]  # J_f, J_d, J_th
    t_d_s: float
    title: str = ""
    extra: Mapping[str, Any] = field(default_factory=dict)

    @property
    def free(self) -> list[ThetaSeries]:
        return [s for s in self.series if not s.is_fault]

    @property
    def fault(self) -> list[ThetaSeries]:
        return [s for s in self.series if s.is_fault]


def _default_rows(criteria: Any, detection_times: np.ndarray, n_free: int) -> list[tuple[int, str]]:
    rows = [(int(criteria.worst_free), "J_f: worst fault-free")]
    rows.append((int(criteria.worst_fault), "J_d: least theta in the window"))
    times = np.asarray(detection_times, dtype=float)
    if times.size:
        slow = int(np.argmax(times))  # the first missed one if any
        rows.append((n_free + slow, "missed" if not math.isfinite(times[slow]) else "slowest"))
        finite = np.flatnonzero(np.isfinite(times))
        if finite.size:
            fast = int(finite[np.argmin(times[finite])])
            rows.append((n_free + fast, "fastest"))
    merged: dict[int, str] = {}  # one series per run; its roles joined
    for row, role in rows:
        merged[row] = f"{merged[row]}; {role}" if row in merged else role
    return list(merged.items())


def theta_plot_data(
    trace_set: Any,
    criteria: Any,
    metrics: Any,
    rows: Sequence[int] | None = None,
    *,
    title: str = "",
) -> ThetaPlotData:
    """theta of chosen runs for ``criteria.eta`` with the J_f, J_d and J_th lines.

    Parameters
    ----------
    trace_set : fddflight.fdd.TraceSet
        The runs (``criteria`` was evaluated on it).
    criteria : fddflight.fdd.Criteria
        From :func:`fddflight.evidence.criteria_of`; gives ``eta``, ``t_d``, ``J_f``,
        ``J_d`` and the runs attaining them.
    metrics : fddflight.evidence.RunMetrics
        The per-run metrics the criteria were built on: the threshold drawn and each
        shown run's max theta, window max and detection time come from here (the
        numbers of the tables), only the curves are recomputed.
    rows : sequence of int, optional
        Trace-set rows to show; default: the worst fault-free run (J_f), the fault
        run attaining J_d, the slowest (or a missed) and the fastest fault run.
    title : str
        Plot title.
    """
    thr = float(metrics.threshold)
    n_free = trace_set.n_free
    times = np.asarray(metrics.detection_time[n_free:], dtype=float)
    chosen = (
        _default_rows(criteria, times, n_free)
        if rows is None
        else [(int(r), "chosen") for r in rows]
    )
    idx = [r for r, _ in chosen]
    nar = criteria.eta.narendra(trace_set.dt)
    abs_r = trace_set.abs_residual(criteria.eta.a)[idx]
    theta = nar.evaluate(abs_r)
    series = []
    for k, (row, role) in enumerate(chosen):
        n = int(trace_set.lengths[row])
        onset_row = int(trace_set.onset[row])
        th = theta[k, :n].copy()
        t = np.arange(n) * trace_set.dt
        rid = trace_set.run_ids[row]
        lab = dict(trace_set.labels[row]) if trace_set.labels is not None else {}
        name = run_name({**lab, "run_id": rid})
        if onset_row >= 0:
            det, win = float(metrics.detection_time[row]), float(metrics.window_max[row])
            series.append(
                ThetaSeries(rid, role, True, t, th, onset_row * trace_set.dt, det, win, name)
            )
        else:
            mx = float(metrics.max_theta[row])
            series.append(ThetaSeries(rid, role, False, t, th, None, None, mx, name))
    lines = {"J_f": float(criteria.J_f), "J_d": float(criteria.J_d), "J_th": thr}
    return ThetaPlotData(tuple(series), lines, float(criteria.t_d), title)


LINE_STYLES = {
    "J_f": {"color": "tab:orange", "ls": "--"},
    "J_d": {"color": "tab:purple", "ls": "-."},
    "J_th": {"color": "black", "ls": "-"},
}


def _hlines(ax: Any, lines: Mapping[str, float]) -> None:
    for name, value in lines.items():
        if math.isfinite(value):
            ax.axhline(value, lw=1.0, label=f"{name} = {value:.4g}", **LINE_STYLES.get(name, {}))


def draw_theta_plot(data: ThetaPlotData) -> Any:
    """Two panels: fault-free runs (whole run) and fault runs (around the onset)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10.5, 7.2), layout="constrained")
    ax_free, ax_fault = fig.subplots(2, 1)
    colors = ["tab:red", "tab:blue", "tab:green", "tab:brown", "tab:olive", "tab:gray"]
    for i, s in enumerate(data.free):
        ax_free.plot(
            s.t_s,
            s.theta,
            lw=0.8,
            color=colors[i % len(colors)],
            label=f"{s.role}: {s.shown} (max {s.max_theta:.4g})",
        )
    _hlines(ax_free, data.lines)
    ax_free.set_title("fault-free runs", fontsize="medium")
    ax_free.set_xlabel("t [s]")
    ax_free.set_ylabel("theta [deg]")
    top = max(
        [data.lines.get("J_th", 0.0), data.lines.get("J_f", 0.0)]
        + [s.max_theta for s in data.free]
        + [0.0]
    )
    if top > 0 and math.isfinite(top):
        ax_free.set_ylim(0, 1.6 * top)  # room for the legend above the curves
    lo_t, hi_t = math.inf, -math.inf
    for i, s in enumerate(data.fault):
        c = colors[(i + 1) % len(colors)]
        det = s.detection_time_s
        det_txt = "missed" if det is None or not math.isfinite(det) else f"t_det {det:.2f} s"
        ax_fault.plot(s.t_s, s.theta, lw=0.9, color=c, label=f"{s.role}: {s.shown} ({det_txt})")
        if s.onset_s is not None:
            ax_fault.axvline(s.onset_s, color=c, lw=0.8, ls=":")
            lo_t = min(lo_t, s.onset_s - 2.0)
            span = data.t_d_s if det is None or not math.isfinite(det) else max(data.t_d_s, det)
            hi_t = max(hi_t, s.onset_s + span + 2.0)
            if det is not None and math.isfinite(det):
                k = int(round((s.onset_s + det) / (s.t_s[1] - s.t_s[0]))) if len(s.t_s) > 1 else 0
                k = min(k, len(s.theta) - 1)
                ax_fault.plot([s.t_s[k]], [s.theta[k]], "o", color=c, ms=5)
    _hlines(ax_fault, data.lines)
    if math.isfinite(lo_t):
        ax_fault.set_xlim(max(0.0, lo_t), hi_t)
    ref = max(v for v in (*data.lines.values(), 0.0) if math.isfinite(v))
    if ref > 0:
        ax_fault.set_ylim(0, 3.0 * ref)
    ax_fault.set_title(
        "fault runs (dotted: fault onset; dot: detection; theta clipped at 3x the largest line)",
        fontsize="medium",
    )
    ax_fault.set_xlabel("t [s]")
    ax_fault.set_ylabel("theta [deg]")
    for ax in (ax_free, ax_fault):
        ax.grid(True, lw=0.3, alpha=0.6)
        ax.legend(fontsize="x-small", loc="upper left")
    if data.title:
        fig.suptitle(data.title, fontsize="medium")
    return fig


# --------------------------------------------------------------------------- Pareto


def _find(df: pd.DataFrame, name: str) -> str | None:
    for c in df.columns:
        if str(c).lower() == name.lower():
            return str(c)
    for c in df.columns:  # e.g. "C_DT_s", "c_rb (grid)"
        if str(c).lower().startswith(name.lower()):
            return str(c)
    return None


def pareto_data(df: pd.DataFrame) -> pd.DataFrame:
    """``tuning/pareto.csv`` with columns ``C_RB``, ``C_DT`` (and ``C_LF``, ``alpha``,
    ``beta``, ``gamma``, ``a`` when present, matched case-insensitively) and
    ``front``: True for the points no other finite point beats in both C_RB and
    C_DT (minimising both). Sorted by C_RB.
    """
    crb, cdt = _find(df, "C_RB"), _find(df, "C_DT")
    if crb is None or cdt is None:
        raise ValueError("pareto table needs C_RB and C_DT columns")
    out = pd.DataFrame(
        {
            "C_RB": pd.to_numeric(df[crb], errors="coerce"),
            "C_DT": pd.to_numeric(df[cdt], errors="coerce"),
        }
    )
    for name in ("C_LF", "alpha", "beta", "gamma", "a"):
        col = _find(df, name) if name.startswith("C_") else (name if name in df.columns else None)
        if col is not None:
            out[name] = pd.to_numeric(df[col], errors="coerce")
    x = out["C_RB"].to_numpy(dtype=float)
    y = out["C_DT"].to_numpy(dtype=float)
    ok = np.isfinite(x) & np.isfinite(y)
    front = np.zeros(len(out), dtype=bool)
    for i in np.flatnonzero(ok):
        dominated = ok & (x <= x[i]) & (y <= y[i]) & ((x < x[i]) | (y < y[i]))
        front[i] = not dominated.any()
    out["front"] = front
    return out.sort_values(["C_RB", "C_DT"], kind="stable").reset_index(drop=True)


def draw_pareto(
    data: pd.DataFrame,
    *,
    required_cdt_s: float | None = None,
    marked: Mapping[str, tuple[float, float]] | None = None,
    title: str = "",
) -> Any:
    """C_DT against C_RB: every point (grey), the front (line), C_RB = 1, the
    required detection time, and ``marked`` points (``{label: (C_RB, C_DT)}``)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.0, 4.8), layout="constrained")
    ax = fig.subplots()
    finite = data[np.isfinite(data["C_RB"]) & np.isfinite(data["C_DT"])]
    ax.scatter(finite["C_RB"], finite["C_DT"], s=10, color="0.65", label="evaluated")
    fr = finite[finite["front"]].sort_values("C_RB")
    ax.plot(fr["C_RB"], fr["C_DT"], "o-", color="tab:blue", ms=4, lw=1.2, label="Pareto front")
    ax.axvline(1.0, color="tab:red", lw=1.0, ls="--", label="C_RB = 1")
    if required_cdt_s is not None:
        ax.axhline(
            required_cdt_s,
            color="tab:green",
            lw=1.0,
            ls="--",
            label=f"required C_DT = {required_cdt_s:g} s",
        )
    for label, (x, y) in (marked or {}).items():
        if math.isfinite(x) and math.isfinite(y):
            ax.plot([x], [y], "*", ms=12, color="tab:orange", mec="black", mew=0.5)
            ax.annotate(label, (x, y), textcoords="offset points", xytext=(6, 6), fontsize="small")
    ax.set_xlabel("C_RB = J_f / J_d [-]")
    ax.set_ylabel("C_DT [s]")
    ax.grid(True, lw=0.3, alpha=0.6)
    ax.legend(fontsize="small")
    if title:
        ax.set_title(title, fontsize="medium")
    return fig
