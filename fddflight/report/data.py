"""What the report and ``fddflight check`` read from a results folder.

:func:`load_results` gathers everything a finished (or partly finished) campaign
left in ``results/<name>/``: the manifest and the scenario as run, the runs table,
the tuning results (``tuning/<problem>.json``, Table 1, the Pareto front) and the
worst-case results (Table 2, ``worstcase/points.parquet``). Every optional part is
None when its stage has not run, so a report says "not run" instead of failing.

Traces, etas and criteria come from the evidence layer (:mod:`fddflight.evidence`):
the same loader, eta discovery and per-run metrics as the tuning and the worst case,
so the report and ``fddflight check`` show the numbers of Table 1 and Table 2.

Imports: evidence, fdd, store (never plant, execution or another stage).
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from fddflight.evidence import (
    LabelledEta,
    RunMetrics,
    Traces,
    discover_etas,
    eta_label,
    load_traces,
    named_tunings,
    nominal_eta,
    tuning_dir,
)
from fddflight.evidence import evaluate_eta as evidence_evaluate
from fddflight.evidence.table import read_results_table, results_rows
from fddflight.fdd import Criteria, Eta
from fddflight.store import Location, Store, StoreError, iter_records, location

__all__ = [
    "TUNING_PREFERENCE",
    "EtaEvaluation",
    "TuningFolder",
    "ReportInputError",
    "Results",
    "all_etas",
    "choose_eta",
    "evaluate_eta",
    "load_results",
    "parse_eta",
    "scenario_eta",
    "tuned_etas",
]

#: tuning problems in the order the "eta in use" is taken from when several ran:
#: the detection-time problem first (it is the one meant for service)
TUNING_PREFERENCE = ("min_cdt", "weighted", "min_clf", "min_crb")


class ReportInputError(ValueError):
    """A results folder that cannot be read (not a store, no scenario); one line."""


# --------------------------------------------------------------------------- results


# The readers take the bytes through the store's location (a folder or an object-store
# prefix alike) and parse them from memory: pandas never opens a URL by itself. A file
# that is absent or unreadable is None; an unreachable object store raises (one line).


def _read_json(path: Location) -> Any | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _read_csv(path: Location) -> pd.DataFrame | None:
    try:
        return pd.read_csv(io.BytesIO(path.read_bytes()))
    except (OSError, ValueError, pd.errors.EmptyDataError):
        return None


def _read_parquet(path: Location) -> pd.DataFrame | None:
    try:
        return pd.read_parquet(io.BytesIO(path.read_bytes()))
    except (OSError, ValueError):
        return None


@dataclass
class TuningFolder:
    """One tuning's folder: the default ``tuning/`` (``name`` None) or a named
    ``tunings/<name>/``, with its Table 1, Pareto front and per-run table."""

    name: str | None
    path: Location
    table1: pd.DataFrame | None = None
    pareto: pd.DataFrame | None = None
    runs: pd.DataFrame | None = None

    @property
    def title(self) -> str:
        return "default tuning (tuning/)" if self.name is None else f"tuning {self.name!r}"

    @property
    def rel(self) -> str:
        return "tuning" if self.name is None else f"tunings/{self.name}"


def _tuning_folder(name: str | None, path: Location) -> TuningFolder:
    return TuningFolder(
        name,
        path,
        _read_csv(path / "table1.csv"),
        _read_csv(path / "pareto.csv"),
        read_results_table(path / "per_run.parquet"),
    )


@dataclass
class Results:
    """A results folder as read by the report (optional parts None when not run).

    Attributes
    ----------
    root : Path or ObjectPath
        The folder, or its prefix on an object store.
    manifest : dict
        ``manifest.json``.
    scenario : fddflight.scenario.Scenario
        The scenario as run (from the manifest).
    runs : pandas.DataFrame
        One row per run (``runs.parquet``, or the records when it is missing).
    tuning : dict of str to dict
        Every tuning document by eta label: ``tuning/<problem>.json`` as ``<problem>``,
        ``tunings/<name>/<problem>.json`` as ``<name>/<problem>`` (empty: tuning not run).
    tunings : list of TuningFolder
        The default tuning (if any) first, then the named ones by name.
    nominal : dict or None
        ``tuning/nominal.json``.
    table1, table2 : pandas.DataFrame or None
        ``tuning/table1.csv`` (the default tuning's; each tuning's in ``tunings``) and
        ``worstcase/table2.csv``.
    pareto : pandas.DataFrame or None
        ``tuning/pareto.csv`` (the default tuning's).
    worstcase_points : pandas.DataFrame or None
        ``worstcase/points.parquet``.
    tuning_runs, worstcase_runs : pandas.DataFrame or None
        The per-run results tables (``tuning/per_run.parquet``,
        ``worstcase/per_run.parquet``; :mod:`fddflight.evidence.table`).
    """

    root: Location
    manifest: dict[str, Any]
    scenario: Any
    runs: pd.DataFrame
    tuning: dict[str, dict[str, Any]] = field(default_factory=dict)
    tunings: list[TuningFolder] = field(default_factory=list)
    nominal: dict[str, Any] | None = None
    table1: pd.DataFrame | None = None
    table2: pd.DataFrame | None = None
    pareto: pd.DataFrame | None = None
    worstcase_points: pd.DataFrame | None = None
    tuning_runs: pd.DataFrame | None = None
    worstcase_runs: pd.DataFrame | None = None
    _traces: Traces | None = field(default=None, repr=False)

    @property
    def name(self) -> str:
        return str(self.manifest.get("name") or self.root.name)

    @property
    def tuning_ran(self) -> bool:
        return bool(self.tuning)

    @property
    def worstcase_ran(self) -> bool:
        return self.table2 is not None or self.worstcase_points is not None

    def traces(self) -> Traces:
        """The grid runs' trace set (loaded once, through the evidence layer)."""
        if self._traces is None:
            # the Mach number at row 0 for the maps
            self._traces = load_traces(self.root, self.scenario, columns=("mach",))
        return self._traces


def _runs_frame(root: Location) -> pd.DataFrame:
    df = _read_parquet(root / "runs.parquet")
    if df is None:
        records = list(iter_records(root))
        df = pd.DataFrame.from_records(records) if records else pd.DataFrame()
    for col in ("run_id", "status", "reason", "fault_id", "trace_file"):
        if col not in df.columns:
            df[col] = pd.Series([None] * len(df), dtype=object)
    return df.sort_values("run_id").reset_index(drop=True) if len(df) else df


def load_results(root: str | os.PathLike[str] | Location) -> Results:
    """Read a results folder, or a store on an object store (see :class:`Results`).

    Raises
    ------
    ReportInputError
        The folder is not a fddflight store or its manifest holds no valid scenario.
    """
    root = location(root)
    try:
        store = Store.open(root)
        scenario = store.scenario()
    except StoreError as exc:
        raise ReportInputError(str(exc)) from None
    res = Results(root=root, manifest=store.manifest, scenario=scenario, runs=_runs_frame(root))
    folders = [(None, tuning_dir(root))] + [(n, tuning_dir(root, n)) for n in named_tunings(root)]
    for name, tdir in folders:
        if not tdir.is_dir():
            continue
        for path in sorted(tdir.glob("*.json")):
            if path.name.startswith("."):
                continue
            obj = _read_json(path)
            if not isinstance(obj, dict):
                continue
            if path.stem == "nominal":
                if name is None:
                    res.nominal = obj
            elif isinstance(obj.get("eta"), Mapping):
                res.tuning[eta_label(path.stem, name)] = obj
        folder = _tuning_folder(name, tdir)
        res.tunings.append(folder)
        if name is None:
            res.table1, res.pareto, res.tuning_runs = folder.table1, folder.pareto, folder.runs
    wdir = root / "worstcase"
    if wdir.is_dir():
        res.table2 = _read_csv(wdir / "table2.csv")
        res.worstcase_points = _read_parquet(wdir / "points.parquet")
        res.worstcase_runs = read_results_table(wdir / "per_run.parquet")
    return res


# --------------------------------------------------------------------------- eta


def scenario_eta(scenario: Any) -> LabelledEta:
    """The scenario's own ``fdd.evaluation`` (with its fixed threshold, if any), labelled
    ``nominal`` with the alias ``scenario``."""
    return dataclasses.replace(nominal_eta(scenario), aliases=("scenario",))


def all_etas(results: Results) -> list[LabelledEta]:
    """Every eta of the folder in the evidence layer's order
    (:func:`fddflight.evidence.discover_etas`: nominal, then the tuned ones); the
    nominal takes the alias ``scenario`` when it is the scenario's own eta, and an eta
    equal to an earlier one becomes an alias of it."""
    own = nominal_eta(results.scenario)
    out: list[LabelledEta] = []
    for c in discover_etas(results.root, results.scenario):
        if c.label == "nominal" and c.eta == own.eta:
            c = dataclasses.replace(c, aliases=(*c.aliases, "scenario"))
        for i, o in enumerate(out):
            if o.eta == c.eta and (o.threshold is None or c.threshold is None):
                out[i] = dataclasses.replace(o, aliases=(*o.aliases, c.label))
                break
        else:
            out.append(c)
    if not any("scenario" in c.labels for c in out):
        out.insert(1, dataclasses.replace(own, label="scenario", source="fdd.evaluation"))
    return out


def tuned_etas(results: Results) -> list[LabelledEta]:
    """The tuned etas (every eta but the nominal), in the evidence layer's order."""
    return [c for c in discover_etas(results.root, results.scenario) if c.label != "nominal"]


def parse_eta(text: str) -> Eta:
    """``"alpha,beta,gamma[,a]"`` (commas or semicolons) as an :class:`Eta`."""
    parts = [p for p in text.replace(";", ",").split(",") if p.strip()]
    try:
        return Eta.coerce([float(p) for p in parts])
    except ValueError as exc:
        raise ValueError(f"--eta {text!r}: {exc}") from None


def choose_eta(results: Results, problem: str | None = None, eta: str | None = None) -> LabelledEta:
    """The eta in use: ``eta`` given, else the tuning ``problem``, else the preferred
    tuned one (:data:`TUNING_PREFERENCE`) when tuning ran, else the nominal one.

    Raises
    ------
    ReportInputError
        An unknown problem or a malformed ``eta``.
    """
    if eta is not None:
        try:
            return LabelledEta("given", parse_eta(eta), "--eta")
        except ValueError as exc:
            raise ReportInputError(str(exc)) from None
    etas = all_etas(results)
    if problem is not None:
        for choice in etas:
            if problem in choice.labels:
                return choice
        have = ", ".join(c.label for c in tuned_etas(results)) or "none (tuning not run)"
        raise ReportInputError(
            f"{results.root}: no tuning result {problem!r}; have: {have} (and 'nominal')"
        )
    order = {p: i for i, p in enumerate(TUNING_PREFERENCE)}
    # the default tuning before named ones, then by problem (sorted is stable)
    tuned = sorted(
        tuned_etas(results),
        key=lambda c: (c.tuning_name is not None, order.get(c.problem, len(order))),
    )
    if tuned:
        return next(c for c in etas if tuned[0].label in c.labels)
    return etas[0]


# --------------------------------------------------------------------------- traces


@dataclass
class EtaEvaluation:
    """Criteria of one eta on the grid runs, with the threshold actually used.

    ``detection_times`` and ``free_max`` follow ``traces.info`` order (fault rows
    and fault-free rows respectively); with a fixed threshold they are for it
    (``J_th`` then is that threshold, ``C_DT`` the worst time for it). ``runs`` holds
    every run's share (:class:`fddflight.evidence.RunMetrics`) and ``table`` the same
    as rows of the per-run results table (:mod:`fddflight.evidence.table`): the maps and
    the requirements read their runs from it.
    """

    choice: LabelledEta
    criteria: Criteria
    runs: RunMetrics
    table: pd.DataFrame  # the per-run results table of this eta (trace-set order)

    @property
    def J_f(self) -> float:
        return self.criteria.J_f

    @property
    def J_d(self) -> float:
        return self.criteria.J_d

    @property
    def C_RB(self) -> float:
        return self.criteria.C_RB

    @property
    def J_th(self) -> float:
        return self.criteria.J_th

    @property
    def C_DT(self) -> float:
        return self.criteria.C_DT

    @property
    def detection_times(self) -> np.ndarray:
        return np.asarray(self.criteria.detection_times)

    @property
    def free_max(self) -> np.ndarray:
        return np.asarray(self.criteria.free_max)


def evaluate_eta(traces: Traces, choice: LabelledEta, scenario: Any) -> EtaEvaluation:
    """The criteria of ``choice`` on the grid runs (``t_d``, ``eps`` from the scenario)."""
    ts = traces.trace_set
    if ts is None or not traces.has_both:
        raise ReportInputError("the grid holds no fault-free and fault runs to evaluate")
    req = scenario.requirements
    crit, runs = evidence_evaluate(
        ts, choice.eta, float(req.t_d_s), float(req.eps), threshold=choice.threshold
    )
    table = results_rows(traces.info, [choice], {choice.label: runs}, "grid")
    return EtaEvaluation(choice, crit, runs, table)


def finite_or_nan(values: Sequence[Any]) -> np.ndarray:
    """Floats with None as NaN."""
    return np.array([math.nan if v is None else float(v) for v in values], dtype=float)
