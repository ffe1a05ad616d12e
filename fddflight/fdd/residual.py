"""Residual generators: discrete linear filters on the actuator measurement and command.

A residual generator maps the logged measurement ``y`` and command ``u`` of one
actuator to a residual ``r`` that is (ideally) zero without a fault and reacts to
one. :class:`LinearResidual` is the general discrete linear time-invariant one,

.. math::

    r = H_y(z)\\, y + H_u(z)\\, u,

following the sampling convention of ``docs/architecture.md``: row ``n`` may use
``y_n, y_{n-1}, ...`` and ``u_{n-1}, u_{n-2}, ...`` -- the ``u`` path is strictly
causal by one sample, because ``u_n`` only acts on ``y_{n+1}``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from fddflight.fdd.iir import lfilter

__all__ = ["LinearResidual", "ResidualStepper"]

#: relative size under which a discretised u-path feed-through counts as zero
_FEEDTHROUGH_RTOL = 1e-12


def _normalise(b: npt.ArrayLike, a: npt.ArrayLike, name: str) -> tuple[np.ndarray, np.ndarray]:
    b = np.atleast_1d(np.asarray(b, dtype=float)).ravel()
    a = np.atleast_1d(np.asarray(a, dtype=float)).ravel()
    if b.size == 0 or a.size == 0:
        raise ValueError(f"{name}: numerator and denominator must not be empty")
    if not (np.all(np.isfinite(b)) and np.all(np.isfinite(a))):
        raise ValueError(f"{name}: coefficients must be finite")
    if a[0] == 0.0:
        raise ValueError(f"{name}: leading denominator coefficient a[0] must not be zero")
    b, a = b / a[0], a / a[0]
    # trailing zeros in z^-1 powers are redundant; keep at least one coefficient
    a = np.trim_zeros(a, "b") if np.any(a[1:]) else a[:1]
    b = np.trim_zeros(b, "b") if np.any(b) else b[:1] * 0.0
    return b, a


def _poly_mul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The product of two polynomials' coefficients, term by term in a fixed order (what
    ``np.convolve`` gives, without its BLAS dot products, whose order of summation is
    the CPU's: the same bits on every machine)."""
    out = np.zeros(p.size + q.size - 1)
    for i, c in enumerate(p.tolist()):
        out[i : i + q.size] += c * q
    return out


def _pad(c: np.ndarray, size: int) -> np.ndarray:
    out = np.zeros(size)
    out[: c.size] = c
    return out


