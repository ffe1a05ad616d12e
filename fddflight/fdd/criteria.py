"""FDD performance criteria on stored traces (paper eq. 10-16).

The detector does not feed back into the aircraft, so the criteria for a new
parameter vector ``eta`` are computed from logged ``(y, u)`` traces without
simulating again. ``eta`` is the Narendra filter ``(alpha, beta, gamma)`` and
optionally the residual pole ``a`` of :meth:`LinearResidual.actuator_first_order`.

Definitions (over the finite sets of runs of a :class:`TraceSet`):

- ``J_f`` (eq. 10), false-alarm bound: max over the **fault-free** runs of
  ``max_t theta``. Fault runs do not contribute, not even before their onset:
  the paper defines ``J_f`` with ``f = 0`` and ``J_d`` with the fault present, and
  a fault run's pre-onset part is a fault-free run already covered by the
  fault-free set of the same case.
- ``J_d`` (eq. 11), detectability bound: min over the fault runs of
  ``max theta`` over the rows ``t_f <= t_n <= t_f + t_d`` (inclusive; the window
  has ``floor(t_d/dt) + 1`` rows, cut at the run's valid length).
- ``C_RB = J_f / J_d`` (eq. 12); ``inf`` when ``J_d <= 0``.
- ``C_DT`` (eq. 13), detection-time criterion: the worst (max) detection time over
  the fault runs with ``J_th = (1 + eps) J_f`` (eq. 15), searched over the whole
  rest of each run (not only the ``t_d`` window); ``inf`` when any run is missed.
- ``C_LF`` (eq. 14-16), least detectable fault amplitude: :func:`least_detectable_fault`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from fddflight.fdd.clf import LeastDetectableFault, least_detectable_fault
from fddflight.fdd.decision import _as_rows, detection_times, first_crossing, window_mask
from fddflight.fdd.iir import lfilter
from fddflight.fdd.residual import LinearResidual
from fddflight.fdd.traceset import Eta, TraceSet, _readonly

__all__ = [
    "Eta",
    "TraceSet",
    "Criteria",
    "LeastDetectableFault",
    "RunMetrics",
    "criteria_of",
    "evaluate",
    "run_metrics",
    "false_alarm_bound",
    "detectability_bound",
    "robustness",
    "detection_time_criterion",
    "least_detectable_fault",
    "window_samples",
]


# --------------------------------------------------------------------------- criteria on arrays


def window_samples(t_d: float, dt: float) -> int:
    """Rows in the detectability window ``[t_f, t_f + t_d]``: ``floor(t_d/dt) + 1``.

    ``t_d/dt`` within 1e-9 of an integer counts as that integer.

    Examples
    --------
    >>> window_samples(1.0, 1 / 120)
    121
    """
    t_d, dt = float(t_d), float(dt)
    if not (math.isfinite(t_d) and t_d >= 0.0):
        raise ValueError(f"t_d must be a finite number >= 0, got {t_d!r}")
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt must be a finite positive number, got {dt!r}")
    ratio = t_d / dt
    k = round(ratio)
    steps = k if abs(ratio - k) <= 1e-9 * max(1.0, ratio) else math.floor(ratio)
    return int(steps) + 1


def _rows_max(theta: np.ndarray, lengths: np.ndarray | None) -> np.ndarray:
    if lengths is None:
        return theta.max(axis=1)
    return np.where(np.arange(theta.shape[1]) < lengths[:, None], theta, -np.inf).max(axis=1)


def false_alarm_bound(theta_free: npt.ArrayLike, lengths: npt.ArrayLike | None = None) -> float:
    """``J_f``: max over fault-free runs of ``max_t theta`` (eq. 10).

    Parameters
    ----------
    theta_free : array_like, shape (n,) or (m, n)
        ``theta`` of the fault-free runs.
    lengths : array_like of int, shape (m,), optional
        Valid rows per run.

    Returns
    -------
    float

    Examples
    --------
    >>> false_alarm_bound([[0.1, 0.4, 0.2], [0.3, 0.3, 9.0]], lengths=[3, 2])
    0.4
    """
    theta, _, length, _ = _as_rows(theta_free, 0, lengths)
    if theta.shape[0] == 0:
        raise ValueError("J_f needs at least one fault-free run")
    if np.any(length < 1):
        raise ValueError("every fault-free run needs at least one valid row")
    return float(np.max(_rows_max(theta, None if lengths is None else length)))


def window_max_of_rows(
    theta: np.ndarray, onset: np.ndarray, length: np.ndarray, nw: int
) -> np.ndarray:
    """Per row ``max theta[onset : min(onset + nw, length)]`` (non-empty: length > onset)."""
    m, n = theta.shape
    nw = min(nw, n)
    stop = np.minimum(onset + nw, length)
    if 4 * nw <= n:  # short window: gather it
        col = onset[:, None] + np.arange(nw)[None, :]
        np.minimum(col, (stop - 1)[:, None], out=col)  # repeat the last valid row
        return np.take_along_axis(theta, col, axis=1).max(axis=1)
    # long window: one reduceat pass over the block, segments [start_i, stop_i) and gaps
    flat = np.ascontiguousarray(theta).reshape(-1)
    base = np.arange(m, dtype=np.intp) * n
    idx = np.empty(2 * m, dtype=np.intp)
    idx[0::2] = base + onset
    idx[1::2] = base + stop
    if idx[-1] == flat.size:
        idx = idx[:-1]
    return np.maximum.reduceat(flat, idx)[0::2]


def detectability_bound(
    theta_fault: npt.ArrayLike,
    onset_index: npt.ArrayLike,
    t_d: float,
    dt: float,
    lengths: npt.ArrayLike | None = None,
) -> float:
    """``J_d``: min over fault runs of ``max theta`` on ``[t_f, t_f + t_d]`` (eq. 11).

    Parameters
    ----------
    theta_fault : array_like, shape (n,) or (m, n)
        ``theta`` of the fault runs.
    onset_index : int or array_like of int, shape (m,)
        Fault onset rows.
    t_d : float
        Detectability window [s] (see :func:`window_samples`).
    dt : float
        Sample time [s].
    lengths : array_like of int, optional
        Valid rows per run (the window is cut there; must exceed the onset).

    Returns
    -------
    float

    Examples
    --------
    >>> detectability_bound([[9.0, 1.0, 2.0, 7.0], [0.0, 3.0, 0.0, 0.0]], 1, t_d=0.1, dt=0.1)
    2.0
    """
    theta, onset, length, _ = _as_rows(theta_fault, onset_index, lengths)
    if theta.shape[0] == 0:
        raise ValueError("J_d needs at least one fault run")
    if np.any(onset >= length):
        raise ValueError("every fault run must extend past its onset row")
    return float(np.min(window_max_of_rows(theta, onset, length, window_samples(t_d, dt))))


def robustness(j_f: float, j_d: float) -> float:
    """``C_RB = J_f / J_d`` (eq. 12); ``inf`` when ``J_d <= 0``.

    ``C_RB <= 1`` means a threshold without false alarms and missed detections
    exists.

    Examples
    --------
    >>> robustness(0.5, 2.0), robustness(1.0, 0.0)
    (0.25, inf)
    """
    j_f, j_d = float(j_f), float(j_d)
    return j_f / j_d if j_d > 0.0 else math.inf


def detection_time_criterion(
    theta_fault: npt.ArrayLike,
    onset_index: npt.ArrayLike,
    j_f: float,
    eps: float,
    dt: float,
    lengths: npt.ArrayLike | None = None,
) -> float:
    """``C_DT``: worst detection time with ``J_th = (1 + eps) J_f`` (eq. 13, 15).

    Parameters
    ----------
    theta_fault : array_like, shape (n,) or (m, n)
        ``theta`` of the fault runs.
    onset_index : int or array_like of int
        Fault onset rows.
    j_f : float
        False-alarm bound ``J_f``.
    eps : float
        Threshold margin, >= 0.
    dt : float
        Sample time [s].
    lengths : array_like of int, optional
        Valid rows per run.

    Returns
    -------
    float
        Max over runs of the detection time [s]; ``inf`` if any run is missed.

    Examples
    --------
    >>> detection_time_criterion([[0, 1, 2, 3], [0, 3, 3, 3]], 0, j_f=2.0, eps=0.1, dt=0.5)
    1.5
    """
    eps = float(eps)
    if not (math.isfinite(eps) and eps >= 0.0):
        raise ValueError(f"eps must be a finite number >= 0, got {eps!r}")
    times = detection_times(theta_fault, onset_index, (1.0 + eps) * float(j_f), dt, lengths)
    return float(np.max(times))


# --------------------------------------------------------------------------- evaluate


@dataclass(frozen=True, eq=False)
class Criteria:
    """All criteria for one ``eta`` on one :class:`TraceSet` (see :func:`evaluate`).

    Attributes
    ----------
    J_f, J_d, C_RB, C_DT, J_th : float
        False-alarm bound, detectability bound, robustness ``J_f/J_d``, worst
        detection time [s] (``inf`` on any miss) and threshold ``(1 + eps) J_f``.
    detection_times : numpy.ndarray, shape (n_fault,)
        Detection time [s] of each fault run (``inf`` if missed), in stored order.
    free_max : numpy.ndarray, shape (n_free,)
        ``max_t theta`` of each fault-free run.
    window_max : numpy.ndarray, shape (n_fault,)
        ``max theta`` over ``[t_f, t_f + t_d]`` of each fault run.
    worst_free : int
        Row (in the trace set) of the fault-free run attaining ``J_f``.
    worst_fault : int
        Row of the fault run attaining ``J_d``.
    slowest_fault : int
        Row of the fault run attaining ``C_DT`` (the first missed one if any).
    eta : Eta
        The parameters evaluated.
    t_d, eps : float
        Window and margin used.
    """

    J_f: float
    J_d: float
    C_RB: float
    C_DT: float
    J_th: float
    detection_times: np.ndarray
    free_max: np.ndarray
    window_max: np.ndarray
    worst_free: int
    worst_fault: int
    slowest_fault: int
    eta: Eta
    t_d: float
    eps: float

    @property
    def missed(self) -> int:
        """Number of fault runs not detected with ``J_th``."""
        return int(np.count_nonzero(~np.isfinite(self.detection_times)))


#: trace-set rows filtered at once (bounds the memory of theta)
BLOCK_ROWS = 256


@dataclass(frozen=True, eq=False)
class RunMetrics:
    """Per-run metrics of one eta, arrays of shape ``(n_runs,)`` in trace-set row order.

    What :func:`run_metrics` computes and every criterion is reduced from
    (:func:`criteria_of`): a table's per-run shares and its criteria are one computation.

    Attributes
    ----------
    eta : Eta
    t_d : float
        Detectability window [s].
    threshold : float
        ``J_th`` the detection times and alarms use (NaN: none, e.g. no fault-free run).
    n_free : int
        Rows ``[0, n_free)`` are the fault-free runs, the rest the fault runs.
    max_theta : numpy.ndarray
        ``max_t theta`` over the run's valid rows (fault-free runs: their share of ``J_f``).
    max_theta_pre : numpy.ndarray
        Max before the onset row (the whole run when fault-free; NaN for a fault at row 0).
    window_max : numpy.ndarray
        Max over the detectability window ``[t_f, t_f + t_d]`` (fault runs: their share of
        ``J_d``; ``floor(t_d/dt) + 1`` rows, cut at the run's valid length; NaN when
        fault-free).
    detection_time : numpy.ndarray
        Rows from the onset to the first ``theta >= J_th``, times dt, searched over the
        rest of the run (fault runs; ``inf`` when missed, NaN when fault-free).
    """

    eta: Eta
    t_d: float
    threshold: float
    n_free: int
    max_theta: np.ndarray
    max_theta_pre: np.ndarray
    window_max: np.ndarray
    detection_time: np.ndarray

    @property
    def is_fault(self) -> np.ndarray:
        out = np.ones(self.max_theta.size, dtype=bool)
        out[: self.n_free] = False
        return out

    @property
    def false_alarm(self) -> np.ndarray:
        """theta reaches ``J_th`` before the onset (anywhere in a fault-free run)."""
        with np.errstate(invalid="ignore"):
            return np.asarray(self.max_theta_pre >= self.threshold)

    @property
    def alarm(self) -> np.ndarray:
        """The run's verdict: a false alarm (fault-free) or a detection (fault run)."""
        out = self.false_alarm.copy()
        out[self.n_free :] = np.isfinite(self.detection_time[self.n_free :])
        return out


