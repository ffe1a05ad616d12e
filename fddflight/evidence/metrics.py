"""Per-run metrics of one eta on a trace set, and the criteria built on them.

:func:`run_metrics` computes, for every run of a :class:`~fddflight.fdd.criteria.TraceSet`
and one parameter vector ``eta``:

- ``max_theta``: max of theta over the run (fault-free runs: their share of ``J_f``);
- ``max_theta_pre``: max before the onset row (the whole run when fault-free);
- ``window_max``: max over the detectability window ``[t_f, t_f + t_d]`` (fault runs:
  their share of ``J_d``; the window has ``floor(t_d/dt) + 1`` rows);
- ``detection_time``: rows from the onset to the first ``theta >= J_th``, times dt
  (fault runs; ``inf`` when missed).

:func:`criteria` reduces them to ``J_f, J_d, C_RB, C_DT`` (a
:class:`~fddflight.fdd.criteria.Criteria`), so every table, map and check that shows a
criterion and a run's share of it shows numbers of one computation. Theta is computed
as :func:`fddflight.fdd.criteria.evaluate` computes it (one ``lfilter`` pass of the
one-pass Narendra coefficients, rows in blocks): the criteria equal its to the last bit.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import signal

from fddflight.fdd.criteria import (
    Criteria,
    Eta,
    TraceSet,
    robustness,
    window_max_of_rows,
    window_samples,
)
from fddflight.fdd.decision import first_crossing, window_mask

__all__ = ["RunMetrics", "criteria", "evaluate_eta", "run_metrics"]

#: trace-set rows filtered at once (bounds the memory of theta)
BLOCK_ROWS = 256


@dataclass(frozen=True, eq=False)
class RunMetrics:
    """Per-run metrics of one eta, arrays of shape ``(n_runs,)`` in trace-set row order.

    Attributes
    ----------
    eta : Eta
    t_d : float
        Detectability window [s].
    threshold : float
        ``J_th`` the detection times and alarms use (NaN: none, e.g. no fault-free run).
    n_free : int
        Rows ``[0, n_free)`` are the fault-free runs, the rest the fault runs.
    max_theta, max_theta_pre, window_max, detection_time : numpy.ndarray
        See the module docstring; NaN where a metric does not apply (``window_max`` and
        ``detection_time`` of a fault-free run, ``max_theta_pre`` of a fault at row 0).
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


def run_metrics(
    trace_set: TraceSet,
    eta: Eta | Sequence[float] | Mapping[str, float],
    t_d: float,
    *,
    eps: float = 0.0,
    threshold: float | None = None,
) -> RunMetrics:
    """The per-run metrics of ``eta`` on every run of ``trace_set``.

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
        is None; ``J_f`` of this trace set's fault-free runs).
    threshold : float, optional
        A given ``J_th`` (the grid's for the worst-case points, a fixed one of the
        scenario).
    """
    eta = Eta.coerce(eta)
    ts = trace_set
    dt = ts.dt
    b, a = eta.narendra(dt).theta_coefficients()
    abs_r = ts.abs_residual(eta.a)
    nw = window_samples(t_d, dt)
    m, n, n_free = ts.n_runs, ts.n_samples, ts.n_free
    lengths, onset = ts.lengths, ts.onset
    max_theta = np.full(m, math.nan)
    pre = np.full(m, math.nan)
    wmax = np.full(m, math.nan)
    det = np.full(m, math.nan)
    col = np.arange(n)[None, :]
    for lo in range(0, n_free, BLOCK_ROWS):
        hi = min(lo + BLOCK_ROWS, n_free)
        theta = signal.lfilter(b, a, abs_r[lo:hi], axis=-1)
        theta[col >= lengths[lo:hi, None]] = -np.inf
        max_theta[lo:hi] = theta.max(axis=1)
    pre[:n_free] = max_theta[:n_free]
    if threshold is None:
        j_f = float(np.max(max_theta[:n_free])) if n_free else math.nan
        threshold = (1.0 + float(eps)) * j_f
    threshold = float(threshold)
    for lo in range(n_free, m, BLOCK_ROWS):
        hi = min(lo + BLOCK_ROWS, m)
        theta = signal.lfilter(b, a, abs_r[lo:hi], axis=-1)
        on, ln = onset[lo:hi], lengths[lo:hi]
        wmax[lo:hi] = window_max_of_rows(theta, on, ln, nw)
        if math.isfinite(threshold):
            idx = first_crossing(theta, threshold, window_mask(theta.shape, on, ln))
            det[lo:hi] = np.where(idx >= 0, (idx - on) * dt, np.inf)
        before = col < on[:, None]
        pmax = np.where(before, theta, -np.inf).max(axis=1)
        pre[lo:hi] = np.where(on > 0, pmax, math.nan)
        theta[col >= ln[:, None]] = -np.inf
        max_theta[lo:hi] = theta.max(axis=1)
    return RunMetrics(eta, float(t_d), threshold, n_free, max_theta, pre, wmax, det)


def criteria(metrics: RunMetrics, eps: float = 0.0) -> Criteria:
    """``J_f, J_d, C_RB, C_DT`` and the worst runs from per-run metrics.

    Needs fault-free and fault runs. ``J_th`` is the metrics' threshold.
    """
    nf = metrics.n_free
    free_max = metrics.max_theta[:nf]
    window = metrics.window_max[nf:]
    times = metrics.detection_time[nf:]
    if free_max.size == 0 or window.size == 0:
        raise ValueError(
            f"criteria need fault-free and fault runs, got {free_max.size} and {window.size}"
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


def evaluate_eta(
    trace_set: TraceSet,
    eta: Eta | Sequence[float] | Mapping[str, float],
    t_d: float,
    eps: float,
    threshold: float | None = None,
) -> tuple[Criteria, RunMetrics]:
    """:func:`criteria` of :func:`run_metrics`: the criteria and the runs' shares."""
    m = run_metrics(trace_set, eta, t_d, eps=eps, threshold=threshold)
    return criteria(m, eps), m


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a
