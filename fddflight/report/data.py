"""What the report and ``fddflight check`` read from a results folder.

:func:`load_results` gathers everything a finished (or partly finished) campaign
left in ``results/<name>/``: the manifest and the scenario as run, the runs table,
the tuning results (``tuning/<problem>.json``, Table 1, the Pareto front) and the
worst-case results (Table 2, ``worstcase/points.parquet``). Every optional part is
None when its stage has not run, so a report says "not run" instead of failing.

:func:`load_trace_set` stacks the stored ``(y, u)`` traces of the grid runs into a
:class:`fddflight.fdd.TraceSet`; the FDD system does not feed back into the
aircraft, so theta for any ``eta`` is recomputed from it offline
(:func:`evaluate_eta`).

Imports: fdd, store, scenario (never plant or campaign).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from fddflight.fdd import Criteria, Eta, LinearResidual, TraceSet, evaluate
from fddflight.store import Store, StoreError, TraceCorrupt, iter_records, read_verified

__all__ = [
    "EtaChoice",
    "LoadedTraces",
    "ReportInputError",
    "Results",
    "TUNING_PREFERENCE",
    "all_etas",
    "choose_eta",
    "evaluate_eta",
    "load_results",
    "load_trace_set",
    "nominal_eta",
    "parse_eta",
    "tuned_etas",
    "residual_for",
    "scenario_eta",
]

#: tuning problems in the order the "eta in use" is taken from when several ran:
#: the detection-time problem first (it is the one meant for service)
TUNING_PREFERENCE = ("min_cdt", "weighted", "min_clf", "min_crb")
#: trace columns the report reads (others are left on disk)
TRACE_COLUMNS = ("t_s", "y_deg", "u_deg", "mach")
#: statuses whose traces enter the criteria (as in the tuning and the worst case: a run
#: that did not finish ok is left out, and ``fddflight check`` fails its "runs" test)
TRACE_STATUSES = ("ok",)


class ReportInputError(ValueError):
    """A results folder that cannot be read (not a store, no scenario); one line."""


# --------------------------------------------------------------------------- results


def _read_json(path: Path) -> Any | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _read_csv(path: Path) -> pd.DataFrame | None:
    try:
        return pd.read_csv(path)
    except (OSError, ValueError, pd.errors.EmptyDataError):
        return None


def _read_text(path: Path) -> str | None:
    try:
        return path.read_text()
    except OSError:
        return None


def _read_parquet(path: Path) -> pd.DataFrame | None:
    if not path.exists():
        return None
    try:
        return pd.read_parquet(path)
    except (OSError, ValueError):
        return None


@dataclass
class Results:
    """A results folder as read by the report (optional parts None when not run).

    Attributes
    ----------
    root : Path
        The folder.
    manifest : dict
        ``manifest.json``.
    scenario : fddflight.scenario.Scenario
        The scenario as run (from the manifest).
    runs : pandas.DataFrame
        One row per run (``runs.parquet``, or the records when it is missing).
    tuning : dict of str to dict
        ``tuning/<problem>.json`` by problem name (empty: tuning not run).
    nominal : dict or None
        ``tuning/nominal.json``.
    table1, table2 : pandas.DataFrame or None
        ``tuning/table1.csv`` and ``worstcase/table2.csv``.
    table1_md, table2_md : str or None
        Their Markdown versions.
    pareto : pandas.DataFrame or None
        ``tuning/pareto.csv``.
    worstcase_points : pandas.DataFrame or None
        ``worstcase/points.parquet``.
    """

    root: Path
    manifest: dict[str, Any]
    scenario: Any
    runs: pd.DataFrame
    tuning: dict[str, dict[str, Any]] = field(default_factory=dict)
    nominal: dict[str, Any] | None = None
    table1: pd.DataFrame | None = None
    table1_md: str | None = None
    table2: pd.DataFrame | None = None
    table2_md: str | None = None
    pareto: pd.DataFrame | None = None
    worstcase_points: pd.DataFrame | None = None
    _traces: LoadedTraces | None = field(default=None, repr=False)

    @property
    def name(self) -> str:
        return str(self.manifest.get("name") or self.root.name)

    @property
    def tuning_ran(self) -> bool:
        return bool(self.tuning)

    @property
    def worstcase_ran(self) -> bool:
        return self.table2 is not None or self.worstcase_points is not None

    def traces(self) -> LoadedTraces:
        """The grid runs' trace set (loaded once)."""
        if self._traces is None:
            self._traces = load_trace_set(self.root, self.runs, self.scenario)
        return self._traces


