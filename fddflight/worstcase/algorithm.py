"""The search algorithm: differential evolution, its termination, the compass refinement,
and the driver over every eta and criterion (:func:`worst_case`)."""

from __future__ import annotations

import hashlib
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np

from fddflight.evidence import LabelledEta
from fddflight.evidence.encoding import fmt_num
from fddflight.execution.batch import (
    BatchStats,
)
from fddflight.execution.expand import iter_runs
from fddflight.fdd.criteria import robustness
from fddflight.progress import Progress
from fddflight.scenario import RunSpec, Scenario, WorstCaseOptions
from fddflight.worstcase.archive import Archive, Point, energy
from fddflight.worstcase.backend import Backend
from fddflight.worstcase.space import CRITERIA, PENALTY, Space

#: compass-search steps of the local refinement, and its first step (fraction of range)
REFINE_STEPS = 4
REFINE_STEP0 = 0.1
#: DE settings besides the scenario's maxiter/popsize
DE_TOL = 0.01
DE_MUTATION = (0.5, 1.0)
DE_RECOMBINATION = 0.7

T = TypeVar("T")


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
    spec: LabelledEta,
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
    known_before = archive.count(space.kind)
    asked_before = archive.requested_of(space.kind)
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

    bar = Progress(
        int(options.maxiter),
        f"worst case {label} {criterion}",
        unit="generation",
        quiet=bool(getattr(log, "quiet", True)),
    )

    def callback(intermediate_result: Any) -> bool:
        state["gen"] += 1
        bar.update(1, postfix=f"{archive.count(space.kind)} points")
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
    bar.close()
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
    out.new_points = archive.count(space.kind) - known_before
    out.evaluations = archive.requested_of(space.kind) - asked_before
    out.seconds = round(time.perf_counter() - t0, 3)
    log(
        f"  {label} {criterion}: {out.generations} generations x {npop}, "
        f"{out.evaluations} evaluations, {out.new_points} new points, best "
        f"{fmt_num(out.refine_best if out.refine_best is not None else out.de_best)} "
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


# --------------------------------------------------------------------------- orchestration


def in_parallel(fns: Sequence[Callable[[], T]], abort: Callable[[], None]) -> list[T]:
    """``[fn() for fn in fns]``, each in its own thread; the results in order.

    When one raises (or Ctrl-C reaches the waiting thread), ``abort()`` is called so the
    others end soon, every thread is waited for, and the first error is raised: the
    failure itself rather than the interruption it caused in the others.

    Examples
    --------
    >>> in_parallel([lambda: 1, lambda: 2], abort=lambda: None)
    [1, 2]
    """
    results: list[Any] = [None] * len(fns)
    errors: list[tuple[int, BaseException]] = []
    finished = [threading.Event() for _ in fns]
    lock = threading.Lock()

    def stop_others() -> None:
        try:
            abort()
        except Exception as exc:  # noqa: BLE001 - an abort that fails is an error too
            with lock:
                errors.append((1, exc))

    def work(i: int) -> None:
        try:
            results[i] = fns[i]()
        except BaseException as exc:  # noqa: BLE001 - handed to the waiting thread
            with lock:
                errors.append((0 if isinstance(exc, KeyboardInterrupt) else 1, exc))
            stop_others()
        finally:
            finished[i].set()

    threads = [
        threading.Thread(target=work, args=(i,), name=f"fddflight-lane-{i}", daemon=True)
        for i in range(len(fns))
    ]
    try:
        for t in threads:
            t.start()
        # Events with a timeout, not join(): they let Ctrl-C through, and Python 3.11's
        # join() marks a thread as stopped when Ctrl-C interrupts it, though it runs on
        for done in finished:
            while not done.wait(0.25):
                pass
    except KeyboardInterrupt:
        stop_others()
        for t, done in zip(threads, finished, strict=True):
            if t.ident is not None:  # started
                done.wait()
        failures = [e for e in errors if e[0]]  # a lane's own failure stays the news
        if failures:
            raise failures[0][1] from None
        raise
    if errors:
        raise max(errors, key=lambda e: e[0])[1]
    return results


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
    etas: Sequence[LabelledEta],
    backend: Backend,
    *,
    search: Sequence[str] | None = None,
    options: WorstCaseOptions | None = None,
    grid_runs: Sequence[RunSpec] | None = None,
    extra_points: Callable[[Archive], None] | None = None,
    log: Callable[[str], None] = lambda s: None,
    abort: Callable[[], None] = lambda: None,
    fault_free_only: bool = False,
) -> WorstCaseResult:
    """Run the searches; the core of :func:`run_worstcase`, with any backend.

    Parameters
    ----------
    scenario : Scenario
    etas : sequence of LabelledEta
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
    abort : callable
        Stops the backend's simulations in flight (:meth:`StoreBackend.abort`): called
        when one sequence of searches fails or on Ctrl-C, so the other ends at once.
    fault_free_only : bool
        Run only the fault-free searches, exactly as the full call runs them (no fault
        run is read; :mod:`fddflight.worstcase.ahead` flies them ahead), and return
        their logs with no rows.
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

    # the searches: the fault-free and the fault run sets read none of each other's
    # points (J_th is the grid's), so their two sequences of searches run at once and
    # share the workers; each sequence is the one a single thread would run, in order
    def searches_of(kind: str) -> list[SearchLog]:
        space = spaces[kind]
        out: list[SearchLog] = []
        if space.empty:
            return out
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
                    out.append(sl)
                    continue
                if crit == "C_DT" and not math.isfinite(archive.jth.get(spec.label, math.nan)):
                    out.append(SearchLog(spec.label, crit, skipped="no J_th"))
                    continue
                out.append(_search(space, crit, spec, archive, options, seed, miss_value, log))
        return out

    if fault_free_only:
        free_logs = searches_of("free")
        return WorstCaseResult([], archive, free_logs, seconds=time.perf_counter() - t0)
    archive.evaluate_runs(spaces["fault"], fault_grid, None)
    grid_fault = archive.of_kind("fault")
    for spec in etas:
        for crit in ("J_d", "C_DT"):
            v, p = _extreme(grid_fault, spec.label, crit, miss_value)
            grid_vals[spec.label][crit] = v
            grid_vals[spec.label][f"{crit}_point"] = p

    lanes_of = [lambda: searches_of("free"), lambda: searches_of("fault")]
    if getattr(backend, "concurrent", True):
        lanes = in_parallel(lanes_of, abort)
    else:  # a backend whose batches must not overlap: the same sequences, one after the other
        lanes = [lane() for lane in lanes_of]
    logs: list[SearchLog] = [sl for lane in lanes for sl in lane]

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
    """``C_RB`` of a Table 2 row: NaN when either bound is missing (no finite point)."""
    if not (math.isfinite(j_f) and math.isfinite(j_d)):
        return math.nan
    return robustness(j_f, j_d)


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
