"""Differential evolution on the stored traces: :func:`solve` one tuning problem.

- ``scipy.optimize.differential_evolution`` (``best1bin``, Latin-hypercube start),
  seeded (an int or a ``numpy.random.Generator``), with ``vectorized=True`` and
  therefore ``updating="deferred"``: each generation's trial population is evaluated
  as one batch by :class:`EvalPool` (in this process, or spread over worker
  processes with an order-preserving map). The energies, and so the answer, are the
  same for any number of workers.
- The constraint ``C_RB <= 1`` is the feasibility-first penalty of
  :func:`fddflight.tune.problems.energy`.
- Polish: scipy's default polish (L-BFGS-B, or trust-constr with constraints) uses
  finite-difference gradients, meaningless here (``C_DT`` is piecewise constant in
  ``eta``, quantised to ``dt``; ``C_RB`` is a ratio of a max and a min over runs and
  time). Instead a bounded Nelder-Mead refine starts from the DE answer on the same
  penalised energy and is kept only if strictly better: a feasible DE answer can
  therefore only be replaced by a feasible point (every infeasible energy is larger
  than every feasible one).
- No evaluation simulates, except ``C_LF`` (problems ``min_clf``, ``weighted``): its
  amplitude search (:class:`fddflight.tune.clf.ClfSearch`) runs in this process
  after the batch's grid criteria, for the feasible members only, and asks for new
  amplitudes in one batch per bisection level.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import differential_evolution, minimize

from fddflight.evidence.threads import thread_map
from fddflight.execution.context import mp_context
from fddflight.execution.executor import prove_started
from fddflight.fdd.criteria import Eta
from fddflight.progress import Progress
from fddflight.tune.clf import ClfResult, ClfSearch
from fddflight.tune.fast import GridEvaluator, GridMetrics
from fddflight.tune.problems import PROBLEMS, ParameterSpace, energy

__all__ = ["Archive", "EvalPool", "Solution", "resolve_workers", "solve"]

# --------------------------------------------------------------------------- workers

_WORKER_GRID: GridEvaluator | None = None


def _worker_init(grid: GridEvaluator) -> None:
    global _WORKER_GRID
    _WORKER_GRID = grid


def _worker_eval(args: tuple[tuple[float, ...], bool]) -> GridMetrics:
    eta, need_cdt = args
    assert _WORKER_GRID is not None
    return _WORKER_GRID.evaluate(Eta(*eta), need_cdt=need_cdt)


def resolve_workers(workers: int | None) -> int:
    """``-1`` (or None) -> every core; otherwise the value (>= 1)."""
    if workers is None or int(workers) == -1:
        return os.cpu_count() or 1
    workers = int(workers)
    if workers < 1:
        raise ValueError(f"workers must be >= 1 or -1, got {workers}")
    return workers


class EvalPool:
    """Grid criteria of many ``eta`` at once, in this process or over worker processes.

    Parameters
    ----------
    grid : GridEvaluator
        Sent once to each worker (pickled, ``forkserver`` start like the campaign).
    workers : int or callable
        Number of processes (1: in this process; -1: all cores), or a map-like
        ``map(fn, iterable) -> iterable`` (order preserving) to use instead.

    Use as a context manager (the processes end on exit).
    """

    def __init__(self, grid: GridEvaluator, workers: int | Callable[..., Any] = 1) -> None:
        self.grid = grid
        self._map: Callable[..., Any] | None = None
        self._pool: ProcessPoolExecutor | None = None
        if callable(workers):
            self._map = workers
            self.workers: int | str = "map"
        else:
            self.workers = resolve_workers(workers)

    def __enter__(self) -> EvalPool:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def _ensure_pool(self) -> ProcessPoolExecutor:
        if self._pool is None:
            ctx = mp_context()  # the executor's start method: forkserver, else spawn
            pool = ProcessPoolExecutor(
                max_workers=int(self.workers),
                mp_context=ctx,
                initializer=_worker_init,
                initargs=(self.grid,),
            )
            prove_started(pool, ctx.get_start_method())  # one line if workers cannot start
            self._pool = pool
        return self._pool

    def metrics(self, etas: Sequence[Eta], need_cdt: bool = True) -> list[GridMetrics]:
        """:meth:`GridEvaluator.evaluate` of each ``eta``, in order."""
        args = [((e.alpha, e.beta, e.gamma, e.a), need_cdt) for e in etas]
        if self._map is not None:
            _worker_init(self.grid)
            return list(self._map(_worker_eval, args))
        if self.workers == 1 or len(args) <= 1:
            # one eta per thread (the evaluator reads shared arrays; the trace set's
            # caches are filled under its lock)
            return thread_map(lambda e: self.grid.evaluate(e, need_cdt=need_cdt), etas)
        pool = self._ensure_pool()
        chunk = max(1, math.ceil(len(args) / int(self.workers)))
        return list(pool.map(_worker_eval, args, chunksize=chunk))


# --------------------------------------------------------------------------- archive


@dataclass
class Archive:
    """Every point the optimiser evaluated: ``eta``, grid criteria, ``C_LF`` if computed.

    The Pareto front is taken from it (:func:`fddflight.tune.problems.non_dominated`).
    """

    rows: list[tuple[Any, ...]] = field(default_factory=list)

    COLUMNS = (
        "source",
        "alpha",
        "beta",
        "gamma",
        "a",
        "J_f",
        "J_d",
        "C_RB",
        "C_DT",
        "missed",
        "C_LF",
    )

    def add(
        self,
        source: str,
        etas: Sequence[Eta],
        metrics: Sequence[GridMetrics],
        clf: Sequence[ClfResult | None] | None = None,
    ) -> None:
        for i, (e, m) in enumerate(zip(etas, metrics, strict=True)):
            c = None if clf is None else clf[i]
            self.rows.append(
                (
                    source,
                    e.alpha,
                    e.beta,
                    e.gamma,
                    e.a,
                    m.J_f,
                    m.J_d,
                    m.C_RB,
                    m.C_DT,
                    m.missed,
                    math.nan if c is None else c.C_LF,
                )
            )

    def __len__(self) -> int:
        return len(self.rows)

    def column(self, name: str) -> np.ndarray:
        i = self.COLUMNS.index(name)
        if name in ("source",):
            return np.array([r[i] for r in self.rows], dtype=object)
        return np.array([np.nan if r[i] is None else r[i] for r in self.rows], dtype=float)


# --------------------------------------------------------------------------- solve


@dataclass
class Solution:
    """The answer to one problem.

    Attributes
    ----------
    problem : str
    eta : Eta
    z : numpy.ndarray
        Optimiser coordinates of ``eta``.
    energy : float
        Penalised objective at ``eta``.
    feasible : bool
        ``C_RB <= crb_max`` at ``eta`` (for ``min_crb`` too, where it is no constraint).
    metrics : GridMetrics
    clf : ClfResult or None
    optimizer : dict
        ``method, strategy, seed, popsize, maxiter, tol, updating, workers, nfev, nit,
        success, message, polish, wall_time_s, crb_max``.
    """

    problem: str
    eta: Eta
    z: np.ndarray
    energy: float
    feasible: bool
    metrics: GridMetrics
    clf: ClfResult | None
    optimizer: dict[str, Any]


class _Objective:
    """Population energies of one problem (the function DE calls, vectorised)."""

    def __init__(
        self,
        problem: str,
        space: ParameterSpace,
        pool: EvalPool,
        clf: ClfSearch | None,
        *,
        horizon: float,
        n_fault: int,
        weights: tuple[float, float],
        crb_max: float,
        archive: Archive | None,
        source: str = "",
    ) -> None:
        self.spec = PROBLEMS[problem]
        self.source = source or problem
        self.problem = problem
        self.space = space
        self.pool = pool
        self.clf = clf
        self.horizon = horizon
        self.n_fault = n_fault
        self.weights = weights
        self.crb_max = crb_max
        self.archive = archive
        self.nfev = 0
        if self.spec.needs_clf and clf is None:
            raise ValueError(f"problem {problem} needs a ClfSearch")

    def evaluate(
        self, zs: np.ndarray, need_cdt: bool | None = None
    ) -> tuple[np.ndarray, list[Eta], list[GridMetrics], list[ClfResult | None]]:
        zs = np.atleast_2d(zs)
        etas = [self.space.to_eta(z) for z in zs]
        if need_cdt is None:
            need_cdt = self.spec.needs_cdt or self.archive is not None
        metrics = self.pool.metrics(etas, need_cdt=need_cdt)
        self.nfev += len(etas)
        crb = np.array([m.C_RB for m in metrics])
        clf: list[ClfResult | None] = [None] * len(etas)
        if self.spec.needs_clf:
            assert self.clf is not None
            feas = [i for i in range(len(etas)) if crb[i] <= self.crb_max]
            found = self.clf.search([etas[i] for i in feas], [metrics[i].J_f for i in feas])
            for i, r in zip(feas, found, strict=True):
                clf[i] = r
        c_lf = np.array([math.nan if c is None else c.C_LF for c in clf])
        e = energy(
            self.problem,
            crb,
            c_dt=np.array([m.C_DT for m in metrics]),
            missed=np.array([m.missed for m in metrics]),
            c_lf=c_lf,
            n_fault=self.n_fault,
            horizon=self.horizon,
            bracket_hi=self.clf.hi if self.clf is not None else 1.0,
            weights=self.weights,
            crb_max=self.crb_max,
            tie_dt=0.25 * self.pool.grid.dt,
            tie_rel=0.1 * self.clf.rel_tol if self.clf is not None else 0.0,
        )
        if self.archive is not None:
            self.archive.add(self.source, etas, metrics, clf)
        return e, etas, metrics, clf

    def __call__(self, x: np.ndarray) -> np.ndarray:
        # scipy's vectorized call: x has shape (N, S)
        x = np.asarray(x, dtype=float)
        if x.ndim == 1:
            return self.evaluate(x[None, :])[0]
        return self.evaluate(x.T)[0]

    def one(self, z: np.ndarray) -> float:
        return float(self.evaluate(np.asarray(z, dtype=float)[None, :])[0][0])


def _seed_repr(seed: Any) -> Any:
    if seed is None or isinstance(seed, (int, np.integer)):
        return None if seed is None else int(seed)
    return type(seed).__name__


def solve(
    problem: str,
    space: ParameterSpace,
    pool: EvalPool,
    *,
    seed: int | np.random.Generator | None = 0,
    popsize: int = 15,
    maxiter: int = 100,
    tol: float = 1e-6,
    polish: bool = True,
    clf: ClfSearch | None = None,
    weights: tuple[float, float] = (1.0, 1.0),
    crb_max: float = 1.0,
    archive: Archive | None = None,
    polish_maxfev: int | None = None,
    archive_source: str | None = None,
    log: Callable[[str], None] | None = None,
    quiet: bool = True,
) -> Solution:
    """Solve one tuning problem by differential evolution (module docstring).

    Parameters
    ----------
    problem : str
        ``min_crb``, ``min_cdt``, ``min_clf`` or ``weighted``.
    space : ParameterSpace
        Free parameters and bounds.
    pool : EvalPool
        Grid criteria evaluator (its ``workers`` do not change the answer).
    seed : int or numpy.random.Generator
        DE's ``rng``.
    popsize, maxiter, tol : int, int, float
        scipy DE options (population ``popsize * dim``; relative convergence ``tol``).
    polish : bool
        Nelder-Mead refine of the answer (kept only if strictly better).
    clf : ClfSearch, optional
        Needed by ``min_clf`` and ``weighted``.
    weights : (float, float)
        ``(nu1, nu2)`` of ``weighted``.
    crb_max : float
        The constraint ``C_RB <= crb_max``.
    archive : Archive, optional
        Receives every evaluated point.
    archive_source : str, optional
        Label of those points (default ``problem``).
    polish_maxfev : int, optional
        Evaluations of the refine (default ``60 dim``; ``15 dim`` with ``C_LF``).
    log : callable, optional
        Progress lines.

    Returns
    -------
    Solution
    """
    if problem not in PROBLEMS:
        raise ValueError(f"unknown problem {problem!r}; known: {', '.join(PROBLEMS)}")
    spec = PROBLEMS[problem]
    log = log or (lambda _m: None)
    grid = pool.grid
    horizon = grid.horizon
    obj = _Objective(
        problem,
        space,
        pool,
        clf,
        horizon=horizon,
        n_fault=grid.n_fault,
        weights=weights,
        crb_max=crb_max,
        archive=archive,
        source=archive_source or problem,
    )
    t0 = time.perf_counter()
    generation = [0]
    bar = Progress(int(maxiter), f"tune {problem}", unit="generation", quiet=quiet)

    def progress(intermediate_result: Any) -> None:
        generation[0] += 1
        bar.update(1, postfix=f"best {float(intermediate_result.fun):.4g}")
        if generation[0] % 10 == 0:
            log(
                f"  {problem}: generation {generation[0]}, best energy "
                f"{float(intermediate_result.fun):.6g}, {obj.nfev} evaluations"
            )

    res = differential_evolution(
        obj,
        space.bounds(),
        strategy="best1bin",
        maxiter=int(maxiter),
        popsize=int(popsize),
        tol=float(tol),
        rng=seed,
        polish=False,
        init="latinhypercube",
        updating="deferred",
        vectorized=True,
        callback=progress,
    )
    bar.close()
    z, fun = np.asarray(res.x, dtype=float), float(res.fun)
    de_nfev = obj.nfev
    polish_info: dict[str, Any] = {"method": None}
    if polish:
        maxfev = polish_maxfev or (15 if spec.needs_clf else 60) * space.dim
        before = obj.nfev
        bounds = space.bounds()
        pres = minimize(
            obj.one,
            z,
            method="Nelder-Mead",
            bounds=bounds,
            options={"maxfev": int(maxfev), "xatol": 1e-7, "fatol": 1e-12},
        )
        improved = bool(pres.fun < fun)
        polish_info = {
            "method": "Nelder-Mead (bounded), kept only if strictly better",
            "nfev": obj.nfev - before,
            "improved": improved,
            "energy_before": fun,
            "energy_after": float(pres.fun),
        }
        if improved:
            z, fun = np.clip(np.asarray(pres.x, dtype=float), *np.array(bounds).T), float(pres.fun)
    # the answer's own criteria, without touching the archive
    arch, obj.archive = obj.archive, None
    e, etas, metrics, clf_res = obj.evaluate(z[None, :], need_cdt=True)
    obj.archive = arch
    wall = time.perf_counter() - t0
    m = metrics[0]
    feasible = bool(m.C_RB <= crb_max)
    message = str(res.message)
    if spec.constrained and not feasible:
        message += f"; no feasible point found (least C_RB found {m.C_RB:.4g} > {crb_max:g})"
    return Solution(
        problem=problem,
        eta=etas[0],
        z=z,
        energy=float(e[0]),
        feasible=bool(feasible),
        metrics=m,
        clf=clf_res[0],
        optimizer={
            "method": "scipy.optimize.differential_evolution",
            "strategy": "best1bin",
            "init": "latinhypercube",
            "updating": "deferred",
            "vectorized": True,
            "seed": _seed_repr(seed),
            "popsize": int(popsize),
            "population": int(popsize) * space.dim,
            "maxiter": int(maxiter),
            "tol": float(tol),
            "workers": pool.workers,
            "crb_max": float(crb_max),
            "nfev": int(obj.nfev - 1),
            "nfev_de": int(de_nfev),
            "nit": int(res.nit),
            "success": bool(res.success),
            "message": message,
            "polish": polish_info,
            "wall_time_s": round(wall, 3),
        },
    )