def _runs_frame(root: Path) -> pd.DataFrame:
    df = _read_parquet(root / "runs.parquet")
    if df is None:
        records = list(iter_records(root))
        df = pd.DataFrame.from_records(records) if records else pd.DataFrame()
    for col in ("run_id", "status", "reason", "fault_id", "trace_file"):
        if col not in df.columns:
            df[col] = pd.Series([None] * len(df), dtype=object)
    return df.sort_values("run_id").reset_index(drop=True) if len(df) else df


def load_results(root: str | Path) -> Results:
    """Read a results folder (see :class:`Results`).

    Raises
    ------
    ReportInputError
        The folder is not a fddflight store or its manifest holds no valid scenario.
    """
    root = Path(root)
    try:
        store = Store.open(root)
        scenario = store.scenario()
    except StoreError as exc:
        raise ReportInputError(str(exc)) from None
    res = Results(root=root, manifest=store.manifest, scenario=scenario, runs=_runs_frame(root))
    tdir = root / "tuning"
    if tdir.is_dir():
        for path in sorted(tdir.glob("*.json")):
            if path.name.startswith("."):
                continue
            obj = _read_json(path)
            if not isinstance(obj, dict):
                continue
            if path.stem == "nominal":
                res.nominal = obj
            elif isinstance(obj.get("eta"), Mapping):
                res.tuning[path.stem] = obj
        res.table1 = _read_csv(tdir / "table1.csv")
        res.table1_md = _read_text(tdir / "table1.md")
        res.pareto = _read_csv(tdir / "pareto.csv")
    wdir = root / "worstcase"
    if wdir.is_dir():
        res.table2 = _read_csv(wdir / "table2.csv")
        res.table2_md = _read_text(wdir / "table2.md")
        res.worstcase_points = _read_parquet(wdir / "points.parquet")
    return res


# --------------------------------------------------------------------------- eta


@dataclass(frozen=True)
class EtaChoice:
    """An ``eta`` with where it came from.

    Attributes
    ----------
    label : str
        ``"nominal"``, ``"scenario"``, a tuning problem name, or ``"given"``.
    eta : Eta
        The parameters.
    source : str
        Human-readable origin (``tuning/min_cdt.json``, ``fdd.evaluation``, ...).
    threshold : float or None
        A fixed ``J_th`` (the scenario's ``fdd.threshold``, only with its own eta);
        None: ``(1 + eps) J_f`` of the grid.
    aliases : tuple of str
        Other labels of the same eta (``nominal`` when the scenario's eta is the
        nominal one): worst-case results under any of them belong to it.
    """

    label: str
    eta: Eta
    source: str
    threshold: float | None = None
    aliases: tuple[str, ...] = ()

    @property
    def labels(self) -> tuple[str, ...]:
        return (self.label, *self.aliases)

    def describe(self) -> str:
        e = self.eta
        a = "" if e.a is None else f"; a={e.a:.4g}"
        name = " = ".join(self.labels)
        return f"{name} (alpha={e.alpha:.4g}; beta={e.beta:.4g}; gamma={e.gamma:.4g}{a})"


