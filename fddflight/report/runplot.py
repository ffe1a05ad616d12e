"""One run's signals, named by what it is (``fddflight plot DIR RUN``, the report's
worst runs).

:func:`run_plot_data` reads a stored trace and recomputes ``r`` and ``theta`` for an
eta (the evidence layer's detector builder, so the curves are those the criteria are
computed from) with its ``J_th``; :func:`draw_run_plot` draws six panels: elevator
command ``u``, rod ``x`` and measurement ``y``; residual ``r``; ``theta`` with the
threshold (and the onset and first alarm); altitude; bank; CAS. :func:`find_run`
resolves RUN as a run id, a run name (:func:`fddflight.scenario.naming.run_name`) or
a unique part of either.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from fddflight.evidence import LabelledEta
from fddflight.evidence.detector import build_detector, fdd_with_eta
from fddflight.report.data import ReportInputError, Results
from fddflight.scenario.naming import run_label, run_name
from fddflight.scenario.timing import onset_row

__all__ = ["RunPlotData", "draw_run_plot", "find_run", "run_plot_data"]

#: the panels (signal columns and y label), top to bottom
PANELS = (
    (("u_deg", "x_deg", "y_deg"), "elevator [deg]"),
    (("r_deg",), "residual r [deg]"),
    (("theta",), "theta [deg]"),
    (("altitude_ft",), "altitude [ft]"),
    (("bank_deg",), "bank [deg]"),
    (("cas_kt",), "CAS [kt]"),
)
_TRACE_COLUMNS = ("t_s", "u_deg", "x_deg", "y_deg", "altitude_ft", "bank_deg", "cas_kt")


@dataclass(frozen=True)
class RunPlotData:
    """What :func:`draw_run_plot` draws for one run and one eta."""

    run_id: str
    name: str
    eta: LabelledEta
    threshold: float
    t_s: np.ndarray
    signals: Mapping[str, np.ndarray]  # u_deg, x_deg, y_deg, r_deg, theta, altitude_ft, ...
    onset_s: float | None
    first_alarm_s: float | None  # first theta >= J_th (at or after the onset for a fault)
    info: Mapping[str, Any] = field(default_factory=dict)

    @property
    def title(self) -> str:
        return f"{self.name}\neta {self.eta.describe()}, J_th {self.threshold:.4g}"


def find_run(results: Results, run: str) -> dict[str, Any]:
    """The ``runs.parquet`` row of RUN: a run id, a run name, or a unique part of one.

    Raises
    ------
    ReportInputError
        No run or several runs match (the message lists some).
    """
    runs = results.runs
    if not len(runs):
        raise ReportInputError(f"{results.root}: no runs")
    rows = runs.to_dict("records")
    names = [run_name(r) for r in rows]
    for key in ("run_id", "name"):
        hits = [
            r
            for r, n in zip(rows, names, strict=True)
            if (r["run_id"] if key == "run_id" else n) == run
        ]
        if len(hits) == 1:
            return hits[0]
    low = run.lower()
    hits = [
        r
        for r, n in zip(rows, names, strict=True)
        if low in str(r["run_id"]).lower() or low in n.lower()
    ]
    if len(hits) == 1:
        return hits[0]
    if not hits:
        raise ReportInputError(
            f"{results.root}: no run {run!r} (a run id or name, or a part of one)"
        )
    shown = ", ".join(repr(run_name(r)) for r in hits[:5])
    more = f" and {len(hits) - 5} more" if len(hits) > 5 else ""
    raise ReportInputError(f"{results.root}: {len(hits)} runs match {run!r}: {shown}{more}")


def run_plot_data(
    results: Results, row: Mapping[str, Any], eta: LabelledEta, threshold: float
) -> RunPlotData:
    """The signals of run ``row`` (a ``runs.parquet`` row) with ``r`` and ``theta``
    recomputed offline for ``eta`` and the alarm for ``threshold``.

    Raises
    ------
    ReportInputError
        The run has no readable trace.
    """
    from fddflight.store import read_verified

    sc = results.scenario
    rid = str(row["run_id"])
    try:  # the store's one reader (per-run file or compacted part); columns it lacks: left out
        table = read_verified(results.root, rid, _TRACE_COLUMNS)
    except (OSError, ValueError) as exc:
        raise ReportInputError(f"{results.root}: run {rid}: no readable trace ({exc})") from None
    if not {"t_s", "u_deg", "y_deg"} <= set(table.column_names):
        raise ReportInputError(f"{results.root}: run {rid}: no readable trace (no u, y or t)")
    sig = {c: np.asarray(table.column(c).to_numpy(), dtype=float) for c in table.column_names}
    dt = float(sc.sim.dt_s)
    fdd = fdd_with_eta(sc.fdd, eta.eta, threshold)
    det = build_detector(fdd, dt)
    r, theta, _ = det.offline(sig["y_deg"], sig["u_deg"])
    sig["r_deg"], sig["theta"] = np.asarray(r), np.asarray(theta)
    t = sig.pop("t_s")
    onset = row.get("fault_onset_s")
    onset_s = (
        None if onset is None or (isinstance(onset, float) and math.isnan(onset)) else float(onset)
    )
    start = 0 if onset_s is None else onset_row(onset_s, dt)
    hits = np.flatnonzero(sig["theta"][start:] >= threshold)
    first = None if not hits.size else float(t[start + hits[0]])
    return RunPlotData(
        rid, run_label(row), eta, float(threshold), t, sig, onset_s, first, dict(row)
    )


def draw_run_plot(data: RunPlotData) -> Any:
    """Six stacked panels sharing the time axis; returns a matplotlib Figure."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10.0, 11.0))  # a fixed layout: constrained layout is slow
    fig.subplots_adjust(left=0.09, right=0.98, top=0.93, bottom=0.05, hspace=0.12)
    axes = fig.subplots(len(PANELS), 1, sharex=True)
    styles = {
        "u_deg": {"color": "tab:blue", "lw": 0.9, "label": "u command"},
        "x_deg": {"color": "tab:orange", "lw": 0.9, "label": "x rod"},
        "y_deg": {"color": "0.3", "lw": 0.6, "ls": ":", "label": "y measured"},
    }
    for ax, (cols, ylabel) in zip(axes, PANELS, strict=True):
        for c in cols:
            if c in data.signals:
                ax.plot(
                    data.t_s, data.signals[c], **styles.get(c, {"color": "tab:blue", "lw": 0.9})
                )
        ax.set_ylabel(ylabel)
        ax.grid(True, lw=0.3, alpha=0.6)
        if data.onset_s is not None:
            ax.axvline(data.onset_s, color="tab:red", lw=0.8, ls="--")
    axes[0].legend(loc="best", fontsize="small")
    th = axes[2]
    theta = data.signals.get("theta")
    if theta is not None and np.nanmax(theta) > 0 and data.threshold > 0:
        # log scale: the crossing of a small J_th stays visible beside a large fault theta
        th.set_yscale("log")
        th.set_ylim(data.threshold / 30.0, max(float(np.nanmax(theta)), data.threshold) * 2.0)
        th.set_ylabel("theta [deg] (log)")
    th.axhline(data.threshold, color="black", lw=1.0, label=f"J_th {data.threshold:.4g}")
    if data.first_alarm_s is not None:
        th.axvline(
            data.first_alarm_s,
            color="tab:green",
            lw=0.9,
            label=f"alarm at {data.first_alarm_s:.2f} s",
        )
    if data.onset_s is not None:
        th.plot([], [], color="tab:red", ls="--", lw=0.8, label=f"fault onset {data.onset_s:g} s")
    th.legend(loc="upper left", fontsize="small")
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(data.title, fontsize="medium")
    return fig