class LinearResidual:
    """Discrete linear residual generator ``r = H_y(z) y + H_u(z) u``.

    The coefficients are two discrete transfer functions in ascending powers of
    ``z^{-1}`` (the :func:`scipy.signal.lfilter` convention), normalised to
    ``a[0] = 1``::

        H_y(z) = (b_y[0] + b_y[1] z^-1 + ...) / (1 + a_y[1] z^-1 + ...)
        H_u(z) = (b_u[0] + b_u[1] z^-1 + ...) / (1 + a_u[1] z^-1 + ...)

    with ``b_u[0] == 0`` (strictly causal ``u`` path, see the sampling convention).
    Internally both paths are put on a common denominator ``a`` of order ``N``
    (``a_y`` if ``a_y == a_u``, else the product) and realised in direct form I::

        r_n = sum_k b_y[k] y_{n-k} + sum_{k>=1} b_u[k] u_{n-k} - sum_{k>=1} a[k] r_{n-k}

    The offline :meth:`filter` and the online :meth:`stepper` use the same
    realisation. Both start in the steady state of the row-0 inputs: all samples
    before row 0 are taken equal to ``y_0``, ``u_0`` and the filter is at rest
    there, so a trimmed trace does not produce a start-up transient. This needs a
    stable filter: every pole must lie strictly inside the unit circle.

    Instances are immutable, hashable and compare equal when their coefficients
    and ``dt`` are equal (so they can key a cache).

    Parameters
    ----------
    b_y, a_y : array_like
        Numerator and denominator of the ``y`` path.
    b_u, a_u : array_like
        Numerator and denominator of the ``u`` path; ``b_u[0]`` must be 0.
    dt : float
        Sample time [s] the coefficients were designed for.

    Raises
    ------
    ValueError
        For empty or non-finite coefficients, ``a[0] == 0``, ``b_u[0] != 0``, an
        unstable common denominator or a non-positive ``dt``.

    See Also
    --------
    LinearResidual.actuator_first_order : paper eq. 26, exact for the ZOH actuator.
    LinearResidual.from_continuous : discretise a continuous residual generator.

    Examples
    --------
    A residual that is the measurement minus the delayed command:

    >>> import numpy as np
    >>> res = LinearResidual([1.0], [1.0], [0.0, -1.0], [1.0], dt=0.01)
    >>> res.filter(np.array([1.0, 1.0, 2.0]), np.array([1.0, 2.0, 2.0]))
    array([0., 0., 0.])
    """

    __slots__ = ("_b_y", "_a_y", "_b_u", "_a_u", "_dt", "_by", "_bu", "_a", "_key", "_design")

    def __init__(
        self,
        b_y: npt.ArrayLike,
        a_y: npt.ArrayLike,
        b_u: npt.ArrayLike,
        a_u: npt.ArrayLike,
        dt: float,
    ) -> None:
        dt = float(dt)
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be a finite positive number, got {dt!r}")
        by, ay = _normalise(b_y, a_y, "y path")
        bu, au = _normalise(b_u, a_u, "u path")
        if bu[0] != 0.0:
            raise ValueError(
                "u path: b_u[0] must be 0 (the command u_n acts on y_{n+1} only, so row n "
                f"may use u_{{n-1}}, u_{{n-2}}, ...); got b_u[0] = {bu[0]!r}"
            )
        if ay.size == au.size and np.array_equal(ay, au):
            a, by_c, bu_c = ay, by, bu
        else:
            a, by_c, bu_c = _poly_mul(ay, au), _poly_mul(by, au), _poly_mul(bu, ay)
        size = max(a.size, by_c.size, bu_c.size, 2)  # order >= 1 keeps one code path
        a, by_c, bu_c = _pad(a, size), _pad(by_c, size), _pad(bu_c, size)
        poles = np.roots(a) if size > 1 else np.array([])
        if poles.size and np.max(np.abs(poles)) >= 1.0:
            raise ValueError(
                "residual generator is not stable (pole magnitude "
                f"{np.max(np.abs(poles)):.6g} >= 1): it has no steady state to start from"
            )
        self._b_y, self._a_y, self._b_u, self._a_u = (
            tuple(map(float, c)) for c in (by, ay, bu, au)
        )
        self._dt = dt
        self._by, self._bu, self._a = by_c, bu_c, a
        for arr in (self._by, self._bu, self._a):
            arr.flags.writeable = False
        self._key = (self._b_y, self._a_y, self._b_u, self._a_u, dt)
        self._design: tuple[float, float] | None = None

    # ------------------------------------------------------------------ constructors

    @classmethod
    def actuator_first_order(cls, a: float, k0: float, dt: float) -> LinearResidual:
        """Paper eq. 26 for the first-order actuator, exact for its ZOH sampling.

        The continuous design is ``y = k0/(s + k0) (u + f)`` with the residual filter
        ``Q(s) = [a/k0 (s + k0)/(s + a), -a/(s + a)]``, i.e.
        ``r = R(s) (G(s)^{-1} y - u)`` with ``R(s) = a/(s + a)``. At the samples the
        plant is the zero-order-hold (ZOH) sampled actuator (the command is held
        over each step, see the sampling convention)::

            y_{n+1} = p y_n + (1 - p) (u_n + f_n),        p = exp(-k0 dt)

        i.e. ``G_d(z) = (1 - p) z^-1 / (1 - p z^-1)``. The residual is discretised as
        ``r = R_d(z) (G_d(z)^{-1} y - u)`` with ``R_d`` the ZOH equivalent of
        ``a/(s + a)`` (``q = exp(-a dt)``), realigned by the one-sample advance of
        ``G_d^{-1}``::

            r_n = q r_{n-1} + (1 - q) ((y_n - p y_{n-1}) / (1 - p) - u_{n-1})

        For the ZOH plant ``(y_n - p y_{n-1})/(1 - p) - u_{n-1} = f_{n-1}`` exactly,
        so ``r_n = q r_{n-1} + (1 - q) f_{n-1}``: the command is decoupled exactly at
        the samples, and ``r`` is the ZOH-sampled response of ``R(s) = a/(s + a)`` to
        the fault (a step ``F`` at row ``k`` gives ``r_n = F (1 - exp(-a (t_n - t_k)))``
        at every sample). A bilinear (Tustin) or other approximate discretisation of
        ``Q(s)`` would not invert ``G_d`` exactly and leave an ``O(dt^2)`` leak of
        ``u`` into ``r`` that shows up as a false-alarm floor during maneuvers.

        Parameters
        ----------
        a : float
            Residual filter pole [1/s], > 0 (``R_f(s) = a/(s + a)``, eq. 27).
        k0 : float
            Linear actuator gain [1/s], > 0 (15.7 in the paper).
        dt : float
            Sample time [s], > 0.

        Returns
        -------
        LinearResidual
            First-order filter with ``b_y = (1-q)/(1-p) [1, -p]``,
            ``b_u = [0, -(1-q)]`` and common denominator ``[1, -q]``.

        Examples
        --------
        A bias of 1 deg at row 2 on the ZOH actuator, starting trimmed at 3 deg:

        >>> import numpy as np
        >>> a, k0, dt = 10.0, 15.7, 0.01
        >>> res = LinearResidual.actuator_first_order(a, k0, dt)
        >>> p = np.exp(-k0 * dt)
        >>> u = np.full(6, 3.0); f = np.r_[0.0, 0.0, np.ones(4)]
        >>> y = np.empty(6); y[0] = 3.0
        >>> for n in range(5):
        ...     y[n + 1] = p * y[n] + (1 - p) * (u[n] + f[n])
        >>> r = res.filter(y, u)
        >>> np.allclose(r, 1 - np.exp(-a * dt * np.r_[0, 0, 0, 1, 2, 3]), atol=1e-12)
        True
        """
        a, k0, dt = float(a), float(k0), float(dt)
        for name, value in (("a", a), ("k0", k0), ("dt", dt)):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a finite positive number, got {value!r}")
        p = math.exp(-k0 * dt)
        one_q = -math.expm1(-a * dt)  # 1 - q, accurate for small a dt
        one_p = -math.expm1(-k0 * dt)
        q = 1.0 - one_q
        c = one_q / one_p
        den = [1.0, -q]
        res = cls([c, -c * p], den, [0.0, -one_q], den, dt)
        res._design = (a, k0)
        return res

    @classmethod
    def from_continuous(
        cls,
        num_y: Sequence[float],
        den_y: Sequence[float],
        num_u: Sequence[float],
        den_u: Sequence[float],
        dt: float,
        method: str = "zoh",
    ) -> LinearResidual:
        """Discretise a continuous residual generator ``r = Y(s) y + U(s) u``.

        Each path is discretised on its own with :func:`scipy.signal.cont2discrete`.
        If the discretised ``u`` path has a direct feed-through (``b_u[0] != 0``, e.g.
        a biproper ``U(s)``, or the ``bilinear`` and ``foh`` methods), it is delayed by
        one sample (multiplied by ``z^-1``) to respect the sampling convention
        (``u_n`` cannot be used at row ``n``); a feed-through below ``1e-12`` times
        the largest coefficient is treated as zero instead. The ``y`` path may have
        a feed-through.

        Note that this is a generic discretisation: for the first-order actuator of
        eq. 26 use :meth:`actuator_first_order`, which is exact at the samples.

        Parameters
        ----------
        num_y, den_y : sequence of float
            ``Y(s)`` in descending powers of ``s``; must be proper.
        num_u, den_u : sequence of float
            ``U(s)`` in descending powers of ``s``; must be proper.
        dt : float
            Sample time [s], > 0.
        method : str, optional
            Any method of :func:`scipy.signal.cont2discrete` for transfer functions
            (``"zoh"``, ``"foh"``, ``"bilinear"``, ``"impulse"``, ...).

        Returns
        -------
        LinearResidual

        Examples
        --------
        >>> res = LinearResidual.from_continuous([1.0], [1.0], [-10.0], [1.0, 10.0], 0.01)
        >>> res.b_u[0], round(res.a_u[1], 6)
        (0.0, -0.904837)
        """
        dt = float(dt)
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be a finite positive number, got {dt!r}")
        paths = []
        for name, num, den in (("y path", num_y, den_y), ("u path", num_u, den_u)):
            num = np.trim_zeros(np.atleast_1d(np.asarray(num, dtype=float)), "f")
            den = np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=float)), "f")
            if den.size == 0:
                raise ValueError(f"{name}: denominator must not be zero")
            if num.size == 0:
                num = np.zeros(1)
            if num.size > den.size:
                raise ValueError(f"{name}: transfer function must be proper")
            if den.size == 1:  # static gain (cont2discrete would add a cancelling pole at 1)
                paths.append((num / den[0], np.ones(1)))
                continue
            from scipy import signal  # here: a second to import, for this path only

            numd, dend, _ = signal.cont2discrete((num, den), dt, method=method)
            paths.append((np.ravel(numd), np.ravel(dend)))
        (by, ay), (bu, au) = paths
        scale = np.max(np.abs(bu)) if bu.size else 0.0
        if bu[0] != 0.0 and abs(bu[0]) <= _FEEDTHROUGH_RTOL * scale:
            bu = bu.copy()
            bu[0] = 0.0
        if bu[0] != 0.0:
            bu = np.concatenate(([0.0], bu))  # z^-1 U_d(z)
        return cls(by, ay, bu, au, dt)

    # ------------------------------------------------------------------ attributes

    @property
    def b_y(self) -> tuple[float, ...]:
        """Numerator of the ``y`` path (ascending powers of ``z^-1``, ``a_y[0] = 1``)."""
        return self._b_y

    @property
    def a_y(self) -> tuple[float, ...]:
        """Denominator of the ``y`` path."""
        return self._a_y

    @property
    def b_u(self) -> tuple[float, ...]:
        """Numerator of the ``u`` path; ``b_u[0] == 0``."""
        return self._b_u

    @property
    def a_u(self) -> tuple[float, ...]:
        """Denominator of the ``u`` path."""
        return self._a_u

    @property
    def dt(self) -> float:
        """Sample time [s]."""
        return self._dt

    @property
    def actuator_design(self) -> tuple[float, float] | None:
        """``(a, k0)`` when built by :meth:`actuator_first_order`, else None.

        Such a residual factors as ``r = R_d(z) v`` with the inverse-model signal
        ``v = G_d(z)^{-1} y - u`` independent of ``a``; :class:`TraceSet` uses this
        to make a new pole cost one first-order filter pass.
        """
        return self._design

    @property
    def order(self) -> int:
        """Order ``N`` of the common-denominator realisation (at least 1)."""
        return self._a.size - 1

    @property
    def common(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Common-denominator coefficients ``(b_y, b_u, a)``, each of length ``N + 1``."""
        return self._by, self._bu, self._a

    def dc_gains(self) -> tuple[float, float]:
        """Steady-state gains ``(H_y(1), H_u(1))``.

        A residual that decouples a constant trim has ``H_y(1) + H_u(1) == 0``.
        """
        s = float(np.sum(self._a))
        return float(np.sum(self._by)) / s, float(np.sum(self._bu)) / s

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, LinearResidual):
            return NotImplemented
        return self._key == other._key

    def __hash__(self) -> int:
        return hash(self._key)

    def __repr__(self) -> str:
        return (
            f"LinearResidual(b_y={list(self._b_y)}, a_y={list(self._a_y)}, "
            f"b_u={list(self._b_u)}, a_u={list(self._a_u)}, dt={self._dt!r})"
        )

    # ------------------------------------------------------------------ filtering

    def steady_state(self, y0: npt.ArrayLike, u0: npt.ArrayLike) -> np.ndarray:
        """Residual in the steady state of constant inputs ``y0``, ``u0``.

        Parameters
        ----------
        y0, u0 : float or array_like
            Constant inputs (broadcast against each other).

        Returns
        -------
        numpy.ndarray
            ``H_y(1) y0 + H_u(1) u0``, zero for a decoupled trim.
        """
        y0 = np.asarray(y0, dtype=float)
        u0 = np.asarray(u0, dtype=float)
        return (float(np.sum(self._by)) * y0 + float(np.sum(self._bu)) * u0) / float(
            np.sum(self._a)
        )

    def filter(self, y: npt.ArrayLike, u: npt.ArrayLike) -> np.ndarray:
        """Residual of whole traces (offline).

        Parameters
        ----------
        y, u : array_like, shape (..., n)
            Measurement and command, one trace per row along the last axis (for
            example ``(m, n)`` for ``m`` traces of ``n`` rows). Same shape, ``n >= 1``.

        Returns
        -------
        numpy.ndarray, shape (..., n)
            Residual ``r`` (float64). The filter starts in the steady state of the
            row-0 inputs ``y[..., 0]``, ``u[..., 0]``.

        Notes
        -----
        The FIR part ``w_n = sum_k b_y[k] y_{n-k} + b_u[k] u_{n-k}`` is formed first
        (the trim cancels there), then :func:`scipy.signal.lfilter` applies
        ``1/a(z)`` along the last axis with the matching initial conditions.

        Examples
        --------
        >>> import numpy as np
        >>> res = LinearResidual.actuator_first_order(10.0, 15.7, 1 / 120)
        >>> r = res.filter(np.full((2, 3), 2.5), np.full((2, 3), 2.5))   # trimmed at 2.5 deg
        >>> r.shape, bool(np.all(np.abs(r) < 1e-12))
        ((2, 3), True)
        """
        y = np.asarray(y, dtype=float)
        u = np.asarray(u, dtype=float)
        if y.shape != u.shape:
            raise ValueError(f"y and u must have the same shape, got {y.shape} and {u.shape}")
        if y.ndim == 0 or y.shape[-1] == 0:
            raise ValueError("y and u must have at least one sample along the last axis")
        by, bu, a = self._by, self._bu, self._a
        y0 = y[..., :1]
        u0 = u[..., :1]
        w = np.multiply(y, by[0])
        n = y.shape[-1]
        tmp = np.empty_like(w[..., 1:]) if n > 1 else None  # reused: no per-term temporaries
        for k in range(1, by.size):
            for coef, x, x0 in ((by[k], y, y0), (bu[k], u, u0)):
                if coef == 0.0:
                    continue
                if k < n:
                    t = tmp[..., : n - k]
                    np.multiply(x[..., :-k], coef, out=t)
                    w[..., k:] += t
                w[..., : min(k, n)] += coef * x0
        r_ss = self.steady_state(y0, u0)
        # direct form II transposed state of 1/a(z) at rest with output r_ss
        tail = -np.cumsum(a[:0:-1])[::-1]  # z_i = -sum_{j>i} a_j r_ss
        zi = r_ss * tail
        r, _ = lfilter([1.0], a, w, axis=-1, zi=zi)
        return r

    def stepper(self) -> ResidualStepper:
        """Online, one-row-at-a-time version of :meth:`filter`.

        Returns
        -------
        ResidualStepper
            Call ``reset(y0, u0)`` once, then ``step(y_n, u_n)`` for every row
            ``n = 0, 1, ...`` (row 0 included).

        Examples
        --------
        >>> res = LinearResidual.actuator_first_order(10.0, 15.7, 0.01)
        >>> st = res.stepper(); st.reset(2.0, 2.0)
        >>> abs(st.step(2.0, 2.0)) < 1e-12
        True
        """
        return ResidualStepper(self)


class ResidualStepper:
    """Scalar-state online realisation of a :class:`LinearResidual`.

    Uses the same direct-form-I recursion as :meth:`LinearResidual.filter`, on
    plain Python floats. The command ``u`` passed at row ``n`` is only used from row
    ``n + 1`` on (strictly causal ``u`` path).

    Parameters
    ----------
    residual : LinearResidual

    Examples
    --------
    >>> res = LinearResidual.actuator_first_order(10.0, 15.7, 0.01)
    >>> st = ResidualStepper(res); st.reset(0.0, 0.0)
    >>> [round(st.step(0.0, 1.0), 6), round(st.step(0.0, 1.0), 6)]
    [0.0, -0.095163]
    """

    __slots__ = ("_by", "_bu", "_na", "_yh", "_uh", "_rh", "_n")

    def __init__(self, residual: LinearResidual) -> None:
        by, bu, a = residual.common
        self._by = [float(c) for c in by]
        self._bu = [float(c) for c in bu]
        self._na = [-float(c) for c in a]
        self._n = residual.order
        self._yh = [0.0] * self._n  # y_{n-1}, y_{n-2}, ...
        self._uh = [0.0] * self._n
        self._rh = [0.0] * self._n
        self.reset(0.0, 0.0)

    def reset(self, y0: float, u0: float) -> None:
        """Put the filter in the steady state of constant ``y0``, ``u0`` (before row 0)."""
        y0, u0 = float(y0), float(u0)
        r_ss = (sum(self._by) * y0 + sum(self._bu) * u0) / (1.0 - sum(self._na[1:]))
        self._yh = [y0] * self._n
        self._uh = [u0] * self._n
        self._rh = [r_ss] * self._n

    def step(self, y: float, u: float) -> float:
        """Residual ``r_n`` at row ``n`` from ``y_n`` (and the stored ``u_{n-1}, ...``)."""
        by, bu, na, yh, uh, rh = self._by, self._bu, self._na, self._yh, self._uh, self._rh
        w = by[0] * y
        for k in range(1, self._n + 1):
            w += by[k] * yh[k - 1]
            w += bu[k] * uh[k - 1]
        acc = na[self._n] * rh[self._n - 1]
        for k in range(self._n - 1, 0, -1):
            acc += na[k] * rh[k - 1]
        r = w + acc
        yh.insert(0, y)
        yh.pop()
        uh.insert(0, u)
        uh.pop()
        rh.insert(0, r)
        rh.pop()
        return r
