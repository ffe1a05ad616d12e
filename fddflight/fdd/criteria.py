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
from scipy import signal

from fddflight.fdd.decision import _as_rows, detection_times, first_crossing
from fddflight.fdd.residual import LinearResidual
from fddflight.fdd.traceset import Eta, TraceSet, _readonly

__all__ = [
    "Eta",
    "TraceSet",
    "Criteria",
    "LeastDetectableFault",
    "evaluate",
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


def _row_chunks(start: int, stop: int, parts: int) -> list[tuple[int, int]]:
    edges = np.linspace(start, stop, max(1, min(parts, stop - start)) + 1).round().astype(int)
    return [(int(lo), int(hi)) for lo, hi in zip(edges[:-1], edges[1:], strict=True) if hi > lo]


def _map(fn: Callable[[tuple[int, int]], Any], chunks: list[tuple[int, int]], workers: int):
    if workers == 1 or len(chunks) == 1:
        return [fn(c) for c in chunks]
    with ThreadPoolExecutor(max_workers=workers) as pool:  # lfilter releases the GIL
        return list(pool.map(fn, chunks))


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

    ``|r|`` is taken from the trace set's cache (computed once per residual
    generator, i.e. per pole ``a``); a new ``(alpha, beta, gamma)`` then costs one
    :func:`scipy.signal.lfilter` pass over all traces (the one-pass form of
    :meth:`Narendra.theta_coefficients`) and a few reductions, with no Python loop
    over runs. Only what the criteria need is kept: ``max theta`` of the fault-free
    runs, then (with ``J_th`` known) the window maximum and first crossing of each
    fault run.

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
        Threads over row blocks (``lfilter`` releases the GIL). Default 1; leave it
        at 1 when the caller already evaluates in parallel processes.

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
    if not isinstance(trace_set, TraceSet):
        raise TypeError("trace_set must be a TraceSet")
    eta = Eta.coerce(eta)
    eps = float(eps)
    if not (math.isfinite(eps) and eps >= 0.0):
        raise ValueError(f"eps must be a finite number >= 0, got {eps!r}")
    workers = int(workers)
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers!r}")
    nw = window_samples(t_d, trace_set.dt)
    if trace_set.n_free == 0 or trace_set.n_fault == 0:
        raise ValueError(
            f"evaluate needs fault-free and fault runs, got {trace_set.n_free} and "
            f"{trace_set.n_fault}"
        )
    nar = eta.narendra(trace_set.dt)
    abs_r = trace_set.abs_residual(eta.a, residual)
    b, a = nar.theta_coefficients()
    n_free = trace_set.n_free
    short = trace_set._free_short()
    post_onset = trace_set._post_onset()

    # fault-free runs: only max_t theta is needed
    def free_part(rows: tuple[int, int]) -> np.ndarray:
        lo, hi = rows
        theta = signal.lfilter(b, a, abs_r[lo:hi], axis=-1)
        out = theta.max(axis=1)
        if short is not None:
            sel = (short[0] >= lo) & (short[0] < hi)
            if np.any(sel):
                sub = theta[short[0][sel] - lo]
                sub[short[1][sel]] = -np.inf
                out[short[0][sel] - lo] = sub.max(axis=1)
        return out

    free_max = np.concatenate(_map(free_part, _row_chunks(0, n_free, workers), workers))
    worst_free = int(np.argmax(free_max))
    j_f = float(free_max[worst_free])
    j_th = (1.0 + eps) * j_f

    # fault runs: window max for J_d and the first crossing of J_th after onset
    def fault_part(rows: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = rows
        theta = signal.lfilter(b, a, abs_r[n_free + lo : n_free + hi], axis=-1)
        sl = slice(n_free + lo, n_free + hi)
        wmax = window_max_of_rows(theta, trace_set.onset[sl], trace_set.lengths[sl], nw)
        return wmax, first_crossing(theta, j_th, post_onset[lo:hi])

    parts = _map(fault_part, _row_chunks(0, trace_set.n_fault, workers), workers)
    window_max = np.concatenate([p[0] for p in parts])
    idx = np.concatenate([p[1] for p in parts])
    worst = int(np.argmin(window_max))
    j_d = float(window_max[worst])
    onset = trace_set.onset[n_free:]
    times = np.where(idx >= 0, (idx - onset) * trace_set.dt, np.inf)
    slowest = int(np.argmax(times))
    return Criteria(
        J_f=j_f,
        J_d=j_d,
        C_RB=robustness(j_f, j_d),
        C_DT=float(times[slowest]),
        J_th=j_th,
        detection_times=_readonly(times),
        free_max=_readonly(free_max),
        window_max=_readonly(window_max),
        worst_free=worst_free,
        worst_fault=n_free + worst,
        slowest_fault=n_free + slowest,
        eta=eta,
        t_d=float(t_d),
        eps=eps,
    )


# --------------------------------------------------------------------------- C_LF


@dataclass(frozen=True)
class LeastDetectableFault:
    """Result of :func:`least_detectable_fault`.

    Attributes
    ----------
    amplitude : float
        Smallest amplitude found to be detected (``max theta >= threshold``): the
        upper end of the final bracket, so ``C_LF <= amplitude``.
    lower : float
        Largest amplitude found not to be detected (lower end of the bracket).
    max_theta : float
        Callback value at ``amplitude``.
    evaluations : int
        Number of callback calls (including the two bracket checks).
    """

    amplitude: float
    lower: float
    max_theta: float
    evaluations: int


def least_detectable_fault(
    simulate_max_theta: Callable[[float], float],
    threshold: float,
    lo: float,
    hi: float,
    rel_tol: float = 1e-3,
    max_evaluations: int = 100,
) -> LeastDetectableFault:
    """``C_LF``: the least fault amplitude still detected, by bisection (eq. 14-16).

    Finds the smallest amplitude ``A`` in ``[lo, hi]`` with
    ``simulate_max_theta(A) >= threshold``, where the callback returns the
    detectability value of amplitude ``A``: the min over runs of ``max theta`` in
    the window ``[t_f, t_f + t_d]`` (``J_d`` for the fault set scaled to ``A``).
    With ``threshold = (1 + eps) J_f`` this is eq. 15.

    Assumes the callback is non-decreasing in ``A`` (a larger fault gives a larger
    residual; exact for a linear residual and an additive fault). The bracket is
    checked: ``lo`` must not be detected and ``hi`` must be.

    Parameters
    ----------
    simulate_max_theta : callable
        ``amplitude -> min over runs of max theta in the window``; typically runs
        new simulations.
    threshold : float
        ``J_th``.
    lo, hi : float
        Bracket, ``0 <= lo < hi``.
    rel_tol : float, optional
        Stop when ``hi - lo <= rel_tol * hi``. Default 1e-3.
    max_evaluations : int, optional
        Bound on callback calls; ``RuntimeError`` beyond it. Default 100.

    Returns
    -------
    LeastDetectableFault

    Raises
    ------
    ValueError
        For a bad bracket (including ``lo`` detected or ``hi`` not detected) or
        non-positive ``rel_tol``.

    Examples
    --------
    >>> res = least_detectable_fault(lambda amp: 0.5 * amp, threshold=1.0, lo=0.0, hi=10.0,
    ...                              rel_tol=1e-6)
    >>> abs(res.amplitude - 2.0) <= 1e-6 * 2.0, res.evaluations
    (True, 25)
    """
    threshold = float(threshold)
    lo, hi, rel_tol = float(lo), float(hi), float(rel_tol)
    if not math.isfinite(threshold):
        raise ValueError(f"threshold must be finite, got {threshold!r}")
    if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo < hi):
        raise ValueError(f"need 0 <= lo < hi (finite), got lo={lo!r}, hi={hi!r}")
    if not (math.isfinite(rel_tol) and rel_tol > 0.0):
        raise ValueError(f"rel_tol must be > 0, got {rel_tol!r}")
    if max_evaluations < 2:
        raise ValueError("max_evaluations must be >= 2")
    g_lo = float(simulate_max_theta(lo))
    g_hi = float(simulate_max_theta(hi))
    evaluations = 2
    if g_lo >= threshold:
        raise ValueError(
            f"lower bracket lo={lo!r} is already detected (max theta {g_lo!r} >= {threshold!r})"
        )
    if not g_hi >= threshold:
        raise ValueError(
            f"upper bracket hi={hi!r} is not detected (max theta {g_hi!r} < {threshold!r})"
        )
    while hi - lo > rel_tol * hi:
        if evaluations >= max_evaluations:
            raise RuntimeError(
                f"C_LF bisection did not reach rel_tol={rel_tol!r} in {max_evaluations} "
                f"evaluations (bracket [{lo!r}, {hi!r}])"
            )
        mid = 0.5 * (lo + hi)
        g = float(simulate_max_theta(mid))
        evaluations += 1
        if g >= threshold:
            hi, g_hi = mid, g
        else:
            lo = mid
    return LeastDetectableFault(amplitude=hi, lower=lo, max_theta=g_hi, evaluations=evaluations)