def worst_rows(table: pd.DataFrame) -> list[tuple[str, dict[str, Any]]]:
    """The runs the report plots for one eta, from its per-run results rows: the
    fault-free run that sets J_f, the fault run that sets J_d and the slowest (or a
    missed) fault run; ``(role, row)``, duplicates dropped."""
    free = table[~table["is_fault"]]
    fault = table[table["is_fault"]]
    out: list[tuple[str, dict[str, Any]]] = []
    if len(free):
        out.append(("J_f: worst fault-free", free.loc[free["max_theta"].idxmax()].to_dict()))
    if len(fault):
        out.append(("J_d: least detectable", fault.loc[fault["window_max"].idxmin()].to_dict()))
        t = fault["detection_time_s"].replace(np.inf, 1e300)
        out.append(("C_DT: slowest detection", fault.loc[t.idxmax()].to_dict()))
    seen: set[str] = set()
    uniq = []
    for role, r in out:
        if r["run_id"] in seen:
            continue
        seen.add(r["run_id"])
        uniq.append((role, r))
    return uniq


def plot_run_file(
    results: Results,
    row: Mapping[str, Any],
    eta: LabelledEta,
    threshold: float,
    stem: Path,
    dpi: int = 110,
) -> list[Path]:
    """Draw a run and save it as ``<stem>.png``; returns the paths."""
    from fddflight.report.mapdraw import save_figure

    fig = draw_run_plot(run_plot_data(results, row, eta, threshold))
    return save_figure(fig, stem, ("png",), dpi=dpi)
