"""Worst case over the continuous envelope (paper section 5.4, Table 2).

For every parameter vector eta (the scenario's nominal one and every tuned one in
``results/<name>/tuning/*.json``) three global searches run over the continuous
envelope Pi (the varying axes of ``scenario.envelope``) and the finite sets:

=========  ===========================  =========================================
criterion  runs searched                 objective at one point
=========  ===========================  =========================================
``J_f``    fault-free: U x D             maximise ``max_t theta``
``J_d``    fault runs: F x D             minimise ``max theta`` on [t_f, t_f + t_d]
``C_DT``   fault runs: F x D             maximise the detection time with
                                         ``J_th = (1 + eps) J_f(Pi_N)``
=========  ===========================  =========================================

Design (see ``docs/worstcase.md``):

- One DE member is one simulation: the envelope axes are continuous variables, the
  maneuver (fault-free) or fault (fault runs) and the disturbance are integer
  variables of the same differential evolution (``scipy.optimize.differential_evolution``
  with ``integrality``, ``updating="deferred"``, ``vectorized=True``: a whole
  generation is one parallel batch of simulations).
- Population: ``popsize x (number of varying envelope axes)`` members (at least 5);
  the integer variables do not enlarge it. ``maxiter`` generations, scipy's default
  convergence test (``tol=0.01``), no polish.
- Initial population: half the best points already known for this eta and criterion
  (the campaign's grid runs from the main store: no new simulation; and the points of
  the searches run before in the same call), half a seeded Latin hypercube shared by
  every search of the same run set. The grid runs being in the archive, the values over
  Pi are never better than the grid's.
- ``refine``: a bounded parallel compass search on the continuous axes from the best
  point found (discrete choice fixed): 2 x axes poll points per step, step halved when
  no poll improves, at most :data:`REFINE_STEPS` steps.
- Every evaluated point is a RunSpec whose id and seed derive from its inputs exactly
  as the campaign's (``fddflight.campaign.expand``): a point equal to a grid run *is*
  that grid run (read from the main store), any other is simulated once into
  ``results/<name>/worstcase/`` (records + traces) and reused by every later search,
  every eta and every rerun (a search resumes at no cost).
- Every eta is evaluated on every trace, and the values of Table 2 are the extremes
  over *all* points known (grid and every search), so the search for one eta profits
  from the points of the others.
- ``C_DT`` is not searched for an eta whose grid C_DT is already infinite (a miss on
  the grid is the worst possible), and its search stops at the first miss found.

Outputs in ``results/<name>/worstcase/``: ``table2.md``, ``table2.csv``,
``points.parquet``, ``etas/<label>.json``, ``summary.json`` and the store
(``manifest.json``, ``runs/``, ``traces/``).
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import math
import os
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, TextIO

import numpy as np

from fddflight.campaign.batch import (
    BatchStats,
    LocalPool,
    campaign_pool,
    finished_records,
    run_batch,
)
from fddflight.campaign.expand import EXPAND_VERSION, iter_runs, make_run
from fddflight.plant.faults import onset_row
from fddflight.scenario import ENVELOPE_AXES, EnvelopePoint, RunSpec, Scenario, WorstCaseOptions
from fddflight.store import read_columns

__all__ = [
    "CRITERIA",
    "EtaSpec",
    "Measured",
    "Point",
    "Space",
    "StoreBackend",
    "WorstCaseError",
    "WorstCaseResult",
    "find_etas",
    "load_eta_file",
    "nominal_eta",
    "run_stage",
    "run_worstcase",
    "trace_metrics",
    "worst_case",
]

#: folder of the worst-case outputs inside a results folder
WORSTCASE_DIR = "worstcase"
#: criteria searched, with (run set, per-point metric, sense)
CRITERIA: dict[str, tuple[str, str, str]] = {
    "J_f": ("free", "max_theta", "max"),
    "J_d": ("fault", "window_max", "min"),
    "C_DT": ("fault", "t_det", "max"),
}
#: decimals a search point is rounded to before it becomes a run (ft, kt, t, % MAC):
#: keeps run ids readable and lets near-identical points coincide
DECIMALS: dict[str, int] = {"altitude_ft": 0, "cas_kt": 2, "mass_t": 3, "cg_mac": 2}
#: compass-search steps of the local refinement, and its first step (fraction of range)
REFINE_STEPS = 4
REFINE_STEP0 = 0.1
#: DE energy of a point without a usable trace (trim failure, error): never the worst
PENALTY = 1e30
#: DE settings besides the scenario's maxiter/popsize
DE_TOL = 0.01
DE_MUTATION = (0.5, 1.0)
DE_RECOMBINATION = 0.7


#: the columns the search reads of each run's trace (Mach for the worst-point tables)
_SEARCH_READ_COLUMNS = ("t_s", "y_deg", "u_deg", "mach")


class WorstCaseError(ValueError):
    """The worst-case search cannot run (no campaign results, bad eta file, ...)."""


# --------------------------------------------------------------------------- etas


@dataclass(frozen=True)
class EtaSpec:
    """One parameter vector eta to verify.

    ``label`` names it in the tables (``nominal`` or the tuning problem), ``source``
    says where it came from, ``tuning`` holds the tuning file's ``criteria`` (grid
    values, cross-checked against ours).
    """

    label: str
    alpha: float
    beta: float
    gamma: float
    a: float | None = None
    source: str = ""
    tuning: Mapping[str, Any] | None = None

    @property
    def eta(self) -> dict[str, float | None]:
        return {"alpha": self.alpha, "beta": self.beta, "gamma": self.gamma, "a": self.a}

    def key(self) -> tuple[float, float, float, float | None]:
        return (self.alpha, self.beta, self.gamma, self.a)

    def fdd_eta(self) -> Any:
        from fddflight.fdd.criteria import Eta

        return Eta(self.alpha, self.beta, self.gamma, self.a)

    def text(self) -> str:
        s = f"{_g(self.alpha)};{_g(self.beta)};{_g(self.gamma)}"
        return s + (f"; a={_g(self.a)}" if self.a is not None else "")


def _g(x: float | None) -> str:
    return "-" if x is None else f"{x:.4g}"


def nominal_eta(scenario: Scenario) -> EtaSpec:
    """The scenario's own eta (``fdd.evaluation``; the residual pole as configured)."""
    ev = scenario.fdd.evaluation
    return EtaSpec(
        "nominal", float(ev.alpha), float(ev.beta), float(ev.gamma_1ps), None, "scenario fdd"
    )