def _eta_from_json(obj: Mapping[str, Any]) -> Eta:
    raw = dict(obj)
    if "gamma_1ps" in raw and "gamma" not in raw:
        raw["gamma"] = raw.pop("gamma_1ps")
    if "a_1ps" in raw and "a" not in raw:
        raw["a"] = raw.pop("a_1ps")
    keep = {k: raw[k] for k in ("alpha", "beta", "gamma", "a") if k in raw}
    return Eta.coerce(keep)


def scenario_eta(scenario: Any) -> EtaChoice:
    """The scenario's own ``fdd.evaluation`` (with its fixed threshold, if any)."""
    ev = scenario.fdd.evaluation
    return EtaChoice(
        "scenario",
        Eta(float(ev.alpha), float(ev.beta), float(ev.gamma_1ps)),
        "fdd.evaluation",
        None if scenario.fdd.threshold is None else float(scenario.fdd.threshold),
    )


def tuned_etas(results: Results) -> list[EtaChoice]:
    """Every tuned eta, in :data:`TUNING_PREFERENCE` order (others after, by name)."""
    order = {p: i for i, p in enumerate(TUNING_PREFERENCE)}
    names = sorted(results.tuning, key=lambda p: (order.get(p, len(order)), p))
    out = []
    for name in names:
        try:
            eta = _eta_from_json(results.tuning[name]["eta"])
        except (TypeError, ValueError, KeyError):
            continue
        out.append(EtaChoice(name, eta, f"tuning/{name}.json"))
    return out


def nominal_eta(results: Results) -> EtaChoice | None:
    """``tuning/nominal.json``'s eta (None when tuning did not write it)."""
    if results.nominal is not None and isinstance(results.nominal.get("eta"), Mapping):
        try:
            return EtaChoice(
                "nominal", _eta_from_json(results.nominal["eta"]), "tuning/nominal.json"
            )
        except (TypeError, ValueError):
            pass
    return None


def all_etas(results: Results) -> list[EtaChoice]:
    """The scenario's eta, the nominal one and every tuned one, in that order; an eta
    equal to an earlier one (same values, same threshold) becomes an alias of it.

    As in the worst-case stage, "nominal" is ``tuning/nominal.json``'s eta, or the
    scenario's own when that file does not exist."""
    out: list[EtaChoice] = []
    nominal = nominal_eta(results)
    own = scenario_eta(results.scenario)
    if nominal is None:  # without tuning/nominal.json the scenario's eta is the nominal one
        own = dataclasses.replace(own, aliases=("nominal",))
    cands = [own, nominal, *tuned_etas(results)]
    for c in cands:
        if c is None:
            continue
        for i, o in enumerate(out):
            if o.eta == c.eta and (o.threshold is None or c.threshold is None):
                out[i] = dataclasses.replace(o, aliases=(*o.aliases, c.label))
                break
        else:
            out.append(c)
    return out


def parse_eta(text: str) -> Eta:
    """``"alpha,beta,gamma[,a]"`` (commas or semicolons) as an :class:`Eta`."""
    parts = [p for p in text.replace(";", ",").split(",") if p.strip()]
    try:
        return Eta.coerce([float(p) for p in parts])
    except ValueError as exc:
        raise ValueError(f"--eta {text!r}: {exc}") from None


def choose_eta(results: Results, problem: str | None = None, eta: str | None = None) -> EtaChoice:
    """The eta in use: ``eta`` given, else the tuning ``problem``, else the preferred
    tuned one (:data:`TUNING_PREFERENCE`) when tuning ran, else the scenario's.

    Raises
    ------
    ReportInputError
        An unknown problem or a malformed ``eta``.
    """
    if eta is not None:
        try:
            return EtaChoice("given", parse_eta(eta), "--eta")
        except ValueError as exc:
            raise ReportInputError(str(exc)) from None
    etas = all_etas(results)
    if problem is not None:
        for choice in etas:
            if problem in choice.labels:
                return choice
        have = ", ".join(c.label for c in tuned_etas(results)) or "none (tuning not run)"
        raise ReportInputError(
            f"{results.root}: no tuning result {problem!r}; have: {have} (and 'scenario')"
        )
    tuned = tuned_etas(results)
    if tuned:
        return next(c for c in etas if tuned[0].label in c.labels)
    return etas[0]


