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
from collections import OrderedDict
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy import signal

from fddflight.fdd.decision import _as_rows, detection_times, first_crossing, window_mask
from fddflight.fdd.evaluation import Narendra
from fddflight.fdd.residual import LinearResidual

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


# --------------------------------------------------------------------------- parameters


@dataclass(frozen=True)
class Eta:
    """FDD parameter vector ``eta``.

    Parameters
    ----------
    alpha, beta, gamma : float
        Narendra filter weights and forgetting factor (see :class:`Narendra`).
    a : float or None, optional
        Residual pole [1/s] of the first-order actuator residual; None keeps the
        trace set's default residual generator.

    Examples
    --------
    >>> Eta.coerce((0.01, 0.78, 0.001))
    Eta(alpha=0.01, beta=0.78, gamma=0.001, a=None)
    >>> Eta.coerce({"alpha": 1.0, "beta": 0.0, "gamma": 0.0, "a": 10.0}).a
    10.0
    """

    alpha: float
    beta: float
    gamma: float
    a: float | None = None

    @classmethod
    def coerce(cls, eta: Eta | Sequence[float] | Mapping[str, float]) -> Eta:
        """An :class:`Eta` from an Eta, ``(alpha, beta, gamma[, a])`` or a mapping."""
        if isinstance(eta, Eta):
            return eta
        if isinstance(eta, Mapping):
            unknown = set(eta) - {"alpha", "beta", "gamma", "a"}
            if unknown:
                raise ValueError(f"eta: unknown parameter(s) {sorted(unknown)}")
            return cls(**{k: float(v) if v is not None else None for k, v in eta.items()})
        values = [float(v) for v in eta]
        if len(values) not in (3, 4):
            raise ValueError(f"eta must be (alpha, beta, gamma[, a]), got {len(values)} values")
        return cls(*values)

    def narendra(self, dt: float) -> Narendra:
        """The :class:`Narendra` filter of this ``eta`` (validates the parameters)."""
        return Narendra(self.alpha, self.beta, self.gamma, dt)


# --------------------------------------------------------------------------- trace set


def _readonly(arr: np.ndarray) -> np.ndarray:
    arr.flags.writeable = False
    return arr