def _blocks(start: int, stop: int) -> list[tuple[int, int]]:
    return [(lo, min(lo + BLOCK_ROWS, stop)) for lo in range(start, stop, BLOCK_ROWS)]


def _map(fn: Callable[[tuple[int, int]], Any], blocks: list[tuple[int, int]], workers: int):
    if workers == 1 or len(blocks) <= 1:
        return [fn(b) for b in blocks]
    with ThreadPoolExecutor(max_workers=workers) as pool:  # lfilter releases the GIL
        return list(pool.map(fn, blocks))


def run_metrics(
    trace_set: TraceSet,
    eta: Eta | Sequence[float] | Mapping[str, float],
    t_d: float,
    *,
    eps: float = 0.0,
    threshold: float | None = None,
    residual: LinearResidual | None = None,
    workers: int = 1,
    fault_maxima: bool = True,
) -> RunMetrics:
    """The per-run metrics of ``eta`` on every run of ``trace_set`` (:class:`RunMetrics`).

    ``|r|`` comes from the trace set's cache (one residual pass per pole ``a``); a new
    ``(alpha, beta, gamma)`` costs one :func:`~fddflight.fdd.iir.lfilter` pass of the one-pass
    Narendra coefficients (:meth:`Narendra.theta_coefficients`) over blocks of
    :data:`BLOCK_ROWS` rows, and a few reductions, with no Python loop over runs.

    Parameters
    ----------
    trace_set : TraceSet
        Any mix of fault-free and fault runs.
    eta : Eta or sequence or mapping
        ``(alpha, beta, gamma[, a])``.
    t_d : float
        Detectability window [s].
    eps : float
        Margin of the derived threshold ``J_th = (1 + eps) J_f`` (when ``threshold``
        is None; ``J_f`` of this trace set's fault-free runs), finite and >= 0.
    threshold : float, optional
        A given ``J_th`` (the grid's for the worst-case points, a fixed one of the
        scenario).
    residual : LinearResidual, optional
        Explicit residual generator (instead of ``eta.a`` or the trace set's).
    workers : int
        Threads over the row blocks (``lfilter`` releases the GIL); the bits do not
        depend on it. Leave it at 1 when the caller already runs etas in parallel.
    fault_maxima : bool
        Also the fault runs' ``max_theta`` and ``max_theta_pre`` (the tables read them;
        the criteria do not: False leaves them NaN and saves two passes over those rows).

    Examples
    --------
    A fault-free run with ``|r| = 0.1`` and a fault run whose residual steps to 1 at
    row 10 (``dt = 0.1``, ``theta = |r|``):

    >>> ident = LinearResidual([1.0], [1.0], [0.0], [1.0], dt=0.1)   # r = y
    >>> y = np.vstack([np.full(50, 0.1), np.r_[np.zeros(10), np.ones(40)]])
    >>> ts = TraceSet(y, np.zeros_like(y), dt=0.1, onset=[-1, 10], residual=ident)
    >>> m = run_metrics(ts, (1.0, 0.0, 0.0), t_d=1.0, eps=0.5)
    >>> m.threshold, m.max_theta_pre.tolist(), m.detection_time.tolist()
    (0.15000000000000002, [0.1, 0.0], [nan, 0.0])
    """
    if not isinstance(trace_set, TraceSet):
        raise TypeError("trace_set must be a TraceSet")
    eta = Eta.coerce(eta)
    eps = float(eps)
    if not (math.isfinite(eps) and eps >= 0.0):
        raise ValueError(f"eps must be a finite number >= 0, got {eps!r}")
    workers = int(workers)
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers!r}")
    ts = trace_set
    dt = ts.dt
    b, a = eta.narendra(dt).theta_coefficients()
    abs_r = ts.abs_residual(eta.a, residual)
    nw = window_samples(t_d, dt)
    m, n, n_free = ts.n_runs, ts.n_samples, ts.n_free
    lengths, onset = ts.lengths, ts.onset
    max_theta = np.full(m, math.nan)
    pre = np.full(m, math.nan)
    wmax = np.full(m, math.nan)
    det = np.full(m, math.nan)
    col = np.arange(n)[None, :]

    def free_block(rows: tuple[int, int]) -> None:
        lo, hi = rows
        theta = lfilter(b, a, abs_r[lo:hi], axis=-1)
        theta[col >= lengths[lo:hi, None]] = -np.inf
        max_theta[lo:hi] = theta.max(axis=1)

    _map(free_block, _blocks(0, n_free), workers)
    pre[:n_free] = max_theta[:n_free]
    if threshold is None:
        j_f = float(np.max(max_theta[:n_free])) if n_free else math.nan
        threshold = (1.0 + eps) * j_f
    threshold = float(threshold)

    def fault_block(rows: tuple[int, int]) -> None:
        lo, hi = rows
        theta = lfilter(b, a, abs_r[lo:hi], axis=-1)
        on, ln = onset[lo:hi], lengths[lo:hi]
        wmax[lo:hi] = window_max_of_rows(theta, on, ln, nw)
        if math.isfinite(threshold):
            idx = first_crossing(theta, threshold, window_mask(theta.shape, on, ln))
            det[lo:hi] = np.where(idx >= 0, (idx - on) * dt, np.inf)
        if not fault_maxima:
            return
        before = col < on[:, None]
        pmax = np.where(before, theta, -np.inf).max(axis=1)
        pre[lo:hi] = np.where(on > 0, pmax, math.nan)
        theta[col >= ln[:, None]] = -np.inf
        max_theta[lo:hi] = theta.max(axis=1)

    _map(fault_block, _blocks(n_free, m), workers)
    return RunMetrics(eta, float(t_d), threshold, n_free, max_theta, pre, wmax, det)