# --------------------------------------------------------------------------- traces


def residual_for(scenario: Any, dt: float) -> LinearResidual:
    """The scenario's residual generator (``fdd.residual``) at step ``dt``."""
    res = scenario.fdd.residual
    if res.kind == "actuator_first_order":
        return LinearResidual.actuator_first_order(a=res.a_1ps, k0=res.k0_1ps, dt=dt)
    return LinearResidual.from_continuous(
        res.y_num, res.y_den, res.u_num, res.u_den, dt, method=res.method
    )


def _k0(scenario: Any) -> float | None:
    return float(getattr(scenario.fdd.residual, "k0_1ps", 0.0) or 0.0) or None


@dataclass
class LoadedTraces:
    """The grid runs stacked for the fdd criteria.

    Attributes
    ----------
    trace_set : TraceSet or None
        Fault-free runs first, then fault runs (None when either group is empty).
    info : pandas.DataFrame
        One row per trace-set row, in the trace set's order: the run's inputs from
        ``runs.parquet`` plus ``mach`` (at row 0), ``onset_s``, ``onset_row``,
        ``length``, ``is_fault``.
    skipped : list of str
        ``"run_id: why"`` for runs left out (no trace, failed, ended before onset).
    dt : float or None
        The common step.
    """

    trace_set: TraceSet | None
    info: pd.DataFrame
    skipped: list[str]
    dt: float | None

    @property
    def free_info(self) -> pd.DataFrame:
        return self.info[~self.info["is_fault"]]

    @property
    def fault_info(self) -> pd.DataFrame:
        return self.info[self.info["is_fault"]]


def _is_fault(row: Mapping[str, Any]) -> bool:
    fid = row.get("fault_id")
    return fid is not None and not (isinstance(fid, float) and math.isnan(fid))


def load_trace_set(root: str | Path, runs: pd.DataFrame, scenario: Any) -> LoadedTraces:
    """Stack the traces of ``runs`` (status ok) into a :class:`TraceSet`.

    A run is left out (and named in ``skipped``) when it has no trace, a status
    other than ok, another step than the others, or (a fault run) no row
    at or after its onset. The onset row is the first with ``t_s >= onset_s - 1e-9``
    (the plant's fault convention).
    """
    root = Path(root)
    ys, us, onsets, rows, skipped = [], [], [], [], []
    dt_ref: float | None = None
    for rec in runs.to_dict("records"):
        rid = str(rec["run_id"])
        status = rec.get("status")
        if status not in TRACE_STATUSES:
            skipped.append(f"{rid}: {status}")
            continue
        try:  # verified against the run's record: size, checksum, page checksums
            tab = read_verified(root, rid, TRACE_COLUMNS)
        except TraceCorrupt as exc:
            skipped.append(f"{rid}: {exc}")
            continue
        if not {"t_s", "y_deg", "u_deg"} <= set(tab.column_names) or tab.num_rows < 2:
            skipped.append(f"{rid}: trace lacks t_s/y_deg/u_deg rows")
            continue
        t = tab.column("t_s").to_numpy()
        y = tab.column("y_deg").to_numpy()
        u = tab.column("u_deg").to_numpy()
        n = len(t)
        finite = np.isfinite(y) & np.isfinite(u)
        if not finite.all():  # keep the rows before the first NaN
            n = int(np.argmin(finite))
            if n < 2:
                skipped.append(f"{rid}: no finite rows")
                continue
        dt = float(rec.get("sim_dt_s") or (t[1] - t[0]))
        if dt_ref is None:
            dt_ref = dt
        elif not math.isclose(dt, dt_ref, rel_tol=1e-9):
            skipped.append(f"{rid}: step {dt} differs from {dt_ref}")
            continue
        onset_row = -1
        onset_s = math.nan
        if _is_fault(rec):
            onset_s = float(rec.get("fault_onset_s"))
            onset_row = int(np.searchsorted(t[:n], onset_s - 1e-9))
            if onset_row >= n:
                skipped.append(f"{rid}: ended at {t[n - 1]:.2f} s, before its fault onset")
                continue
        mach = float(tab.column("mach")[0].as_py()) if "mach" in tab.column_names else math.nan
        ys.append(y[:n])
        us.append(u[:n])
        onsets.append(onset_row)
        info = {
            k: v for k, v in rec.items() if not k.startswith(("sim_", "disturbance_turbulence"))
        }
        info.update(
            mach=mach, onset_s=onset_s, onset_row=onset_row, length=n, is_fault=onset_row >= 0
        )
        rows.append(info)
    info_df = pd.DataFrame.from_records(rows)
    if not rows:
        return LoadedTraces(None, info_df, skipped, dt_ref)
    onset_arr = np.array(onsets, dtype=np.int64)
    n_fault = int(np.count_nonzero(onset_arr >= 0))
    # the TraceSet's stored order: fault-free runs first, then fault runs
    order = np.concatenate([np.flatnonzero(onset_arr < 0), np.flatnonzero(onset_arr >= 0)])
    info_df = info_df.iloc[order].reset_index(drop=True)
    if n_fault == 0 or n_fault == len(onsets):
        return LoadedTraces(None, info_df, skipped, dt_ref)
    assert dt_ref is not None
    ts = TraceSet.from_runs(
        [ys[i] for i in order],
        [us[i] for i in order],
        dt_ref,
        [int(onset_arr[i]) if onset_arr[i] >= 0 else None for i in order],
        run_ids=[str(info_df.at[i, "run_id"]) for i in range(len(order))],
        k0=_k0(scenario),
        residual=residual_for(scenario, dt_ref),
    )
    return LoadedTraces(ts, info_df, skipped, dt_ref)