def load_eta_file(
    path: str | os.PathLike[str], scenario: Scenario, label: str | None = None
) -> EtaSpec:
    """An eta from a tuning result ``{"eta": {alpha, beta, gamma, a?}, "criteria": ...}``."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise WorstCaseError(f"{path}: cannot read an eta: {exc}") from None
    eta = data.get("eta") if isinstance(data, dict) else None
    if not isinstance(eta, dict) or not {"alpha", "beta", "gamma"} <= set(eta):
        raise WorstCaseError(f"{path}: no 'eta' with alpha, beta and gamma")
    try:
        alpha, beta, gamma = (float(eta[k]) for k in ("alpha", "beta", "gamma"))
        a = None if eta.get("a") is None else float(eta["a"])
    except (TypeError, ValueError):
        raise WorstCaseError(f"{path}: eta values must be numbers") from None
    if a is not None and scenario.fdd.residual.kind != "actuator_first_order":
        raise WorstCaseError(f"{path}: eta.a needs an actuator_first_order residual")
    if min(alpha, beta, gamma) < 0 or (alpha == 0 and beta == 0) or (a is not None and a <= 0):
        raise WorstCaseError(f"{path}: invalid eta {eta}")
    criteria = data.get("criteria") if isinstance(data.get("criteria"), dict) else None
    return EtaSpec(label or path.stem, alpha, beta, gamma, a, str(path), criteria)


def find_etas(scenario: Scenario, root: str | os.PathLike[str]) -> list[EtaSpec]:
    """Nominal first (``tuning/nominal.json`` when present), then every tuned eta.

    Tuned etas come from ``<root>/tuning/*.json`` files holding an ``eta`` mapping,
    in the order of ``scenario.tuning.problems``, then by name; other JSON files
    there (no ``eta``) are skipped.
    """
    tuning = Path(root) / "tuning"
    out = [nominal_eta(scenario)]
    if not tuning.is_dir():
        return out
    files = sorted(tuning.glob("*.json"))
    order = list(scenario.tuning.problems) if scenario.tuning is not None else []
    files.sort(key=lambda p: (order.index(p.stem) if p.stem in order else len(order), p.stem))
    for path in files:
        try:
            spec = load_eta_file(path, scenario)
        except WorstCaseError:
            continue
        if path.stem == "nominal":
            out[0] = spec
        else:
            out.append(spec)
    return out


# --------------------------------------------------------------------------- the search space


class Space:
    """The DE variables of one run set (``free``: fault-free runs, ``fault``: fault runs).

    Variables: the varying envelope axes (continuous, in their units) then the
    integer choices with more than one option: ``maneuver`` and ``disturbance`` for
    fault-free runs, ``fault`` and ``disturbance`` for fault runs (the disturbance
    index picks from the fault's own disturbances, modulo their number; each fault
    flies its own maneuver, as in the campaign).
    """

    def __init__(self, scenario: Scenario, kind: str) -> None:
        if kind not in ("free", "fault"):
            raise ValueError(kind)
        self.scenario = scenario
        self.kind = kind
        env = scenario.envelope
        self.axes = [ax for ax in ENVELOPE_AXES if env.range(ax)[0] < env.range(ax)[1]]
        self.fixed = {ax: env.range(ax)[0] for ax in ENVELOPE_AXES if ax not in self.axes}
        if kind == "free":
            first = ("maneuver", [m.id for m in scenario.maneuvers])
            n_dist = len(scenario.disturbances)
        else:
            first = ("fault", [f.id for f in scenario.faults])
            n_dist = max((len(scenario.fault_disturbances(f)) for f in scenario.faults), default=1)
        self.choices = [first, ("disturbance", list(range(n_dist)))]
        self.int_vars = [i for i, (_, opts) in enumerate(self.choices) if len(opts) > 1]
        lo = [env.range(ax)[0] for ax in self.axes] + [0.0] * len(self.int_vars)
        hi = [env.range(ax)[1] for ax in self.axes] + [
            float(len(self.choices[i][1]) - 1) for i in self.int_vars
        ]
        self.lower = np.array(lo, dtype=float)
        self.upper = np.array(hi, dtype=float)
        self.integrality = np.array([False] * len(self.axes) + [True] * len(self.int_vars))

    @property
    def n_vars(self) -> int:
        return len(self.lower)

    @property
    def empty(self) -> bool:
        return not (self.scenario.faults if self.kind == "fault" else self.scenario.maneuvers)

    @property
    def bounds(self) -> list[tuple[float, float]]:
        return list(zip(self.lower.tolist(), self.upper.tolist(), strict=True))

    def round(self, x: np.ndarray) -> np.ndarray:
        """``x`` as simulated: axes rounded to :data:`DECIMALS` and clipped, choices integral."""
        y = np.array(x, dtype=float)
        for i, ax in enumerate(self.axes):
            y[i] = min(max(round(float(y[i]), DECIMALS[ax]), self.lower[i]), self.upper[i])
        k = len(self.axes)
        y[k:] = np.clip(np.round(y[k:]), self.lower[k:], self.upper[k:])
        return y

    def from_unit(self, u: np.ndarray) -> np.ndarray:
        """Points (rows) from unit-cube samples: axes uniform, choices uniform integers."""
        u = np.atleast_2d(u)
        x = self.lower + u * (self.upper - self.lower)
        k = len(self.axes)
        n_opts = self.upper[k:] - self.lower[k:] + 1
        x[:, k:] = np.minimum(np.floor(u[:, k:] * n_opts), n_opts - 1)
        return x

    def run_for(self, x: np.ndarray) -> RunSpec:
        """The run of point ``x`` (id and seed as the campaign derives them)."""
        x = self.round(x)
        values = dict(self.fixed)
        values.update({ax: float(x[i]) for i, ax in enumerate(self.axes)})
        point = EnvelopePoint(**{ax: values[ax] for ax in ENVELOPE_AXES})
        idx = [0, 0]
        for j, i in enumerate(self.int_vars):
            idx[i] = int(x[len(self.axes) + j])
        sc = self.scenario
        if self.kind == "free":
            maneuver = sc.maneuvers[idx[0]]
            disturbance = sc.disturbances[idx[1]]
            return make_run(sc, point, maneuver, disturbance)
        fault = sc.faults[idx[0]]
        dists = sc.fault_disturbances(fault)
        disturbance = dists[idx[1] % len(dists)]
        return make_run(sc, point, sc.maneuver(fault.maneuver), disturbance, fault)

    def encode(self, values: Mapping[str, Any]) -> np.ndarray:
        """The variables of a run given its flat inputs (``altitude_ft``, ..., ids)."""
        x = [float(values[ax]) for ax in self.axes]
        sc = self.scenario
        if self.kind == "free":
            idx = [
                [m.id for m in sc.maneuvers].index(values["maneuver_id"]),
                [d.id for d in sc.disturbances].index(values["disturbance_id"]),
            ]
        else:
            fault = sc.fault(values["fault_id"])
            dists = [d.id for d in sc.fault_disturbances(fault)]
            idx = [[f.id for f in sc.faults].index(fault.id), dists.index(values["disturbance_id"])]
        x += [float(idx[i]) for i in self.int_vars]
        return np.array(x, dtype=float)


def _run_labels(run: RunSpec) -> dict[str, Any]:
    out: dict[str, Any] = run.point.as_dict()
    out.update(
        maneuver_id=run.maneuver.id,
        disturbance_id=run.disturbance.id,
        fault_id=None if run.fault is None else run.fault.id,
    )
    return out


# --------------------------------------------------------------------------- measuring points


@dataclass
class Measured:
    """What a backend returns for one run: status and, per eta label, the metrics.

    Metrics: ``max_theta`` (max over the run), and for fault runs ``max_theta_pre``
    (before t_f), ``window_max`` (on [t_f, t_f + t_d]) and ``t_det`` (detection time
    with the eta's J_th, ``inf`` when missed). NaN when the run has no usable trace.
    """

    status: str
    reason: str = ""
    mach: float | None = None
    metrics: dict[str, dict[str, float]] = field(default_factory=dict)


class Backend(Protocol):
    def measure(
        self, runs: Sequence[RunSpec], etas: Sequence[EtaSpec], jth: Mapping[str, float]
    ) -> list[Measured]: ...


def _nan_metrics(fault: bool) -> dict[str, float]:
    keys = ("max_theta", "max_theta_pre", "window_max", "t_det") if fault else ("max_theta",)
    return dict.fromkeys(keys, math.nan)


def default_residual(scenario: Scenario) -> tuple[Any, float | None]:
    """The scenario's residual generator (LinearResidual) and its k0 (None if not first order)."""
    from fddflight.fdd.residual import LinearResidual

    res = scenario.fdd.residual
    dt = scenario.sim.dt_s
    if res.kind == "actuator_first_order":
        return LinearResidual.actuator_first_order(a=res.a_1ps, k0=res.k0_1ps, dt=dt), res.k0_1ps
    return (
        LinearResidual.from_continuous(
            res.y_num, res.y_den, res.u_num, res.u_den, dt, method=res.method
        ),
        None,
    )


def trace_metrics(
    traces: Sequence[tuple[str, np.ndarray, np.ndarray, int | None]],
    etas: Sequence[EtaSpec],
    jth: Mapping[str, float],
    *,
    dt: float,
    t_d: float,
    residual: Any,
    k0: float | None,
) -> dict[str, dict[str, dict[str, float]]]:
    """Per-run metrics of logged ``(y, u)`` traces for every eta.

    Parameters
    ----------
    traces : sequence of (run_id, y, u, onset_row)
        ``onset_row`` None for a fault-free run; a fault run must extend past it.
    etas : sequence of EtaSpec
    jth : mapping label -> J_th
        Threshold of each eta for the detection time (missing: ``t_det`` is NaN).
    dt, t_d : float
        Sample time and detectability window [s].
    residual, k0
        Default residual generator and actuator gain (for an eta with a pole ``a``).

    Returns
    -------
    dict
        ``{run_id: {label: metrics}}`` (see :class:`Measured`); the same values as
        ``fddflight.fdd.criteria.evaluate`` gives per run (``free_max``,
        ``window_max``, ``detection_times``).
    """
    from fddflight.fdd.criteria import TraceSet, window_samples
    from fddflight.fdd.decision import detection_times

    out: dict[str, dict[str, dict[str, float]]] = {t[0]: {} for t in traces}
    if not traces:
        return out
    ts = TraceSet.from_runs(
        [t[1] for t in traces],
        [t[2] for t in traces],
        dt,
        [t[3] for t in traces],
        run_ids=[t[0] for t in traces],
        k0=k0,
        residual=residual,
    )
    nw = window_samples(t_d, dt)
    n = ts.n_samples
    lengths = ts.lengths
    onset = ts.onset
    col = np.arange(n)[None, :]
    valid = col < lengths[:, None]
    fault = ts.fault
    f_on, f_len = onset[fault], lengths[fault]
    in_window = (col >= f_on[:, None]) & (col < np.minimum(f_on + nw, f_len)[:, None])
    pre = col < f_on[:, None]
    for spec in etas:
        theta = ts.theta(spec.fdd_eta())
        tmax = np.where(valid, theta, -np.inf).max(axis=1)
        th_f = theta[fault]
        wmax = np.where(in_window, th_f, -np.inf).max(axis=1)
        pmax = np.where(pre, th_f, -np.inf).max(axis=1)
        thr = jth.get(spec.label)
        if thr is not None and math.isfinite(thr) and th_f.shape[0]:
            tdet = detection_times(th_f, f_on, thr, dt, f_len)
        else:
            tdet = np.full(th_f.shape[0], math.nan)
        for i, rid in enumerate(ts.run_ids[: ts.n_free]):
            out[rid][spec.label] = {"max_theta": float(tmax[i])}
        for j, rid in enumerate(ts.run_ids[ts.n_free :]):
            out[rid][spec.label] = {
                "max_theta": float(tmax[ts.n_free + j]),
                "max_theta_pre": float(pmax[j]) if np.isfinite(pmax[j]) else math.nan,
                "window_max": float(wmax[j]),
                "t_det": float(tdet[j]),
            }
    return out


class StoreBackend:
    """Measure runs from the stores: the campaign's (grid runs) or the worst-case one.

    A run already finished in the main store (a grid run) is read from there; any other
    is run with :func:`fddflight.campaign.batch.run_batch` into ``wc_root`` (which skips
    those already finished there). Traces are read back (``t_s, y_deg, u_deg, mach``)
    and every eta is evaluated on them.
    """

    def __init__(
        self,
        scenario: Scenario,
        main_root: str | os.PathLike[str],
        wc_root: str | os.PathLike[str],
        *,
        jobs: int | None = None,
        scheduler: str | None = None,
        quiet: bool = True,
        simulate: Callable[..., Any] | None = None,
        stats: BatchStats | None = None,
        pool: LocalPool | None = None,
    ) -> None:
        self.scenario = scenario
        self.pool = pool
        self.main_root = Path(main_root)
        self.wc_root = Path(wc_root)
        self.jobs = jobs
        self.scheduler = scheduler
        self.quiet = quiet
        self.simulate = simulate
        self.stats = stats if stats is not None else BatchStats()
        self.residual, self.k0 = default_residual(scenario)
        self.read_main = 0  # grid traces read from the main store
        self.read_wc = 0

    def measure(
        self, runs: Sequence[RunSpec], etas: Sequence[EtaSpec], jth: Mapping[str, float]
    ) -> list[Measured]:
        ids = [r.run_id for r in runs]
        main = finished_records(self.main_root, ids)
        rest = [r for r in runs if r.run_id not in main]
        records: dict[str, dict[str, Any]] = dict(main)
        if rest:
            recs = run_batch(
                rest,
                self.scenario.fdd,
                self.wc_root,
                self.jobs,
                self.scheduler,
                self.quiet,
                t_d_s=float(self.scenario.requirements.t_d_s),
                simulate=self.simulate,
                desc="worstcase",
                stats=self.stats,
                pool=self.pool,
            )
            records.update({r.run_id: rec for r, rec in zip(rest, recs, strict=True)})
        return self._from_records(runs, records, main, etas, jth)

    def _from_records(self, runs, records, main, etas, jth) -> list[Measured]:
        out: dict[str, Measured] = {}
        to_read: dict[Path, list[str]] = {}
        for run in runs:
            rec = records[run.run_id]
            m = Measured(str(rec.get("status")), str(rec.get("reason") or ""))
            out[run.run_id] = m
            if rec.get("trace_file") and m.status == "ok":
                # as the tuning: only runs that finished ok enter the criteria
                root = self.main_root if run.run_id in main else self.wc_root
                to_read.setdefault(Path(root), []).append(run.run_id)
        data: dict[str, dict[str, np.ndarray]] = {}
        for root, ids in to_read.items():
            for rid, cols in zip(ids, read_columns(root, ids, _SEARCH_READ_COLUMNS), strict=True):
                if isinstance(cols, str):
                    raise WorstCaseError(f"{root}: trace of {rid}: {cols}")
                data[rid] = cols
        self.read_main += sum(1 for rid in data if rid in main)
        self.read_wc += sum(1 for rid in data if rid not in main)
        traces = []
        for run in runs:
            cols = data.get(run.run_id)
            if cols is None or cols["t_s"].size == 0:
                continue
            t = cols["t_s"]
            mach = cols["mach"]
            out[run.run_id].mach = float(mach[0]) if np.isfinite(mach[0]) else None
            on = None if run.fault is None else onset_row(run.fault.onset_s, run.sim.dt_s)
            if on is not None and on >= t.size:
                continue  # ended before its fault: nothing to detect
            y, u = cols["y_deg"], cols["u_deg"]
            if not (np.all(np.isfinite(y)) and np.all(np.isfinite(u))):
                good = np.isfinite(y) & np.isfinite(u)
                stop = int(np.argmin(good)) if not good.all() else t.size
                if stop == 0 or (on is not None and on >= stop):
                    continue
                y, u = y[:stop], u[:stop]
            traces.append((run.run_id, y, u, on))
        sc = self.scenario
        metrics = trace_metrics(
            traces,
            etas,
            jth,
            dt=sc.sim.dt_s,
            t_d=float(sc.requirements.t_d_s),
            residual=self.residual,
            k0=self.k0,
        )
        for run in runs:
            m = out[run.run_id]
            got = metrics.get(run.run_id)
            m.metrics = got if got else {e.label: _nan_metrics(run.fault is not None) for e in etas}
        return [out[r.run_id] for r in runs]


# --------------------------------------------------------------------------- archive


@dataclass
class Point:
    """One evaluated point: its run, where it comes from and its metrics per eta."""

    run_id: str
    kind: str  # "free" | "fault"
    x: np.ndarray  # variables of its Space
    labels: dict[str, Any]  # axes, maneuver_id, disturbance_id, fault_id
    source: str  # "grid" | "search"
    found_by: str | None
    status: str
    reason: str
    mach: float | None
    metrics: dict[str, dict[str, float]]

    def value(self, label: str, metric: str) -> float:
        return self.metrics.get(label, {}).get(metric, math.nan)


def energy(point: Point, label: str, criterion: str, miss_value: float) -> float:
    """DE energy (minimised) of a point for one eta and criterion."""
    _, metric, sense = CRITERIA[criterion]
    v = point.value(label, metric)
    if criterion == "C_DT" and v == math.inf:
        v = miss_value
    if not math.isfinite(v):
        return PENALTY
    return -v if sense == "max" else v


class Archive:
    """Every point known, by run id, and the order they were asked for (per run set)."""

    def __init__(self, backend: Backend, etas: Sequence[EtaSpec], grid_ids: set[str]) -> None:
        self.backend = backend
        self.etas = list(etas)
        self.grid_ids = grid_ids
        self.points: dict[str, Point] = {}
        self.history: dict[str, list[str]] = {"free": [], "fault": []}
        self._seen: dict[str, set[str]] = {"free": set(), "fault": set()}
        self.jth: dict[str, float] = {}
        self.requested = 0
        #: grid runs by their rounded variables: a DE point equal to a grid point (up to
        #: the scaling round-off) is that grid run, even when the grid is not round
        self._grid_x: dict[tuple[str, tuple[float, ...]], list[tuple[np.ndarray, RunSpec]]] = {}

    def _lookup(self, space: Space, x: np.ndarray) -> RunSpec | None:
        x = np.asarray(x, dtype=float)
        for xg, run in self._grid_x.get((space.kind, tuple(space.round(x).tolist())), ()):
            span = np.maximum(space.upper - space.lower, 1.0)
            if np.all(np.abs(x - xg) <= 1e-9 * span):
                return run
        return None

    def evaluate(self, space: Space, xs: Iterable[np.ndarray], tag: str | None) -> list[Point]:
        runs = [self._lookup(space, x) or space.run_for(x) for x in xs]
        return self.evaluate_runs(space, runs, tag)

    def evaluate_runs(self, space: Space, runs: Sequence[RunSpec], tag: str | None) -> list[Point]:
        self.requested += len(runs)
        new: dict[str, RunSpec] = {}
        for r in runs:
            if r.run_id not in self.points and r.run_id not in new:
                new[r.run_id] = r
        if new:
            todo = list(new.values())
            measured = self.backend.measure(todo, self.etas, self.jth)
            for run, m in zip(todo, measured, strict=True):
                labels = _run_labels(run)
                source = "grid" if run.run_id in self.grid_ids else "search"
                if source == "grid":
                    xg = space.encode(labels)
                    key = (space.kind, tuple(space.round(xg).tolist()))
                    self._grid_x.setdefault(key, []).append((xg, run))
                self.points[run.run_id] = Point(
                    run.run_id,
                    space.kind,
                    space.encode(labels),
                    labels,
                    source,
                    tag if source == "search" else None,
                    m.status,
                    m.reason,
                    m.mach,
                    m.metrics,
                )
        hist, seen = self.history[space.kind], self._seen[space.kind]
        for r in runs:
            if r.run_id not in seen:
                seen.add(r.run_id)
                hist.append(r.run_id)
        return [self.points[r.run_id] for r in runs]

    def of_kind(self, kind: str, ids: Iterable[str] | None = None) -> list[Point]:
        if ids is None:
            return [p for p in self.points.values() if p.kind == kind]
        return [self.points[i] for i in ids]


# --------------------------------------------------------------------------- DE search


@dataclass
class SearchLog:
    """What one search did."""

    label: str
    criterion: str
    skipped: str | None = None
    population: int = 0
    generations: int = 0
    evaluations: int = 0  # points asked for (DE + refine)
    new_points: int = 0  # points not known before this search
    seeds_from_archive: int = 0
    message: str = ""
    de_best: float | None = None
    refine_best: float | None = None
    refine_evaluations: int = 0
    seconds: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def _space_seed(scenario_seed: int, kind: str) -> int:
    digest = hashlib.sha256(f"fddflight-worstcase:{int(scenario_seed)}:{kind}".encode()).digest()
    return int.from_bytes(digest[:4], "big")


def _search(
    space: Space,
    criterion: str,
    spec: EtaSpec,
    archive: Archive,
    options: WorstCaseOptions,
    seed: int,
    miss_value: float,
    log: Callable[[str], None],
) -> SearchLog:
    from scipy.optimize import differential_evolution
    from scipy.stats import qmc

    label = spec.label
    out = SearchLog(label, criterion)
    t0 = time.perf_counter()
    known_before = len(archive.points)
    asked_before = archive.requested
    D = space.n_vars
    if D == 0:
        out.skipped = "no variable: the grid is the whole domain"
        return out
    npop = max(5, int(options.popsize) * max(1, len(space.axes)))
    out.population = npop

    def e(p: Point) -> float:
        return energy(p, label, criterion, miss_value)

    # initial population: the best known points, then a shared Latin hypercube
    known = [p for p in archive.of_kind(space.kind, archive.history[space.kind]) if e(p) < PENALTY]
    known.sort(key=lambda p: (e(p), p.run_id))
    n_seed = min(len(known), (npop + 1) // 2)
    seeds = [p.x for p in known[:n_seed]]
    out.seeds_from_archive = n_seed
    fill = space.from_unit(qmc.LatinHypercube(d=D, seed=seed).random(npop))[: npop - n_seed]
    init = np.vstack(seeds + [fill]) if seeds else fill
    tag = f"{label}:{criterion}"
    state = {"gen": 0, "stop": False}

    def func(X: np.ndarray) -> np.ndarray:
        pts = archive.evaluate(space, X.T, tag)
        values = np.array([e(p) for p in pts])
        if criterion == "C_DT" and np.any(values <= -miss_value):
            state["stop"] = True
        return values

    def callback(intermediate_result: Any) -> bool:
        state["gen"] += 1
        return bool(state["stop"])

    res = differential_evolution(
        func,
        space.bounds,
        maxiter=int(options.maxiter),
        popsize=int(options.popsize),
        tol=DE_TOL,
        mutation=DE_MUTATION,
        recombination=DE_RECOMBINATION,
        rng=seed,
        callback=callback,
        polish=False,
        init=init,
        updating="deferred",
        vectorized=True,
        integrality=space.integrality,
    )
    out.generations = int(res.nit)
    out.message = str(res.message)
    best = min(
        archive.of_kind(space.kind, archive.history[space.kind]), key=lambda p: (e(p), p.run_id)
    )
    out.de_best = _sense_value(e(best), criterion, miss_value)
    if options.refine and space.axes and not state["stop"] and e(best) < PENALTY:
        best, n = _refine(space, best, e, archive, f"{tag}:refine")
        out.refine_evaluations = n
        out.refine_best = _sense_value(e(best), criterion, miss_value)
    out.new_points = len(archive.points) - known_before
    out.evaluations = archive.requested - asked_before
    out.seconds = round(time.perf_counter() - t0, 3)
    log(
        f"  {label} {criterion}: {out.generations} generations x {npop}, "
        f"{out.evaluations} evaluations, {out.new_points} new points, best "
        f"{_fmt(out.refine_best if out.refine_best is not None else out.de_best)} "
        f"({out.seconds:.1f} s)"
    )
    return out


def _sense_value(en: float, criterion: str, miss_value: float) -> float | None:
    if en >= PENALTY:
        return None
    v = -en if CRITERIA[criterion][2] == "max" else en
    return math.inf if criterion == "C_DT" and v >= miss_value else v


def _refine(
    space: Space, best: Point, e: Callable[[Point], float], archive: Archive, tag: str
) -> tuple[Point, int]:
    """Bounded compass search on the continuous axes (one parallel batch per step)."""
    k = len(space.axes)
    x = best.x.copy()
    cur, e_cur = best, e(best)
    step = REFINE_STEP0
    span = space.upper[:k] - space.lower[:k]
    n = 0
    for _ in range(REFINE_STEPS):
        polls = []
        for i in range(k):
            for s in (1.0, -1.0):
                y = x.copy()
                y[i] = x[i] + s * step * span[i]
                y = space.round(y)
                if not np.array_equal(y, x) and not any(np.array_equal(y, p) for p in polls):
                    polls.append(y)
        if not polls:
            break
        pts = archive.evaluate(space, polls, tag)
        n += len(pts)
        j = min(range(len(pts)), key=lambda i: (e(pts[i]), pts[i].run_id))
        if e(pts[j]) < e_cur:
            cur, e_cur, x = pts[j], e(pts[j]), pts[j].x.copy()
        else:
            step /= 2
    return cur, n


def _fmt(v: float | None) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    if v == math.inf:
        return "inf"
    return f"{v:.4g}"


# --------------------------------------------------------------------------- orchestration


@dataclass
class WorstCaseResult:
    """Per eta: grid and continuous values, worst points, searches; plus bookkeeping."""

    rows: list[dict[str, Any]]
    archive: Archive
    searches: list[SearchLog]
    seconds: float = 0.0
    stats: BatchStats | None = None
    paths: dict[str, str] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def row(self, label: str) -> dict[str, Any]:
        for r in self.rows:
            if r["eta"] == label:
                return r
        raise KeyError(label)


def _extreme(
    points: Sequence[Point], label: str, criterion: str, miss_value: float
) -> tuple[float, Point | None]:
    best: Point | None = None
    best_e = PENALTY
    for p in sorted(points, key=lambda p: p.run_id):
        en = energy(p, label, criterion, miss_value)
        if en < best_e:
            best, best_e = p, en
    if best is None:
        return math.nan, None
    v = _sense_value(best_e, criterion, miss_value)
    return (math.nan if v is None else v), best


def worst_case(
    scenario: Scenario,
    etas: Sequence[EtaSpec],
    backend: Backend,
    *,
    search: Sequence[str] | None = None,
    options: WorstCaseOptions | None = None,
    grid_runs: Sequence[RunSpec] | None = None,
    extra_points: Callable[[Archive], None] | None = None,
    log: Callable[[str], None] = lambda s: None,
) -> WorstCaseResult:
    """Run the searches; the core of :func:`run_worstcase`, with any backend.

    Parameters
    ----------
    scenario : Scenario
    etas : sequence of EtaSpec
        Every eta evaluated on every point (Table 2 has a row per eta).
    backend : Backend
        Measures runs (:class:`StoreBackend`, or a fake in tests).
    search : sequence of str, optional
        Labels of the etas searched (default: all); the others still get their values
        over every point known.
    options : WorstCaseOptions, optional
        Default ``scenario.worstcase_options``.
    grid_runs : sequence of RunSpec, optional
        The grid Pi_N (default: every run of the campaign, ``expand.iter_runs``).
    extra_points : callable, optional
        Called with the archive once the searches are done, to add points known from
        earlier calls (:class:`StoreBackend` stores), before the final values.
    log : callable
        Progress lines.
    """
    t0 = time.perf_counter()
    options = options or scenario.worstcase_options
    search = [e.label for e in etas] if search is None else list(search)
    grid = list(iter_runs(scenario)) if grid_runs is None else list(grid_runs)
    archive = Archive(backend, etas, {r.run_id for r in grid})
    spaces = {k: Space(scenario, k) for k in ("free", "fault")}
    eps = float(scenario.requirements.eps)
    miss_value = float(scenario.sim.duration_s) + 1.0

    # the grid: fault-free runs first (J_f gives J_th), then the fault runs
    free_grid = [r for r in grid if r.fault is None]
    fault_grid = [r for r in grid if r.fault is not None]
    log(f"worstcase: grid {len(free_grid)} fault-free + {len(fault_grid)} fault runs")
    archive.evaluate_runs(spaces["free"], free_grid, None)
    grid_vals: dict[str, dict[str, Any]] = {}
    for spec in etas:
        j_f, p = _extreme(archive.of_kind("free"), spec.label, "J_f", miss_value)
        grid_vals[spec.label] = {"J_f": j_f, "J_f_point": p}
        archive.jth[spec.label] = (1.0 + eps) * j_f if math.isfinite(j_f) else math.nan
    archive.evaluate_runs(spaces["fault"], fault_grid, None)
    grid_fault = archive.of_kind("fault")
    for spec in etas:
        for crit in ("J_d", "C_DT"):
            v, p = _extreme(grid_fault, spec.label, crit, miss_value)
            grid_vals[spec.label][crit] = v
            grid_vals[spec.label][f"{crit}_point"] = p

    # the searches
    logs: list[SearchLog] = []
    for kind in ("free", "fault"):
        space = spaces[kind]
        if space.empty:
            continue
        seed = _space_seed(scenario.seed, kind)
        for spec in etas:
            if spec.label not in search:
                continue
            for crit, (k, _, _) in CRITERIA.items():
                if k != kind:
                    continue
                if crit == "C_DT" and grid_vals[spec.label]["C_DT"] == math.inf:
                    sl = SearchLog(spec.label, crit, skipped="C_DT already infinite on the grid")
                    log(f"  {spec.label} {crit}: skipped ({sl.skipped})")
                    logs.append(sl)
                    continue
                if crit == "C_DT" and not math.isfinite(archive.jth.get(spec.label, math.nan)):
                    logs.append(SearchLog(spec.label, crit, skipped="no J_th"))
                    continue
                logs.append(_search(space, crit, spec, archive, options, seed, miss_value, log))

    if extra_points is not None:
        extra_points(archive)

    # the values over every point known
    rows = []
    for spec in etas:
        g = grid_vals[spec.label]
        row: dict[str, Any] = {
            "eta": spec.label,
            "alpha": spec.alpha,
            "beta": spec.beta,
            "gamma": spec.gamma,
            "a": spec.a,
            "source": spec.source,
            "J_th": archive.jth.get(spec.label),
            "J_f_grid": g["J_f"],
            "J_d_grid": g["J_d"],
            "C_DT_grid": g["C_DT"],
            "worst": {},
            "grid_worst": {},
            "searched": spec.label in search,
        }
        for crit, (kind, _, _) in CRITERIA.items():
            v, p = _extreme(archive.of_kind(kind), spec.label, crit, miss_value)
            row[f"{crit}_cont"] = v
            row["worst"][crit] = _point_summary(p, spec.label, crit)
            row["grid_worst"][crit] = _point_summary(g.get(f"{crit}_point"), spec.label, crit)
        row["C_RB_grid"] = _ratio(row["J_f_grid"], row["J_d_grid"])
        row["C_RB_cont"] = _ratio(row["J_f_cont"], row["J_d_cont"])
        jth = row["J_th"]
        row["false_alarm_cont"] = bool(jth is not None and row["J_f_cont"] > jth)
        fault_pts = archive.of_kind("fault")
        row["missed_cont"] = sum(1 for p in fault_pts if p.value(spec.label, "t_det") == math.inf)
        row["missed_grid"] = sum(
            1 for p in fault_pts if p.source == "grid" and p.value(spec.label, "t_det") == math.inf
        )
        row["tuning"] = dict(spec.tuning) if spec.tuning else None
        rows.append(row)
    result = WorstCaseResult(rows, archive, logs, seconds=time.perf_counter() - t0)
    bad: dict[str, int] = {}
    for p in archive.points.values():
        if p.status != "ok":
            bad[f"{p.source} {p.status}"] = bad.get(f"{p.source} {p.status}", 0) + 1
    if bad:
        result.notes.append(
            "points that did not finish ok, left out of the criteria (see points.parquet): "
            + ", ".join(f"{k} {v}" for k, v in sorted(bad.items()))
        )
    return result


def _ratio(j_f: float, j_d: float) -> float:
    if not (math.isfinite(j_f) and math.isfinite(j_d)):
        return math.nan
    return j_f / j_d if j_d > 0 else math.inf


def _point_summary(p: Point | None, label: str, criterion: str) -> dict[str, Any] | None:
    if p is None:
        return None
    metric = CRITERIA[criterion][1]
    return {
        "value": p.value(label, metric),
        "run_id": p.run_id,
        "source": p.source,
        "found_by": p.found_by,
        **p.labels,
        "mach": p.mach,
        "status": p.status,
    }


# --------------------------------------------------------------------------- outputs


def _num(v: Any, digits: int = 4) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        if math.isnan(v):
            return "n/a"
        if v == math.inf:
            return "inf"
        return f"{v:.{digits}g}"
    return str(v)


def _secs(v: Any) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    if v == math.inf:
        return "inf (missed)"
    return f"{v:.2f} s"


def _json_safe(obj: Any) -> Any:
    if isinstance(obj, float):
        if math.isnan(obj):
            return None
        if math.isinf(obj):
            return "inf" if obj > 0 else "-inf"
        return obj
    if isinstance(obj, dict):
        return {str(k): _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, np.generic):
        return _json_safe(obj.item())
    return obj


def _choice_text(w: Mapping[str, Any]) -> str:
    if w.get("fault_id"):
        return f"{w['fault_id']} ({w['maneuver_id']})"
    return str(w.get("maneuver_id"))


def table2_markdown(result: WorstCaseResult, scenario: Scenario) -> str:
    """Table 2 as Markdown: criteria on Pi_N and Pi, then the worst points."""
    eps = scenario.requirements.eps
    lines = [
        f"# Table 2: worst case over the continuous envelope (scenario {scenario.name})",
        "",
        f"J_th = (1 + eps) J_f(Pi_N) with eps = {eps:g} (the grid-tuned threshold); "
        "C_RB = J_f / J_d; C_DT is the worst detection time with that J_th. Pi_N: the "
        f"campaign's grid ({len(scenario.points())} points); Pi: the continuous envelope "
        "(grid and every point the searches evaluated).",
        "",
        "| eta | alpha;beta;gamma | C_RB(Pi_N) | C_RB(Pi) | C_DT(Pi_N) | C_DT(Pi) | "
        "J_f(Pi_N) | J_f(Pi) | J_d(Pi_N) | J_d(Pi) | J_th |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in result.rows:
        spec_txt = f"{_g(r['alpha'])};{_g(r['beta'])};{_g(r['gamma'])}"
        if r["a"] is not None:
            spec_txt += f"; a={_g(r['a'])}"
        lines.append(
            f"| {r['eta']} | {spec_txt} | {_num(r['C_RB_grid'], 3)} | {_num(r['C_RB_cont'], 3)} | "
            f"{_secs(r['C_DT_grid'])} | {_secs(r['C_DT_cont'])} | {_num(r['J_f_grid'])} | "
            f"{_num(r['J_f_cont'])} | {_num(r['J_d_grid'])} | {_num(r['J_d_cont'])} | "
            f"{_num(r['J_th'])} |"
        )
    lines += [
        "",
        "Worst points over Pi (value: max theta for J_f, window max of theta for J_d, "
        "detection time [s] for C_DT; found: grid, or the search that first evaluated it):",
        "",
        "| eta | criterion | value | altitude [ft] | CAS [kt] | Mach | mass [t] | CG [% MAC] | "
        "maneuver / fault | disturbance | found | run id |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in result.rows:
        for crit in CRITERIA:
            w = r["worst"].get(crit)
            if w is None:
                continue
            val = _secs(w["value"]) if crit == "C_DT" else _num(w["value"])
            lines.append(
                f"| {r['eta']} | {crit} | {val} | {w['altitude_ft']:.0f} | {w['cas_kt']:.2f} | "
                f"{_num(w['mach'], 3)} | {w['mass_t']:.3f} | {w['cg_mac']:.2f} | "
                f"{_choice_text(w)} | {w['disturbance_id']} | {w['found_by'] or w['source']} | "
                f"`{w['run_id']}` |"
            )
    flags = []
    for r in result.rows:
        if r["false_alarm_cont"]:
            flags.append(
                f"- {r['eta']}: J_f(Pi) = {_num(r['J_f_cont'])} exceeds J_th = {_num(r['J_th'])}: "
                "the grid threshold gives a false alarm somewhere in the continuous envelope."
            )
        if r["missed_cont"]:
            flags.append(
                f"- {r['eta']}: {r['missed_cont']} fault point(s) not detected with J_th "
                f"({r['missed_grid']} of them on the grid)."
            )
        if not r["searched"]:
            flags.append(f"- {r['eta']}: not searched in this call (values over the points known).")
    skipped = [s for s in result.searches if s.skipped]
    for s in skipped:
        flags.append(f"- {s.label} {s.criterion}: not searched ({s.skipped}).")
    flags += [f"- {n}" for n in result.notes]
    if flags:
        lines += ["", "Notes:", "", *flags]
    return "\n".join(lines) + "\n"


TABLE2_COLUMNS = (
    "eta",
    "alpha",
    "beta",
    "gamma",
    "a",
    "J_th",
    "C_RB_grid",
    "C_RB_cont",
    "C_DT_grid",
    "C_DT_cont",
    "J_f_grid",
    "J_f_cont",
    "J_d_grid",
    "J_d_cont",
    "false_alarm_cont",
    "missed_cont",
    "missed_grid",
)
WORST_FIELDS = (
    "value",
    "altitude_ft",
    "cas_kt",
    "mach",
    "mass_t",
    "cg_mac",
    "maneuver_id",
    "disturbance_id",
    "fault_id",
    "source",
    "found_by",
    "run_id",
)


def table2_csv(result: WorstCaseResult) -> str:
    """Table 2 as CSV: one row per eta; worst points as ``worst_<criterion>_<field>``."""
    header = list(TABLE2_COLUMNS)
    for crit in CRITERIA:
        header += [f"worst_{crit}_{f}" for f in WORST_FIELDS]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in result.rows:
        row = [_csv_val(r.get(c)) for c in TABLE2_COLUMNS]
        for crit in CRITERIA:
            pt = r["worst"].get(crit) or {}
            row += [_csv_val(pt.get(f)) for f in WORST_FIELDS]
        w.writerow(row)
    return buf.getvalue()


def _csv_val(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, float):
        if math.isnan(v):
            return ""
        if math.isinf(v):
            return "inf"
        return repr(v)
    return v


POINT_COLUMNS = (
    "run_id",
    "kind",
    "source",
    "found_by",
    "status",
    "reason",
    "altitude_ft",
    "cas_kt",
    "mass_t",
    "cg_mac",
    "mach",
    "maneuver_id",
    "disturbance_id",
    "fault_id",
    "eta",
    "alpha",
    "beta",
    "gamma",
    "a",
    "J_th",
    "max_theta",
    "max_theta_pre",
    "window_max",
    "t_det",
    "detected",
)


def points_table(result: WorstCaseResult) -> Any:
    """``points.parquet`` as an Arrow table: one row per (point, eta); see docs/worstcase.md."""
    import pyarrow as pa

    cols: dict[str, list[Any]] = {c: [] for c in POINT_COLUMNS}
    etas = result.archive.etas
    jth = result.archive.jth
    for p in sorted(result.archive.points.values(), key=lambda p: (p.kind, p.source, p.run_id)):
        for spec in etas:
            m = p.metrics.get(spec.label, {})
            cols["run_id"].append(p.run_id)
            cols["kind"].append(p.kind)
            cols["source"].append(p.source)
            cols["found_by"].append(p.found_by)
            cols["status"].append(p.status)
            cols["reason"].append(p.reason or None)
            for ax in ENVELOPE_AXES:
                cols[ax].append(float(p.labels[ax]))
            cols["mach"].append(p.mach)
            cols["maneuver_id"].append(p.labels["maneuver_id"])
            cols["disturbance_id"].append(p.labels["disturbance_id"])
            cols["fault_id"].append(p.labels["fault_id"])
            cols["eta"].append(spec.label)
            cols["alpha"].append(spec.alpha)
            cols["beta"].append(spec.beta)
            cols["gamma"].append(spec.gamma)
            cols["a"].append(spec.a)
            cols["J_th"].append(_finite_or_none(jth.get(spec.label)))
            for k in ("max_theta", "max_theta_pre", "window_max", "t_det"):
                v = m.get(k)
                cols[k].append(
                    None if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)
                )
            t = m.get("t_det")
            cols["detected"].append(
                None if p.kind == "free" or t is None or math.isnan(t) else bool(math.isfinite(t))
            )
    types = {
        "altitude_ft": pa.float64(),
        "cas_kt": pa.float64(),
        "mass_t": pa.float64(),
        "cg_mac": pa.float64(),
        "mach": pa.float64(),
        "alpha": pa.float64(),
        "beta": pa.float64(),
        "gamma": pa.float64(),
        "a": pa.float64(),
        "J_th": pa.float64(),
        "max_theta": pa.float64(),
        "max_theta_pre": pa.float64(),
        "window_max": pa.float64(),
        "t_det": pa.float64(),
        "detected": pa.bool_(),
    }
    arrays = {c: pa.array(v, type=types.get(c, pa.string())) for c, v in cols.items()}
    return pa.table(arrays)


def _finite_or_none(v: Any) -> float | None:
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def write_outputs(
    result: WorstCaseResult, scenario: Scenario, out_dir: Path, summary: Mapping[str, Any]
) -> dict[str, str]:
    """table2.md/csv, points.parquet, etas/<label>.json and summary.json (atomically)."""
    import pyarrow.parquet as pq

    from fddflight.store import atomic_write_bytes, atomic_write_with

    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {
        "table2_md": out_dir / "table2.md",
        "table2_csv": out_dir / "table2.csv",
        "points": out_dir / "points.parquet",
        "summary": out_dir / "summary.json",
    }
    atomic_write_bytes(paths["table2_md"], table2_markdown(result, scenario).encode())
    atomic_write_bytes(paths["table2_csv"], table2_csv(result).encode())
    table = points_table(result)
    atomic_write_with(paths["points"], lambda tmp: pq.write_table(table, tmp, compression="zstd"))
    etas_dir = out_dir / "etas"
    etas_dir.mkdir(exist_ok=True)
    by_label: dict[str, list[SearchLog]] = {}
    for s in result.searches:
        by_label.setdefault(s.label, []).append(s)
    for row in result.rows:
        data = {**row, "searches": [s.as_dict() for s in by_label.get(row["eta"], [])]}
        path = etas_dir / f"{row['eta']}.json"
        atomic_write_bytes(path, (json.dumps(_json_safe(data), indent=2) + "\n").encode())
        paths[f"eta_{row['eta']}"] = path
    atomic_write_bytes(
        paths["summary"], (json.dumps(_json_safe(dict(summary)), indent=2) + "\n").encode()
    )
    return {k: str(v) for k, v in paths.items()}


# --------------------------------------------------------------------------- entry points


def _stored_points(scenario: Scenario, backend: StoreBackend) -> Callable[[Archive], None]:
    """Add the points of earlier calls (records in the worst-case store) to the archive.

    Their ``found_by`` comes from the previous ``points.parquet`` (``earlier`` if unknown).
    """
    from fddflight.store import iter_records

    tags = _previous_tags(backend.wc_root / "points.parquet")

    def add(archive: Archive) -> None:
        spaces = {k: Space(scenario, k) for k in ("free", "fault")}
        todo: dict[tuple[str, str], list[RunSpec]] = {}
        for rec in iter_records(backend.wc_root):
            rid = rec["run_id"]
            if rid in archive.points or rec.get("status") == "error":
                continue
            run = _run_from_record(scenario, spaces, rec)
            if run is None or run.run_id != rid:
                continue  # not a point of this scenario's spaces
            kind = "fault" if run.fault is not None else "free"
            todo.setdefault((kind, tags.get(rid) or "earlier"), []).append(run)
        for (kind, tag), runs in sorted(todo.items()):
            for i in range(0, len(runs), 256):
                archive.evaluate_runs(spaces[kind], runs[i : i + 256], tag)

    return add


def _previous_tags(path: Path) -> dict[str, str]:
    try:
        import pyarrow.parquet as pq

        t = pq.read_table(path, columns=["run_id", "found_by"])
    except Exception:  # noqa: BLE001 - no or unreadable earlier table: no tags
        return {}
    return {
        r: f
        for r, f in zip(
            t.column("run_id").to_pylist(), t.column("found_by").to_pylist(), strict=True
        )
        if f
    }


def _run_from_record(
    scenario: Scenario, spaces: Mapping[str, Space], rec: Mapping[str, Any]
) -> RunSpec | None:
    try:
        kind = "fault" if rec.get("fault_id") else "free"
        space = spaces[kind]
        if space.empty:
            return None
        x = space.encode(rec)
        run = space.run_for(x)
        fixed_ok = all(float(rec[ax]) == v for ax, v in space.fixed.items())
        return run if fixed_ok else None
    except (KeyError, ValueError, TypeError):
        return None


def scenario_of_store(root: Path) -> Scenario:
    """The scenario a campaign folder was run with; refused if made by another plant."""
    from fddflight.campaign.expand import campaign_identity
    from fddflight.store import Store, StoreError

    try:
        store = Store.open(root)
        scenario = store.scenario()
    except StoreError as exc:
        raise WorstCaseError(str(exc)) from None
    if campaign_identity(scenario)[2] != store.scenario_hash:
        raise WorstCaseError(
            f"{root}: the results were made by another scenario or plant "
            "version: rerun the campaign (--restart)"
        )
    return scenario


def run_worstcase(
    store_dir: str | os.PathLike[str],
    *,
    scenario: Scenario | None = None,
    etas: Sequence[str | os.PathLike[str]] | None = None,
    jobs: int | None = None,
    scheduler: str | None = None,
    quiet: bool = False,
    simulate: Callable[..., Any] | None = None,
    options: WorstCaseOptions | None = None,
    lock_main: bool = True,
    stream: TextIO | None = None,
) -> WorstCaseResult:
    """The worst-case stage on a finished campaign in ``store_dir`` (``results/<name>``).

    Parameters
    ----------
    store_dir : path
        The campaign's results folder (its grid runs must be there).
    scenario : Scenario, optional
        Default: the one in the folder's manifest.
    etas : sequence of str or path, optional
        Which etas to search: ``"nominal"`` or a tuning JSON file (``{"eta": ...}``).
        Default: the nominal and every ``tuning/*.json``. Table 2 always lists the
        nominal and every tuned eta, with values over every point known.
    jobs, scheduler : optional
        Parallel simulations (local processes, ``"local"`` Dask or a scheduler address).
    quiet : bool
        No progress.
    simulate : callable, optional
        Replaces the JSBSim plant (tests).
    options : WorstCaseOptions, optional
        Default ``scenario.worstcase_options``.
    lock_main : bool
        Hold the campaign folder's lock (False when called from inside the campaign,
        which holds it).
    stream : text stream, optional
        Where progress goes (default stderr).
    """
    from fddflight.campaign.expand import campaign_identity
    from fddflight.store import Store

    root = Path(store_dir)
    if scenario is None:
        scenario = scenario_of_store(root)
    options = options or scenario.worstcase_options
    out = stream or sys.stderr

    def log(msg: str) -> None:
        if not quiet:
            print(msg, file=out, flush=True)

    all_etas = find_etas(scenario, root)
    if etas is None:
        selected = [e.label for e in all_etas]
    else:
        selected = []
        for item in etas:
            if str(item) == "nominal":
                selected.append("nominal")
                continue
            spec = load_eta_file(item, scenario)
            match = [e for e in all_etas if e.label == spec.label]
            if match and match[0].key() != spec.key():
                spec = load_eta_file(item, scenario, label=f"{spec.label}_file")
            if not any(e.label == spec.label for e in all_etas):
                all_etas.append(spec)
            selected.append(spec.label)
    grid = list(iter_runs(scenario))
    Store(root, {}).require_intact(r.run_id for r in grid)  # a damaged trace: refuse, named
    done = finished_records(root, (r.run_id for r in grid))
    if not done:
        raise WorstCaseError(f"{root}: no finished campaign runs: run the campaign first")
    grid = [r for r in grid if r.run_id in done]
    wc_root = root / WORSTCASE_DIR
    name, data, digest = campaign_identity(scenario)
    wc_store = Store.open_for(
        wc_root,
        name=name,
        scenario=data,
        scenario_hash=digest,
        extra={"expand_version": EXPAND_VERSION, "kind": "worstcase"},
    )
    main_store = Store.open(root)
    stats = BatchStats()
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    lock = main_store.locked() if lock_main else contextlib.nullcontext()
    with contextlib.ExitStack() as stack:
        stack.enter_context(lock)
        stack.enter_context(wc_store.locked())
        wc_store.clean_temp()
        pool = stack.enter_context(campaign_pool(jobs)) if scheduler is None else None
        address = _dask_address(stack, scheduler, jobs)
        backend = StoreBackend(
            scenario,
            root,
            wc_root,
            jobs=jobs,
            scheduler=address,
            quiet=True,
            simulate=simulate,
            stats=stats,
            pool=pool,
        )
        log(
            f"worstcase {name}: etas {', '.join(e.label for e in all_etas)}; searching "
            f"{', '.join(selected)}; maxiter {options.maxiter}, popsize {options.popsize}, "
            f"refine {options.refine}"
        )
        result = worst_case(
            scenario,
            all_etas,
            backend,
            search=selected,
            options=options,
            grid_runs=grid,
            extra_points=_stored_points(scenario, backend),
            log=log,
        )
        result.stats = stats
        result.seconds = time.perf_counter() - t0
        _merge_earlier_searches(result, wc_root)
        _cross_check(result)
        wall = result.seconds
        summary = {
            "scenario": name,
            "scenario_hash": digest,
            "etas": [e.eta | {"label": e.label, "source": e.source} for e in all_etas],
            "searched": selected,
            "options": options.model_dump(),
            "design": {
                "de_tol": DE_TOL,
                "mutation": DE_MUTATION,
                "recombination": DE_RECOMBINATION,
                "refine_steps": REFINE_STEPS,
                "refine_step0": REFINE_STEP0,
                "decimals": DECIMALS,
            },
            "points": {
                "grid": sum(1 for p in result.archive.points.values() if p.source == "grid"),
                "search": sum(1 for p in result.archive.points.values() if p.source == "search"),
            },
            "evaluations": result.archive.requested,
            "simulated": stats.simulated,
            "reused_from_store": stats.reused,
            "simulation_statuses": stats.counts,
            "simulation_wall_time_s": round(stats.wall_time_s, 3),
            "wall_time_s": round(wall, 3),
            "parent_cpu_s": round(time.process_time() - cpu0, 3),
            "jobs": jobs or os.cpu_count(),
            "scheduler": scheduler,
            "searches": [s.as_dict() for s in result.searches],
        }
        result.paths = write_outputs(result, scenario, wc_root, summary)
        wc_store.update_manifest(
            last_worstcase={
                "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                "simulated": stats.simulated,
                "wall_time_s": round(wall, 3),
                "searched": selected,
            }
        )
    log(
        f"worstcase: {stats.simulated} new simulations ({stats.reused} reused from the store), "
        f"{len(result.archive.points)} points, {wall:.1f} s; tables in {wc_root}"
    )
    return result


def _dask_address(stack: contextlib.ExitStack, scheduler: str | None, jobs: int | None) -> Any:
    """The scheduler to give each batch: ``"local"`` starts one LocalCluster for all."""
    if scheduler != "local":
        return scheduler
    import logging

    import dask
    from distributed import LocalCluster

    n = max(1, jobs or os.cpu_count() or 1)
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
        cluster = LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",
            silence_logs=logging.ERROR,
        )
    stack.enter_context(cluster)
    return cluster.scheduler_address


def _merge_earlier_searches(result: WorstCaseResult, wc_root: Path) -> None:
    """Keep the search logs of etas not searched now from their earlier etas/<label>.json."""
    searched = {s.label for s in result.searches}
    for row in result.rows:
        if row["eta"] in searched:
            continue
        path = wc_root / "etas" / f"{row['eta']}.json"
        try:
            old = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if [old.get(k) for k in ("alpha", "beta", "gamma", "a")] != [
            row[k] for k in ("alpha", "beta", "gamma", "a")
        ]:
            continue
        for s in old.get("searches") or []:
            try:
                result.searches.append(SearchLog(**s))
            except TypeError:
                continue
        row["searched"] = bool(old.get("searches"))


def _cross_check(result: WorstCaseResult) -> None:
    """Note where a tuning file's grid criteria differ from the ones recomputed here."""
    for row in result.rows:
        tun = row.get("tuning") or {}
        for ours, theirs in (("J_f_grid", "J_f"), ("J_d_grid", "J_d"), ("C_DT_grid", "C_DT")):
            v = tun.get(theirs)
            if isinstance(v, int | float) and math.isfinite(float(v)):
                mine = row[ours]
                if not (
                    math.isfinite(mine) and math.isclose(mine, float(v), rel_tol=1e-6, abs_tol=1e-9)
                ):
                    result.notes.append(
                        f"{row['eta']}: {theirs} on the grid is {_num(float(v), 6)} in "
                        f"{row['source']} but {_num(mine, 6)} recomputed here"
                    )


def run_stage(ctx: Any) -> str:
    """The ``worstcase`` stage of ``fddflight campaign run`` (``ctx``: a StageContext)."""
    root = Path(ctx.store.root)
    result = run_worstcase(
        root,
        scenario=ctx.scenario,
        jobs=ctx.jobs,
        scheduler=ctx.scheduler,
        quiet=ctx.quiet,
        simulate=getattr(ctx, "simulate", None),
        lock_main=False,
    )
    if not ctx.quiet:
        print(Path(result.paths["table2_md"]).read_text(), end="", flush=True)
    stats = result.stats or BatchStats()
    return (
        f"{len(result.rows)} etas, {stats.simulated} new runs, "
        f"{result.seconds:.0f} s: {Path(result.paths['table2_md']).relative_to(root)}"
    )
