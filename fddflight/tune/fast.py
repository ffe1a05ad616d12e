"""Exact grid criteria for many ``eta``: :class:`GridEvaluator`.

The optimiser evaluates ``J_f, J_d, C_RB, C_DT`` for thousands of ``eta``. Each
value is exactly what :func:`fddflight.fdd.criteria.evaluate` returns (the same
``lfilter`` arithmetic on the same rows; the tests compare them), but most of the
work is skipped with two exact devices:

1. **Fault runs: prefix first.** ``J_d`` needs ``theta`` up to ``t_f + t_d`` only,
   and most detections happen inside that window. Each fault run is filtered over
   its first ``n_cut = max(min(length, onset + window))`` rows; only the runs not yet
   detected there are continued (``lfilter`` with the saved filter state, the
   same arithmetic as one pass) to find their detection time.

2. **Fault-free runs: bounds on max theta.** ``theta_n = alpha |r_n| + beta I_n(gamma)``
   with the fading integral ``I_n(gamma) = sum_{k<n} g e^{n-1-k} |r_k|`` whose
   weights ``g = (1 - e^{-gamma dt})/gamma`` and ``e = e^{-gamma dt}`` both decrease
   with ``gamma``: ``I_n`` is non-increasing in ``gamma``. With ``max |r|`` and
   ``max I(gamma_k)`` of every run precomputed on a geometric grid ``gamma_k``
   spanning the tuning range, ``gamma_lo <= gamma <= gamma_hi`` (neighbouring grid
   points) bounds each run's ``max theta``::

       max(alpha max|r|, alpha |r_m| + beta max I(gamma_hi)) <= max theta
                                         <= alpha max|r| + beta max I(gamma_lo)

   (``m`` the row of ``max I(gamma_hi)``). A run whose upper bound is below the
   largest lower bound cannot attain ``J_f``; the others are filtered exactly in
   order of decreasing upper bound until the next bound is below the running max.
   Bounds carry a relative slack of 1e-9 against rounding.

When the residual pole ``a`` is tuned, ``|r|`` changes with every ``eta``: the
evaluator then calls :func:`~fddflight.fdd.criteria.evaluate` (one residual pass per
evaluation, far slower; see ``docs/tuning.md``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from fddflight.evidence.threads import thread_map
from fddflight.fdd.criteria import Eta, TraceSet, evaluate, robustness, window_samples
from fddflight.fdd.evaluation import Narendra
from fddflight.fdd.iir import lfilter

__all__ = ["GridEvaluator", "GridMetrics", "gamma_grid"]

#: relative slack on the bounds (rounding of the precomputed integrals)
SLACK = 1e-9


@dataclass(frozen=True)
class GridMetrics:
    """The grid criteria of one ``eta`` (see :class:`fddflight.fdd.criteria.Criteria`).

    ``worst_free``, ``worst_fault`` and ``slowest_fault`` are rows of the trace set
    (fault-free rows first); ``C_DT`` is ``inf`` when a fault run is missed.
    """

    J_f: float
    J_d: float
    C_RB: float
    C_DT: float
    J_th: float
    missed: int
    worst_free: int
    worst_fault: int
    slowest_fault: int

    def as_tuple(self) -> tuple[float, float, float, float, int]:
        return (self.J_f, self.J_d, self.C_RB, self.C_DT, self.missed)


def gamma_grid(lo: float, hi: float, ratio: float = 1.1, max_points: int = 160) -> np.ndarray:
    """Geometric grid covering ``[lo, hi]`` (``0`` included as a point when ``lo == 0``).

    Examples
    --------
    >>> g = gamma_grid(0.001, 1.0)
    >>> float(g[0]), float(g[-1]), len(g) > 50
    (0.001, 1.0, True)
    >>> gamma_grid(0.5, 0.5)
    array([0.5])
    """
    lo, hi = float(lo), float(hi)
    if not (0.0 <= lo <= hi and math.isfinite(hi)):
        raise ValueError(f"need 0 <= lo <= hi, got {lo!r}, {hi!r}")
    if hi == lo:
        return np.array([lo])
    if hi == 0.0:
        return np.array([0.0])
    start = lo if lo > 0 else hi * 1e-6
    n = int(min(max_points, max(8, math.ceil(math.log(hi / start) / math.log(ratio)) + 1)))
    grid = np.geomspace(start, hi, n)
    grid[0], grid[-1] = start, hi
    if lo == 0.0:
        grid = np.concatenate([[0.0], grid])
    return grid


def _masked_rows_max(x: np.ndarray, lengths: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    if lengths is not None:
        x = np.where(np.arange(x.shape[1])[None, :] < lengths[:, None], x, -np.inf)
    idx = x.argmax(axis=1)
    return x[np.arange(x.shape[0]), idx], idx


class GridEvaluator:
    """Exact ``J_f, J_d, C_RB, C_DT`` of a :class:`TraceSet` for many ``eta``, fast.

    Parameters
    ----------
    trace_set : TraceSet
        Fault-free and fault runs.
    t_d : float
        Detectability window [s].
    eps : float
        Threshold margin: ``J_th = (1 + eps) J_f``.
    gamma_range : (float, float), optional
        Range of ``gamma`` the bounds are precomputed for (the tuning range);
        outside it (or without it) every fault-free run is filtered.
    a : float, optional
        Fixed residual pole (default: the trace set's default residual).
    tune_a : bool
        The pole changes per ``eta`` (``eta.a`` is used): every evaluation goes
        through :func:`fddflight.fdd.criteria.evaluate`.
    ratio : float
        Ratio of neighbouring ``gamma`` grid points (tighter bounds, longer setup).

    Notes
    -----
    The object is picklable (plain arrays); worker processes receive it once.

    Examples
    --------
    >>> import numpy as np
    >>> from fddflight.fdd.residual import LinearResidual
    >>> ident = LinearResidual([1.0], [1.0], [0.0], [1.0], dt=0.1)   # r = y
    >>> y = np.vstack([np.full(50, 0.1), np.r_[np.zeros(10), np.ones(40)]])
    >>> ts = TraceSet(y, np.zeros_like(y), dt=0.1, onset=[-1, 10], residual=ident)
    >>> m = GridEvaluator(ts, t_d=1.0, eps=0.5, gamma_range=(0.01, 1.0)).evaluate((1.0, 0.0, 0.1))
    >>> m.J_f, m.J_d, m.C_RB, m.C_DT
    (0.1, 1.0, 0.1, 0.0)
    """

    def __init__(
        self,
        trace_set: TraceSet,
        t_d: float,
        eps: float,
        *,
        gamma_range: tuple[float, float] | None = None,
        a: float | None = None,
        tune_a: bool = False,
        ratio: float = 1.1,
    ) -> None:
        if trace_set.n_free == 0 or trace_set.n_fault == 0:
            raise ValueError("the trace set needs fault-free and fault runs")
        self.t_d = float(t_d)
        self.eps = float(eps)
        self.dt = trace_set.dt
        self.n_free = trace_set.n_free
        self.n_fault = trace_set.n_fault
        self.tune_a = bool(tune_a)
        post = trace_set.lengths[self.n_free :] - trace_set.onset[self.n_free :]
        #: longest post-onset span of a fault run [s] (any detection time is shorter)
        self.horizon = float(np.max(post) * self.dt)
        self._ts = trace_set if self.tune_a else None
        self._a = a
        self.grid = np.empty(0)
        if self.tune_a:
            return
        abs_r = trace_set.abs_residual(a)
        n = trace_set.n_samples
        nf = self.n_free
        nw = window_samples(self.t_d, self.dt)
        self.n_window = nw
        free = abs_r[:nf]
        lengths = trace_set.lengths
        free_len = lengths[:nf]
        self._free = free
        self._free_len = free_len if np.any(free_len < n) else None
        onset = trace_set.onset[nf:].astype(np.int64)
        flen = lengths[nf:].astype(np.int64)
        self._onset = onset
        self._flen = flen
        n_cut = int(np.max(np.minimum(flen, onset + nw)))
        self.n_cut = n_cut
        self._prefix = np.ascontiguousarray(abs_r[nf:, :n_cut])
        self._tail = abs_r[nf:, n_cut:] if n_cut < n else None
        col = onset[:, None] + np.arange(nw)[None, :]
        np.minimum(col, (flen - 1)[:, None], out=col)
        self._window_flat = col + (np.arange(self.n_fault) * n_cut)[:, None]
        cols = np.arange(n_cut)[None, :]
        self._prefix_valid = (cols >= onset[:, None]) & (cols < flen[:, None])
        self._needs_tail = flen > n_cut
        self._A, _ = _masked_rows_max(free, self._free_len)
        if gamma_range is not None:
            self._precompute_bounds(gamma_grid(*gamma_range, ratio=ratio))

    # ------------------------------------------------------------------ bounds

    def _precompute_bounds(self, grid: np.ndarray) -> None:
        rows = np.arange(self.n_free)

        def bound(gamma: float) -> tuple[np.ndarray, np.ndarray]:
            b, a = Narendra(0.0, 1.0, float(gamma), self.dt).theta_coefficients()
            integ = lfilter(b, a, self._free, axis=-1)
            mx, idx = _masked_rows_max(integ, self._free_len)
            return mx, self._free[rows, idx]

        # one gamma per thread (lfilter and the reductions run without the GIL)
        cols = thread_map(bound, grid.tolist())
        self.grid = grid
        self._M = np.column_stack([m for m, _ in cols]) if cols else np.empty((self.n_free, 0))
        self._P = np.column_stack([p for _, p in cols]) if cols else np.empty((self.n_free, 0))

    # ------------------------------------------------------------------ evaluation

    def _bounds(
        self, alpha: float, beta: float, gamma: float
    ) -> tuple[np.ndarray, np.ndarray] | None:
        if beta == 0.0:
            ub = alpha * self._A
            return ub * (1.0 + SLACK), ub * (1.0 - SLACK)
        grid = self.grid
        if grid.size == 0 or gamma < grid[0] or gamma > grid[-1]:
            return None
        k_hi = int(np.searchsorted(grid, gamma, side="left"))
        k_lo = k_hi if grid[k_hi] == gamma else k_hi - 1
        ub = alpha * self._A + beta * self._M[:, k_lo]
        lb = np.maximum(alpha * self._A, alpha * self._P[:, k_hi] + beta * self._M[:, k_hi])
        return ub * (1.0 + SLACK), lb * (1.0 - SLACK)

    def _free_max_rows(self, b: np.ndarray, a: np.ndarray, rows: np.ndarray) -> np.ndarray:
        theta = lfilter(b, a, self._free[rows], axis=-1)
        lens = None if self._free_len is None else self._free_len[rows]
        return _masked_rows_max(theta, lens)[0]

    def false_alarm_bound(self, alpha: float, beta: float, gamma: float) -> tuple[float, int, int]:
        """``(J_f, row of the worst fault-free run, fault-free runs filtered)``."""
        nar = Narendra(alpha, beta, gamma, self.dt)
        b, a = nar.theta_coefficients()
        bounds = self._bounds(nar.alpha, nar.beta, nar.gamma)
        if bounds is None:
            best = np.empty(self.n_free)
            step = 64
            for lo in range(0, self.n_free, step):
                rows = np.arange(lo, min(self.n_free, lo + step))
                best[rows] = self._free_max_rows(b, a, rows)
            worst = int(np.argmax(best))
            return float(best[worst]), worst, self.n_free
        ub, lb = bounds
        cand = np.flatnonzero(ub >= lb.max())
        order = cand[np.argsort(-ub[cand], kind="stable")]
        j_f, worst, pos, batch = -math.inf, -1, 0, 4
        while pos < order.size and ub[order[pos]] >= j_f:
            rows = order[pos : pos + batch]
            pos += rows.size
            batch *= 2
            vals = self._free_max_rows(b, a, rows)
            for row, val in zip(rows.tolist(), vals.tolist(), strict=True):
                if val > j_f or (val == j_f and row < worst):
                    j_f, worst = val, row
        return float(j_f), int(worst), int(pos)

    def evaluate(
        self, eta: Eta | Sequence[float] | Mapping[str, float], *, need_cdt: bool = True
    ) -> GridMetrics:
        """The grid criteria of ``eta`` (``C_DT`` left ``nan`` when ``need_cdt`` is false)."""
        eta = Eta.coerce(eta)
        if self.tune_a:
            c = evaluate(self._ts, eta, self.t_d, self.eps)
            return GridMetrics(
                c.J_f,
                c.J_d,
                c.C_RB,
                c.C_DT,
                c.J_th,
                c.missed,
                c.worst_free,
                c.worst_fault,
                c.slowest_fault,
            )
        if eta.a is not None and self._a is not None and eta.a != self._a:
            raise ValueError(f"this evaluator is built for a = {self._a!r}, got {eta.a!r}")
        j_f, worst_free, _ = self.false_alarm_bound(eta.alpha, eta.beta, eta.gamma)
        b, a = Narendra(eta.alpha, eta.beta, eta.gamma, self.dt).theta_coefficients()
        theta, zf = lfilter(b, a, self._prefix, axis=-1, zi=np.zeros((self.n_fault, 1)))
        wmax = theta.ravel()[self._window_flat].max(axis=1)
        worst = int(np.argmin(wmax))
        j_d = float(wmax[worst])
        c_rb = robustness(j_f, j_d)
        j_th = (1.0 + self.eps) * j_f
        if not need_cdt:
            return GridMetrics(
                j_f, j_d, c_rb, math.nan, j_th, -1, worst_free, self.n_free + worst, -1
            )
        hit = theta >= j_th
        hit &= self._prefix_valid
        idx = hit.argmax(axis=1)
        found = hit[np.arange(self.n_fault), idx]
        idx = np.where(found, idx, -1)
        rest = np.flatnonzero(~found & self._needs_tail)
        if rest.size:
            tail, _ = lfilter(b, a, self._tail[rest], axis=-1, zi=zf[rest])
            cols = self.n_cut + np.arange(tail.shape[1])[None, :]
            hit_t = (tail >= j_th) & (cols < self._flen[rest][:, None])
            it = hit_t.argmax(axis=1)
            ok = hit_t[np.arange(rest.size), it]
            idx[rest[ok]] = self.n_cut + it[ok]
        times = np.where(idx >= 0, (idx - self._onset) * self.dt, np.inf)
        slowest = int(np.argmax(times))
        return GridMetrics(
            J_f=j_f,
            J_d=j_d,
            C_RB=c_rb,
            C_DT=float(times[slowest]),
            J_th=j_th,
            missed=int(np.count_nonzero(idx < 0)),
            worst_free=worst_free,
            worst_fault=self.n_free + worst,
            slowest_fault=self.n_free + slowest,
        )
