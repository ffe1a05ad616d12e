"""The parameter vector ``eta`` and the stack of logged traces the criteria are computed on.

:class:`Eta` is ``(alpha, beta, gamma[, a])``; :class:`TraceSet` holds the fault-free
and fault runs' ``(y, u)`` (padded to one length, with each run's valid length and
onset row) and caches ``|r|`` per residual generator.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np
import numpy.typing as npt

from fddflight.fdd.evaluation import Narendra
from fddflight.fdd.iir import lfilter
from fddflight.fdd.residual import LinearResidual

__all__ = ["Eta", "TraceSet"]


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
        "_inverse",
        "_lock",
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
        self._inverse: dict[Any, np.ndarray] = {}
        # the criteria of many etas run in threads (fddflight.evidence.threads): the two
        # evicting caches are filled under this lock
        self._lock = threading.RLock()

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

    _CACHES = ("_cache", "_inverse", "_lock")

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
        self._inverse = {}
        self._lock = threading.RLock()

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
        with self._lock:
            return self._abs_residual(res)

    def _abs_residual(self, res: LinearResidual) -> np.ndarray:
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
            r, _ = lfilter([one_q], [1.0, one_q - 1.0], v, axis=-1, zi=zi)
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
        with self._lock:
            if key not in self._inverse:
                if len(self._inverse) >= 2:
                    self._inverse.pop(next(iter(self._inverse)))
                self._inverse[key] = _readonly(self._inverse_model(k0))
            return self._inverse[key]

    def _inverse_model(self, k0: float) -> np.ndarray:
        y, u = self._y, self._u
        v = np.empty_like(y)
        np.subtract(y[:, 1:], y[:, :-1], out=v[:, 1:])
        v[:, 0] = 0.0
        v *= 1.0 / -math.expm1(-k0 * self._dt)
        v[:, 1:] += y[:, :-1] - u[:, :-1]  # difference first: exact on a trim
        v[:, 0] += y[:, 0] - u[:, 0]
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
