"""The tunings of a results folder side by side (the report's "Tunings" section).

:func:`comparison_table` computes the data (one column per eta, the nominal first,
then every tuned eta in :func:`fddflight.evidence.discover_etas` order, so the default
tuning's and every named tuning's answers stand next to each other); the HTML module
renders it. Grid criteria are the report's own evaluations (the evidence layer's
per-run metrics); ``C_LF`` comes from the tuning file; the continuous-envelope values
from ``worstcase/table2.csv`` when the worst case ran for that eta.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from fddflight.report.data import EtaEvaluation, Results

__all__ = ["COMPARISON_ROWS", "comparison_table"]

#: the rows of the comparison, in order
COMPARISON_ROWS = (
    "tuning",
    "problem",
    "alpha;beta;gamma",
    "a [1/s]",
    "C_RB (grid)",
    "C_DT (grid) [s]",
    "J_th",
    "false alarms (grid)",
    "missed (grid)",
    "C_LF",
    "feasible",
    "C_RB (continuous)",
    "C_DT (continuous) [s]",
    "source",
)


def _num(x: Any) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return math.nan
    return v


def _table2_row(results: Results, labels: Sequence[str]) -> dict[str, Any] | None:
    t2 = results.table2
    if t2 is None or "eta" not in t2.columns:
        return None
    names = t2["eta"].astype(str)
    for lab in labels:
        hit = t2[names == lab]
        if len(hit):
            return hit.iloc[0].to_dict()
    return None


def comparison_table(results: Results, evals: Sequence[EtaEvaluation]) -> pd.DataFrame:
    """One column per evaluated eta (its label), one row per :data:`COMPARISON_ROWS`.

    Values are numbers (NaN: not known) or text; ``C_DT`` is ``inf`` when a fault run
    is missed. An empty frame when nothing was evaluated.
    """
    cols: dict[str, list[Any]] = {}
    for ev in evals:
        c = ev.choice
        crit = dict(c.tuning or {})
        doc = results.tuning.get(c.label) or {}
        t2 = _table2_row(results, c.labels)
        n_false = int(np.count_nonzero(np.asarray(ev.free_max) >= ev.J_th))
        n_missed = int(np.count_nonzero(~np.isfinite(ev.detection_times)))
        feasible = doc.get("feasible")
        values = {
            "tuning": "-" if c.label == "nominal" else (c.tuning_name or "default"),
            "problem": c.problem,
            "alpha;beta;gamma": c.text(),
            "a [1/s]": math.nan if c.a is None else c.a,
            "C_RB (grid)": ev.C_RB,
            "C_DT (grid) [s]": ev.C_DT,
            "J_th": ev.J_th,
            "false alarms (grid)": n_false,
            "missed (grid)": n_missed,
            "C_LF": _num(crit.get("C_LF")),
            "feasible": "-" if feasible is None else ("yes" if feasible else "no"),
            "C_RB (continuous)": math.nan if t2 is None else _num(t2.get("C_RB_cont")),
            "C_DT (continuous) [s]": math.nan if t2 is None else _num(t2.get("C_DT_cont")),
            "source": c.source,
        }
        cols[" = ".join(c.labels)] = [values[r] for r in COMPARISON_ROWS]
    if not cols:
        return pd.DataFrame()
    df = pd.DataFrame(cols, index=list(COMPARISON_ROWS), dtype=object)
    df.index.name = "criterion"
    return df.reset_index()