def criteria_of(metrics: RunMetrics, eps: float = 0.0) -> Criteria:
    """``J_f, J_d, C_RB, C_DT`` and the worst runs, reduced from per-run metrics.

    Needs fault-free and fault runs. ``J_th`` is the metrics' threshold.
    """
    nf = metrics.n_free
    free_max = metrics.max_theta[:nf]
    window = metrics.window_max[nf:]
    times = metrics.detection_time[nf:]
    if free_max.size == 0 or window.size == 0:
        raise ValueError(
            f"the criteria need fault-free and fault runs, got {free_max.size} and {window.size}"
        )
    worst_free = int(np.argmax(free_max))
    worst = int(np.argmin(window))
    slowest = int(np.argmax(times))
    j_f, j_d = float(free_max[worst_free]), float(window[worst])
    return Criteria(
        J_f=j_f,
        J_d=j_d,
        C_RB=robustness(j_f, j_d),
        C_DT=float(times[slowest]),
        J_th=metrics.threshold,
        detection_times=_readonly(times),
        free_max=_readonly(free_max),
        window_max=_readonly(window),
        worst_free=worst_free,
        worst_fault=nf + worst,
        slowest_fault=nf + slowest,
        eta=metrics.eta,
        t_d=metrics.t_d,
        eps=float(eps),
    )


