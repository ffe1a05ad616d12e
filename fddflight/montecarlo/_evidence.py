"""The Monte Carlo stage's one door to the evidence: stored traces -> per-run metrics.

Everything the stage reads about stored runs and etas goes through these functions,
which delegate to the existing code paths (trace loading:
:func:`fddflight.tune.traces.load_trace_set`; per-run detector metrics for many etas:
:func:`fddflight.campaign.worstcase.trace_metrics`; eta discovery:
:func:`fddflight.campaign.worstcase.find_etas`). When the evidence layer lands, only
this module needs re-pointing.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from fddflight.campaign.worstcase import (
    EtaSpec,
    WorstCaseError,
    default_residual,
    find_etas,
    scenario_of_store,
    trace_metrics,
)
from fddflight.scenario import Scenario
from fddflight.tune.traces import ExcludedRun, LoadedTraces, TuneError, load_trace_set

__all__ = [
    "EtaSpec",
    "EvidenceError",
    "ExcludedRun",
    "etas_of",
    "metrics_of_runs",
    "grid_thresholds",
    "load_runs",
    "run_metrics",
    "scenario_of",
]


class EvidenceError(ValueError):
    """Stored results the Monte Carlo stage cannot use; ``str()`` is one line."""


def scenario_of(root: str | Path) -> Scenario:
    """The scenario a campaign folder was run with (refused if made by another plant)."""
    try:
        return scenario_of_store(Path(root))
    except WorstCaseError as exc:
        raise EvidenceError(str(exc)) from None


def etas_of(scenario: Scenario, root: str | Path) -> list[EtaSpec]:
    """The nominal eta, then every tuned eta of ``root/tuning/*.json``."""
    return find_etas(scenario, root)


def load_runs(
    root: str | Path, run_ids: Iterable[str], scenario: Scenario, *, require_fault: bool = False
) -> LoadedTraces:
    """The ``ok`` runs among ``run_ids`` of the store at ``root``; the others reported."""
    try:
        return load_trace_set(
            root,
            fdd=scenario.fdd,
            dt=scenario.sim.dt_s,
            run_ids=list(run_ids),
            require_fault=require_fault,
        )
    except TuneError as exc:
        raise EvidenceError(str(exc)) from None


def run_metrics(
    loaded: LoadedTraces,
    etas: Sequence[EtaSpec],
    jth: Mapping[str, float],
    scenario: Scenario,
) -> dict[str, dict[str, dict[str, float]]]:
    """``{run_id: {eta label: metrics}}``: ``max_theta``; fault runs also
    ``window_max`` and ``t_det`` (detection time with the eta's ``jth``, ``inf`` when
    never detected)."""
    ts = loaded.trace_set
    onsets = ts.onset
    lengths = ts.lengths
    traces = [
        (
            rid,
            ts.y[i, : lengths[i]],
            ts.u[i, : lengths[i]],
            None if onsets[i] < 0 else int(onsets[i]),
        )
        for i, rid in enumerate(ts.run_ids)
    ]
    residual, k0 = default_residual(scenario)
    return trace_metrics(
        traces,
        etas,
        jth,
        dt=float(scenario.sim.dt_s),
        t_d=float(scenario.requirements.t_d_s),
        residual=residual,
        k0=k0,
    )


def metrics_of_runs(
    root: str | Path,
    records: Mapping[str, Mapping[str, Any]],
    etas: Sequence[EtaSpec],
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
        loaded = load_runs(root, ok[start : start + chunk], scenario)
        excluded += loaded.excluded
        metrics.update(run_metrics(loaded, etas, jth, scenario))
    excluded.sort(key=lambda e: e.run_id)
    return metrics, excluded


def grid_thresholds(
    root: str | Path, scenario: Scenario, etas: Sequence[EtaSpec]
) -> tuple[dict[str, float], dict[str, Any]]:
    """``J_th`` of every eta as the grid gives it, and how it was found.

    ``(1 + eps) J_f`` over the campaign's ok fault-free grid runs, as the tuning, the
    worst case and ``fddflight check`` set it; the scenario's fixed ``fdd.threshold``
    for the nominal eta when it has one.
    """
    expected = Path(root) / "run_ids.txt"
    ids = [ln for ln in expected.read_text().splitlines() if ln] if expected.exists() else None
    try:
        loaded = load_trace_set(
            root, fdd=scenario.fdd, dt=scenario.sim.dt_s, run_ids=ids, require_fault=False
        )
    except TuneError as exc:
        raise EvidenceError(f"J_th needs the campaign's grid runs: {exc}") from None
    ts = loaded.trace_set
    free = [ts.run_ids[i] for i in range(ts.n_free)]
    if not free:
        raise EvidenceError(f"{root}: no ok fault-free grid run to set J_th from")
    metrics = run_metrics(loaded, etas, {}, scenario)
    eps = float(scenario.requirements.eps)
    out: dict[str, float] = {}
    how: dict[str, Any] = {"grid_fault_free_runs": len(free), "eps": eps}
    for spec in etas:
        j_f = max(metrics[rid][spec.label]["max_theta"] for rid in free)
        out[spec.label] = (1.0 + eps) * j_f
        how[spec.label] = {"J_f_grid": j_f, "source": "(1 + eps) J_f of the grid"}
    fixed = scenario.fdd.threshold
    if fixed is not None and etas and etas[0].label == "nominal":
        out["nominal"] = float(fixed)
        how["nominal"]["source"] = "fdd.threshold"
    for label, v in out.items():
        if not math.isfinite(v):
            raise EvidenceError(f"{root}: J_th of eta {label} is not finite")
    return out, how