class TraceSet:
    """Immutable stack of logged ``(y, u)`` traces: fault-free runs and fault runs.

    Rows are stored **fault-free runs first, then fault runs**, each group in the
    order given; ``run_ids``, ``labels`` and every run index returned by the
    criteria refer to this stored order (:attr:`free` and :attr:`fault` are the two
    row slices).

    Parameters
    ----------
    y, u : array_like, shape (m, n)
        Measurement and command [deg] of ``m`` runs, padded to ``n`` rows.
    dt : float
        Sample time [s] shared by all runs.
    onset : array_like of int, shape (m,)
        Fault onset row of each run; a negative value marks a fault-free run.
    lengths : array_like of int, shape (m,), optional
        Valid rows of each run (runs that diverged are shorter). Rows at or beyond
        a run's length are ignored: the stored copy repeats the last valid sample
        there so the filters stay finite. Default: all ``n``. A fault run must
        extend past its onset (``length > onset``).
    run_ids : sequence of str, optional
        Run identifiers (default ``"0", "1", ...`` in the given order).
    labels : sequence of mapping, optional
        Per-run metadata (envelope point, maneuver, ...), kept read-only.
    k0 : float, optional
        Actuator gain [1/s] for residuals built from a pole ``a``
        (:meth:`LinearResidual.actuator_first_order`).
    residual : LinearResidual, optional
        Default residual generator when ``eta`` has no pole ``a``.
    cache_size : int, optional
        Number of ``|r|`` arrays (one per residual generator) kept (LRU), default 4.

    Examples
    --------
    >>> import numpy as np
    >>> ts = TraceSet(np.zeros((3, 10)), np.zeros((3, 10)), dt=0.1, onset=[5, -1, -1], k0=15.7)
    >>> ts.n_free, ts.n_fault, ts.run_ids
    (2, 1, ('1', '2', '0'))
    >>> ts.abs_residual(10.0).shape
    (3, 10)
    """

    __slots__ = (
        "_y",
        "_u",
        "_dt",
        "_onset",
        "_lengths",
        "_run_ids",
        "_labels",
        "_k0",
        "_residual",
        "_n_free",
        "_cache",
        "_cache_size",
        "_masks",
        "_inverse",
    )

    def __init__(
        self,
        y: npt.ArrayLike,
        u: npt.ArrayLike,
        dt: float,
        onset: npt.ArrayLike,
        lengths: npt.ArrayLike | None = None,
        run_ids: Sequence[str] | None = None,
        labels: Sequence[Mapping[str, Any]] | None = None,
        *,
        k0: float | None = None,
        residual: LinearResidual | None = None,
        cache_size: int = 4,
    ) -> None:
        y = np.asarray(y, dtype=float)
        u = np.asarray(u, dtype=float)
        if y.ndim != 2 or y.shape != u.shape:
            raise ValueError(
                f"y and u must be 2-D (runs, samples) of equal shape, got {y.shape}, {u.shape}"
            )
        m, n = y.shape
        if n == 0:
            raise ValueError("traces must have at least one sample")
        dt = float(dt)
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be a finite positive number, got {dt!r}")
        onset = np.asarray(onset)
        if onset.shape != (m,) or not np.issubdtype(onset.dtype, np.integer):
            raise ValueError(f"onset must be {m} integers (negative: fault-free)")
        if lengths is None:
            lengths = np.full(m, n, dtype=np.int64)
        else:
            lengths = np.asarray(lengths)
            if lengths.shape != (m,) or not np.issubdtype(lengths.dtype, np.integer):
                raise ValueError(f"lengths must be {m} integers")
            if np.any(lengths < 1) or np.any(lengths > n):
                raise ValueError(f"lengths must be in [1, {n}]")
        is_fault = onset >= 0
        late = is_fault & (onset >= lengths)
        if np.any(late):
            raise ValueError(
                f"fault run(s) at row(s) {np.flatnonzero(late).tolist()} end at or before their "
                "onset: they carry no post-fault data"
            )
        if run_ids is None:
            run_ids = [str(i) for i in range(m)]
        run_ids = tuple(str(r) for r in run_ids)
        if len(run_ids) != m:
            raise ValueError(f"run_ids must have {m} entries, got {len(run_ids)}")
        if labels is not None:
            labels = tuple(MappingProxyType(dict(lab)) for lab in labels)
            if len(labels) != m:
                raise ValueError(f"labels must have {m} entries, got {len(labels)}")
        if k0 is not None:
            k0 = float(k0)
            if not (math.isfinite(k0) and k0 > 0.0):
                raise ValueError(f"k0 must be a finite positive number, got {k0!r}")
        if residual is not None and not isinstance(residual, LinearResidual):
            raise TypeError("residual must be a LinearResidual")
        if residual is not None and not math.isclose(residual.dt, dt, rel_tol=1e-12):
            raise ValueError(f"residual.dt = {residual.dt!r} differs from dt = {dt!r}")
        if int(cache_size) < 1:
            raise ValueError("cache_size must be >= 1")

        order = np.concatenate([np.flatnonzero(~is_fault), np.flatnonzero(is_fault)])
        identity = bool(np.array_equal(order, np.arange(m)))
        y = np.array(y if identity else y[order], dtype=float, order="C", copy=True)
        u = np.array(u if identity else u[order], dtype=float, order="C", copy=True)
        lengths = np.asarray(lengths, dtype=np.int64)[order]
        for i in np.flatnonzero(lengths < n):  # repeat the last valid sample
            y[i, lengths[i] :] = y[i, lengths[i] - 1]
            u[i, lengths[i] :] = u[i, lengths[i] - 1]
        if not (np.all(np.isfinite(y)) and np.all(np.isfinite(u))):
            raise ValueError("y and u must be finite within each run's length")
        self._y = _readonly(y)
        self._u = _readonly(u)
        self._dt = dt
        self._onset = _readonly(np.where(is_fault, onset, -1).astype(np.int64)[order])
        self._lengths = _readonly(lengths)
        self._run_ids = tuple(run_ids[i] for i in order)
        self._labels = None if labels is None else tuple(labels[i] for i in order)
        self._k0 = k0
        self._residual = residual
        self._n_free = int(np.count_nonzero(~is_fault))
        self._cache: OrderedDict[LinearResidual, np.ndarray] = OrderedDict()
        self._cache_size = int(cache_size)
        self._masks: dict[Any, Any] = {}
        self._inverse: dict[Any, np.ndarray] = {}

    @classmethod
    def from_runs(
        cls,
        y: Sequence[npt.ArrayLike],
        u: Sequence[npt.ArrayLike],
        dt: float,
        onset: Sequence[int | None],
        run_ids: Sequence[str] | None = None,
        labels: Sequence[Mapping[str, Any]] | None = None,
        **kwargs: Any,
    ) -> TraceSet:
        """Build from per-run 1-D arrays of possibly different lengths.

        Parameters
        ----------
        y, u : sequence of array_like
            One 1-D array per run (``y[i]`` and ``u[i]`` of equal length).
        dt : float
            Sample time [s].
        onset : sequence of int or None
            Fault onset row per run; None (or negative) for a fault-free run.
        run_ids, labels, **kwargs
            As for :class:`TraceSet`.

        Examples
        --------
        >>> import numpy as np
        >>> ts = TraceSet.from_runs([np.zeros(5), np.zeros(3)], [np.zeros(5), np.zeros(3)],
        ...                         dt=0.1, onset=[None, 1])
        >>> ts.lengths
        array([5, 3])
        """
        if not (len(y) == len(u) == len(onset)):
            raise ValueError("y, u and onset must have one entry per run")
        ys = [np.asarray(v, dtype=float).ravel() for v in y]
        us = [np.asarray(v, dtype=float).ravel() for v in u]
        for i, (a, b) in enumerate(zip(ys, us, strict=True)):
            if a.size != b.size or a.size == 0:
                raise ValueError(f"run {i}: y and u must be non-empty and of equal length")
        lengths = np.array([a.size for a in ys], dtype=np.int64)
        n = int(lengths.max()) if lengths.size else 1
        yy = np.zeros((len(ys), n))
        uu = np.zeros((len(ys), n))
        for i, (a, b) in enumerate(zip(ys, us, strict=True)):
            yy[i, : a.size] = a
            uu[i, : b.size] = b
        on = np.array([-1 if k is None else int(k) for k in onset], dtype=np.int64)
        return cls(yy, uu, dt, on, lengths, run_ids, labels, **kwargs)

    # ------------------------------------------------------------------ attributes

    @property
    def y(self) -> np.ndarray:
        """Measurements, shape (m, n), read-only."""
        return self._y

    @property
    def u(self) -> np.ndarray:
        """Commands, shape (m, n), read-only."""
        return self._u

    @property
    def dt(self) -> float:
        """Sample time [s]."""
        return self._dt

    @property
    def onset(self) -> np.ndarray:
        """Fault onset row per run, -1 for fault-free runs."""
        return self._onset

    @property
    def lengths(self) -> np.ndarray:
        """Valid rows per run."""
        return self._lengths

    @property
    def run_ids(self) -> tuple[str, ...]:
        """Run identifiers in stored order."""
        return self._run_ids

    @property
    def labels(self) -> tuple[Mapping[str, Any], ...] | None:
        """Per-run metadata in stored order, or None."""
        return self._labels

    @property
    def k0(self) -> float | None:
        """Actuator gain for residuals built from a pole ``a``."""
        return self._k0

    @property
    def residual(self) -> LinearResidual | None:
        """Default residual generator."""
        return self._residual

    @property
    def n_runs(self) -> int:
        """Number of runs ``m``."""
        return self._y.shape[0]

    @property
    def n_samples(self) -> int:
        """Padded trace length ``n``."""
        return self._y.shape[1]

    @property
    def n_free(self) -> int:
        """Number of fault-free runs."""
        return self._n_free

    @property
    def n_fault(self) -> int:
        """Number of fault runs."""
        return self._y.shape[0] - self._n_free

    @property
    def free(self) -> slice:
        """Row slice of the fault-free runs."""
        return slice(0, self._n_free)

    @property
    def fault(self) -> slice:
        """Row slice of the fault runs."""
        return slice(self._n_free, self._y.shape[0])

    _CACHES = ("_cache", "_masks", "_inverse")

    def __getstate__(self) -> dict[str, Any]:
        """Pickle the data only; the caches are rebuilt on demand (small pickles)."""
        state = {k: getattr(self, k) for k in self.__slots__ if k not in self._CACHES}
        if state["_labels"] is not None:  # mappingproxy does not pickle
            state["_labels"] = tuple(dict(lab) for lab in state["_labels"])
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        for k, v in state.items():
            if isinstance(v, np.ndarray):
                v.flags.writeable = False
            object.__setattr__(self, k, v)
        if self._labels is not None:
            self._labels = tuple(MappingProxyType(lab) for lab in self._labels)
        self._cache = OrderedDict()
        self._masks = {}
        self._inverse = {}

    def __repr__(self) -> str:
        return (
            f"TraceSet({self.n_free} fault-free + {self.n_fault} fault runs x "
            f"{self.n_samples} samples, dt={self._dt!r})"
        )

    # ------------------------------------------------------------------ residuals

    def resolve_residual(
        self, a: float | None = None, residual: LinearResidual | None = None
    ) -> LinearResidual:
        """The residual generator for a pole ``a``, an explicit one, or the default."""
        if a is not None and residual is not None:
            raise ValueError("give either a residual pole a or a residual, not both")
        if residual is not None:
            if not isinstance(residual, LinearResidual):
                raise TypeError("residual must be a LinearResidual")
            if not math.isclose(residual.dt, self._dt, rel_tol=1e-12):
                raise ValueError(f"residual.dt = {residual.dt!r} differs from dt = {self._dt!r}")
            return residual
        if a is not None:
            if self._k0 is None:
                raise ValueError("a residual pole a needs the TraceSet's k0")
            return LinearResidual.actuator_first_order(a, self._k0, self._dt)
        if self._residual is None:
            raise ValueError("no residual generator: give a pole a (with k0) or a residual")
        return self._residual

    def abs_residual(
        self, a: float | None = None, residual: LinearResidual | None = None
    ) -> np.ndarray:
        """``|r|`` of every run, shape (m, n), read-only, cached per residual generator.

        Parameters
        ----------
        a : float, optional
            Residual pole [1/s]: uses ``actuator_first_order(a, k0, dt)``.
        residual : LinearResidual, optional
            An explicit residual generator. With neither, the default one.

        Returns
        -------
        numpy.ndarray
            Rows beyond a run's length hold the residual of the repeated last
            sample; the criteria ignore them.

        Notes
        -----
        A residual from :meth:`LinearResidual.actuator_first_order` is computed as
        ``R_d(z) v`` from the cached :meth:`inverse_model` (one first-order pass for
        a new pole); it equals ``residual.filter(y, u)`` up to rounding. Other
        residuals use :meth:`LinearResidual.filter`.
        """
        res = self.resolve_residual(a, residual)
        cached = self._cache.get(res)
        if cached is not None:
            self._cache.move_to_end(res)
            return cached
        design = res.actuator_design
        if design is None:
            r = res.filter(self._y, self._u)
        else:  # r = R_d(z) v: one first-order pass on the cached inverse-model signal
            pole, k0 = design
            one_q = -math.expm1(-pole * self._dt)
            v = self.inverse_model(k0)
            zi = (1.0 - one_q) * v[:, :1]  # at rest: r_{-1} = v_0 (= y_0 - u_0)
            r, _ = signal.lfilter([one_q], [1.0, one_q - 1.0], v, axis=-1, zi=zi)
        np.abs(r, out=r)
        self._cache[res] = _readonly(r)
        while len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return r

    def inverse_model(self, k0: float | None = None) -> np.ndarray:
        """``v = G_d(z)^{-1} y - u`` of every run for the ZOH first-order actuator.

        ``v_n = (y_n - y_{n-1}) / (1 - p) + (y_{n-1} - u_{n-1})`` with
        ``p = exp(-k0 dt)`` and ``y_{-1} = y_0``, ``u_{-1} = u_0``: the fault
        estimate (``v_n = f_{n-1}`` exactly for the linear ZOH actuator; exactly 0 on
        a trimmed segment). The residual of
        :meth:`LinearResidual.actuator_first_order` is ``r = R_d(z) v`` for any pole
        ``a``, so ``v`` is cached (per ``k0``, the two most recent) and a new pole
        costs one first-order filter pass.

        Parameters
        ----------
        k0 : float, optional
            Actuator gain [1/s]; default the trace set's ``k0``.

        Returns
        -------
        numpy.ndarray, shape (m, n), read-only
        """
        k0 = self._k0 if k0 is None else float(k0)
        if k0 is None:
            raise ValueError("inverse_model needs k0")
        key = ("inverse_model", k0)
        if key in self._inverse:
            return self._inverse[key]
        y, u = self._y, self._u
        v = np.empty_like(y)
        np.subtract(y[:, 1:], y[:, :-1], out=v[:, 1:])
        v[:, 0] = 0.0
        v *= 1.0 / -math.expm1(-k0 * self._dt)
        v[:, 1:] += y[:, :-1] - u[:, :-1]  # difference first: exact on a trim
        v[:, 0] += y[:, 0] - u[:, 0]
        if len(self._inverse) >= 2:
            self._inverse.pop(next(iter(self._inverse)))
        self._inverse[key] = _readonly(v)
        return v

    def theta(
        self,
        eta: Eta | Sequence[float] | Mapping[str, float],
        residual: LinearResidual | None = None,
    ) -> np.ndarray:
        """Evaluation signal ``theta`` of every run, shape (m, n) (for plots and checks)."""
        eta = Eta.coerce(eta)
        nar = eta.narendra(self._dt)
        return nar.evaluate(self.abs_residual(eta.a, residual))

    # ------------------------------------------------------------------ cached masks

    def _free_short(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Short fault-free rows and their invalid-sample mask, None if all full."""
        key = "free_short"
        if key not in self._masks:
            n = self.n_samples
            rows = np.flatnonzero(self._lengths[: self._n_free] < n)
            if rows.size:
                mask = np.arange(n)[None, :] >= self._lengths[rows][:, None]
                self._masks[key] = (rows, mask)
            else:
                self._masks[key] = None
        return self._masks[key]

    def _post_onset(self) -> np.ndarray:
        """Mask (n_fault, n) of the rows ``onset <= col < length`` of the fault runs."""
        key = "post_onset"
        if key not in self._masks:
            sl = self.fault
            self._masks[key] = window_mask(
                (self.n_fault, self.n_samples), self._onset[sl], self._lengths[sl]
            )
        return self._masks[key]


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
