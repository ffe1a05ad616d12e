"""The Monte Carlo stage's one door to the evidence layer: stored traces -> per-run
metrics, in the shape the stage's estimates read.

Everything the stage reads about stored runs and etas goes through these functions,
which delegate to :mod:`fddflight.evidence` (:func:`~fddflight.evidence.load_traces`,
:func:`~fddflight.evidence.run_metrics`, :func:`~fddflight.evidence.discover_etas`), so
the draws are judged by the rules and the computation of Table 1 and Table 2.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from fddflight.evidence import (
    EvidenceError,
    ExcludedRun,
    LabelledEta,
    Traces,
    discover_etas,
    load_traces,
    scenario_of_results,
)
from fddflight.evidence import run_metrics as _eta_metrics
from fddflight.scenario import Scenario
from fddflight.store import Location

__all__ = [
    "EvidenceError",
    "ExcludedRun",
    "LabelledEta",
    "etas_of",
    "grid_thresholds",
    "load_runs",
    "metrics_of_runs",
    "run_metrics",
    "scenario_of",
]


def scenario_of(root: str | Location) -> Scenario:
    """The scenario a campaign folder was run with (refused if made by another plant)."""
    return scenario_of_results(root)


def etas_of(scenario: Scenario, root: str | Location) -> list[LabelledEta]:
    """The folder's etas in the one order of :func:`fddflight.evidence.discover_etas`."""
    return discover_etas(root, scenario)


def load_runs(root: str | Location, run_ids: Iterable[str], scenario: Scenario) -> Traces:
    """The usable runs among ``run_ids`` of the store at ``root``; the others reported."""
    return load_traces(root, scenario, run_ids=list(run_ids))


def run_metrics(
    loaded: Traces,
    etas: Sequence[LabelledEta],
    jth: Mapping[str, float],
    scenario: Scenario,
) -> dict[str, dict[str, dict[str, float]]]:
    """``{run_id: {eta label: metrics}}``: ``max_theta``; fault runs also
    ``window_max`` and ``t_det`` (detection time with the eta's ``jth``, ``inf`` when
    never detected; NaN when no ``jth`` is given)."""
    ts = loaded.trace_set
    t_d = float(scenario.requirements.t_d_s)
    out: dict[str, dict[str, dict[str, float]]] = {rid: {} for rid in ts.run_ids}
    for spec in etas:
        thr = jth.get(spec.label)
        m = _eta_metrics(ts, spec.eta, t_d, threshold=math.inf if thr is None else thr)
        for i, rid in enumerate(ts.run_ids):
            values = {"max_theta": float(m.max_theta[i])}
            if i >= m.n_free:
                values["window_max"] = float(m.window_max[i])
                values["t_det"] = math.nan if thr is None else float(m.detection_time[i])
            out[rid][spec.label] = values
    return out


def metrics_of_runs(
    root: str | Location,
    records: Mapping[str, Mapping[str, Any]],
    etas: Sequence[LabelledEta],
    jth: Mapping[str, float],
    scenario: Scenario,
    *,
    chunk: int = 500,
) -> tuple[dict[str, dict[str, dict[str, float]]], list[ExcludedRun]]:
    """:func:`run_metrics` of every ``ok`` run of ``records`` (``{run_id: record}``),
    read ``chunk`` runs at a time (memory stays bounded however many draws), and the
    runs left out with why (not ``ok``, unreadable), in run-id order."""
    ok = [rid for rid, rec in records.items() if rec.get("status") == "ok"]
    excluded = [
        ExcludedRun(rid, str(rec.get("status")), str(rec.get("reason") or ""))
        for rid, rec in records.items()
        if rec.get("status") != "ok"
    ]
    metrics: dict[str, dict[str, dict[str, float]]] = {}
    for start in range(0, len(ok), chunk):
        part = ok[start : start + chunk]
        loaded = load_traces(root, scenario, run_ids=part, records=records)
        excluded += loaded.excluded
        metrics.update(run_metrics(loaded, etas, jth, scenario))
    excluded.sort(key=lambda e: e.run_id)
    return metrics, excluded


def grid_thresholds(
    root: str | Location, scenario: Scenario, etas: Sequence[LabelledEta]
) -> tuple[dict[str, float], dict[str, Any]]:
    """``J_th`` of every eta as the grid gives it, and how it was found.

    ``(1 + eps) J_f`` over the campaign's usable fault-free grid runs, as the tuning,
    the worst case and ``fddflight check`` set it; an eta's fixed threshold (the
    scenario's ``fdd.threshold`` with its own eta) where it has one.
    """
    try:
        loaded = load_traces(root, scenario)
    except EvidenceError as exc:
        raise EvidenceError(f"J_th needs the campaign's grid runs: {exc}") from None
    ts = loaded.trace_set
    if ts.n_free == 0:
        raise EvidenceError(f"{root}: no ok fault-free grid run to set J_th from")
    eps = float(scenario.requirements.eps)
    t_d = float(scenario.requirements.t_d_s)
    out: dict[str, float] = {}
    how: dict[str, Any] = {"grid_fault_free_runs": ts.n_free, "eps": eps}
    for spec in etas:
        j_f = float(
            _eta_metrics(ts, spec.eta, t_d, threshold=math.inf).max_theta[: ts.n_free].max()
        )
        if spec.threshold is not None:
            out[spec.label] = float(spec.threshold)
            how[spec.label] = {"J_f_grid": j_f, "source": "fdd.threshold"}
        else:
            out[spec.label] = (1.0 + eps) * j_f
            how[spec.label] = {"J_f_grid": j_f, "source": "(1 + eps) J_f of the grid"}
    for label, v in out.items():
        if not math.isfinite(v):
            raise EvidenceError(f"{root}: J_th of eta {label} is not finite")
    return out, how