@dataclass
class EtaEvaluation:
    """Criteria of one eta on the grid runs, with the threshold actually used.

    ``detection_times`` and ``free_max`` follow ``traces.info`` order (fault rows
    and fault-free rows respectively); with a fixed threshold they are recomputed
    for it (``J_th`` then is that threshold, ``C_DT`` the worst time for it).
    """

    choice: EtaChoice
    criteria: Criteria
    J_th: float
    C_DT: float
    detection_times: np.ndarray
    free_max: np.ndarray

    @property
    def J_f(self) -> float:
        return self.criteria.J_f

    @property
    def J_d(self) -> float:
        return self.criteria.J_d

    @property
    def C_RB(self) -> float:
        return self.criteria.C_RB


def evaluate_eta(traces: LoadedTraces, choice: EtaChoice, scenario: Any) -> EtaEvaluation:
    """The criteria of ``choice`` on the grid runs (``t_d``, ``eps`` from the scenario)."""
    from fddflight.fdd import detection_times

    ts = traces.trace_set
    if ts is None:
        raise ReportInputError("the grid holds no fault-free and fault runs to evaluate")
    req = scenario.requirements
    crit = evaluate(ts, choice.eta, t_d=float(req.t_d_s), eps=float(req.eps))
    if choice.threshold is None:
        return EtaEvaluation(
            choice, crit, crit.J_th, crit.C_DT, np.asarray(crit.detection_times), crit.free_max
        )
    theta = ts.theta(choice.eta)
    thr = float(choice.threshold)
    times = np.asarray(
        detection_times(theta[ts.fault], ts.onset[ts.fault], thr, ts.dt, ts.lengths[ts.fault]),
        dtype=float,
    )
    c_dt = float(times.max()) if times.size else math.nan
    return EtaEvaluation(choice, crit, thr, c_dt, times, crit.free_max)


def finite_or_nan(values: Sequence[Any]) -> np.ndarray:
    """Floats with None as NaN."""
    return np.array([math.nan if v is None else float(v) for v in values], dtype=float)