def evaluate(
    trace_set: TraceSet,
    eta: Eta | Sequence[float] | Mapping[str, float],
    t_d: float,
    eps: float = 0.0,
    residual: LinearResidual | None = None,
    *,
    workers: int = 1,
) -> Criteria:
    """``J_f``, ``J_d``, ``C_RB``, ``C_DT`` and per-run detection times for one ``eta``.

    :func:`criteria_of` of :func:`run_metrics` (with ``J_th = (1 + eps) J_f``): the one
    computation behind every criterion a table, map or check shows.

    Parameters
    ----------
    trace_set : TraceSet
        With at least one fault-free and one fault run.
    eta : Eta or sequence or mapping
        ``(alpha, beta, gamma)`` or ``(alpha, beta, gamma, a)``.
    t_d : float
        Detectability window [s] for ``J_d``.
    eps : float, optional
        Threshold margin: ``J_th = (1 + eps) J_f`` for ``C_DT``. Default 0.
    residual : LinearResidual, optional
        Explicit residual generator (instead of ``eta.a`` or the default).
    workers : int, optional
        Threads over row blocks (see :func:`run_metrics`). Default 1.

    Returns
    -------
    Criteria

    Examples
    --------
    A fault-free run with ``|r| = 0.1`` and a fault run whose residual steps to 1
    at row 10 (``dt = 0.1``, ``alpha = 1``, ``beta = 0``):

    >>> import numpy as np
    >>> ident = LinearResidual([1.0], [1.0], [0.0], [1.0], dt=0.1)   # r = y
    >>> y = np.vstack([np.full(50, 0.1), np.r_[np.zeros(10), np.ones(40)]])
    >>> ts = TraceSet(y, np.zeros_like(y), dt=0.1, onset=[-1, 10], residual=ident)
    >>> c = evaluate(ts, (1.0, 0.0, 0.0), t_d=1.0, eps=0.5)
    >>> c.J_f, c.J_d, c.C_RB, c.J_th, c.C_DT
    (0.1, 1.0, 0.1, 0.15000000000000002, 0.0)
    """
    if isinstance(trace_set, TraceSet) and (trace_set.n_free == 0 or trace_set.n_fault == 0):
        raise ValueError(
            f"evaluate needs fault-free and fault runs, got {trace_set.n_free} and "
            f"{trace_set.n_fault}"
        )
    metrics = run_metrics(
        trace_set, eta, t_d, eps=eps, residual=residual, workers=workers, fault_maxima=False
    )
    return criteria_of(metrics, eps)  # reads no fault run's max_theta
