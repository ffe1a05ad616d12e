"""Residual evaluation: the Narendra signal-evaluation filter (paper eq. 8).

.. math::

    \\theta(t) = \\alpha |r(t)| + \\beta \\int_0^t e^{-\\gamma (t - \\tau)} |r(\\tau)|\\, d\\tau

Discretisation
--------------
The fading-memory integral ``I(t)`` is integrated exactly for ``|r|`` held
constant over each step at its value at the start of the step (zero-order hold,
the same convention as the actuator command in ``docs/architecture.md``)::

    I_0 = 0,   I_n = e I_{n-1} + g |r_{n-1}|,   theta_n = alpha |r_n| + beta I_n

with ``e = exp(-gamma dt)`` and ``g = (1 - e)/gamma`` computed as
``-expm1(-gamma dt)/gamma`` (``g = dt`` for ``gamma = 0``, the plain integral; no
cancellation for tiny ``gamma``). For a constant ``|r| = c`` from row 0 this gives
``theta_n = alpha c + beta c (1 - exp(-gamma t_n))/gamma`` exactly at
``t_n = n dt`` (up to rounding). The integral at row ``n`` does not yet contain
``|r_n|`` (it enters ``I_{n+1}``); the instantaneous term does.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from fddflight.fdd.iir import lfilter

__all__ = ["Narendra", "NarendraStepper"]


def _check(name: str, value: float, *, positive: bool = False) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if positive and not value > 0.0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    if not positive and value < 0.0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    return value


class Narendra:
    """Narendra residual evaluation filter, paper eq. 8, discretised exactly.

    Parameters
    ----------
    alpha : float
        Weight of the instantaneous value ``|r(t)|`` [-], >= 0.
    beta : float
        Weight of the fading-memory integral [1/s], >= 0.
    gamma : float
        Forgetting factor [1/s], >= 0 (0: plain integral).
    dt : float
        Sample time [s], > 0.

    Raises
    ------
    ValueError
        Naming the parameter, for a negative, non-finite or non-numeric value,
        ``dt <= 0``, or ``alpha == beta == 0`` (theta would be identically zero).

    Notes
    -----
    See the module docstring for the discretisation. As a discrete filter on
    ``|r|``::

        I(z)     = g z^-1 / (1 - e z^-1)
        theta(z) = (alpha + (beta g - alpha e) z^-1) / (1 - e z^-1)

    :meth:`evaluate` computes ``I`` and then ``alpha |r| + beta I`` (the same
    operations as the online stepper); :meth:`theta_coefficients` gives the
    one-pass form used by the criteria.

    Examples
    --------
    Constant ``|r| = 2`` from row 0:

    >>> import numpy as np
    >>> nar = Narendra(alpha=0.5, beta=1.0, gamma=0.0, dt=0.1)
    >>> nar.evaluate(np.full(4, 2.0))
    array([1. , 1.2, 1.4, 1.6])
    """

    __slots__ = ("_alpha", "_beta", "_gamma", "_dt", "_e", "_g")

    def __init__(self, alpha: float, beta: float, gamma: float, dt: float) -> None:
        self._alpha = _check("alpha", alpha)
        self._beta = _check("beta", beta)
        self._gamma = _check("gamma", gamma)
        self._dt = _check("dt", dt, positive=True)
        if self._alpha == 0.0 and self._beta == 0.0:
            raise ValueError("alpha and beta are both zero: theta would be identically 0")
        x = self._gamma * self._dt
        self._e = math.exp(-x)
        self._g = self._dt if x == 0.0 else -math.expm1(-x) / x * self._dt

    @property
    def alpha(self) -> float:
        """Instantaneous weight."""
        return self._alpha

    @property
    def beta(self) -> float:
        """Integral weight [1/s]."""
        return self._beta

    @property
    def gamma(self) -> float:
        """Forgetting factor [1/s]."""
        return self._gamma

    @property
    def dt(self) -> float:
        """Sample time [s]."""
        return self._dt

    @property
    def decay(self) -> float:
        """Per-step decay ``e = exp(-gamma dt)`` of the integral."""
        return self._e

    @property
    def gain(self) -> float:
        """Per-step input weight ``g = (1 - e)/gamma`` (``dt`` for ``gamma = 0``)."""
        return self._g

    def __repr__(self) -> str:
        return (
            f"Narendra(alpha={self._alpha!r}, beta={self._beta!r}, "
            f"gamma={self._gamma!r}, dt={self._dt!r})"
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Narendra):
            return NotImplemented
        return (self._alpha, self._beta, self._gamma, self._dt) == (
            other._alpha,
            other._beta,
            other._gamma,
            other._dt,
        )

    def __hash__(self) -> int:
        return hash((self._alpha, self._beta, self._gamma, self._dt))

    def theta_coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """``(b, a)`` of ``theta = b(z)/a(z) |r|`` for :func:`scipy.signal.lfilter`.

        ``b = [alpha, beta g - alpha e]``, ``a = [1, -e]``, with zero initial state.
        One pass instead of two; equal to :meth:`evaluate` up to rounding.

        Examples
        --------
        >>> from scipy.signal import lfilter
        >>> import numpy as np
        >>> nar = Narendra(0.5, 1.0, 0.0, 0.1)
        >>> b, a = nar.theta_coefficients()
        >>> np.allclose(lfilter(b, a, np.full(4, 2.0)), nar.evaluate(np.full(4, 2.0)))
        True
        """
        b = np.array([self._alpha, self._beta * self._g - self._alpha * self._e])
        a = np.array([1.0, -self._e])
        return b, a

    def integral(self, abs_r: npt.ArrayLike) -> np.ndarray:
        """Fading-memory integral ``I_n`` of ``|r|`` along the last axis (``I_0 = 0``).

        Parameters
        ----------
        abs_r : array_like, shape (..., n)
            ``|r|``, one trace per row along the last axis.

        Returns
        -------
        numpy.ndarray, shape (..., n)
        """
        abs_r = np.asarray(abs_r, dtype=float)
        if abs_r.ndim == 0:
            raise ValueError("abs_r must have at least one axis (time along the last)")
        return lfilter([0.0, self._g], [1.0, -self._e], abs_r, axis=-1)

    def evaluate(self, abs_r: npt.ArrayLike) -> np.ndarray:
        """Evaluation signal ``theta`` of whole traces (offline).

        Parameters
        ----------
        abs_r : array_like, shape (..., n)
            ``|r|`` (the absolute residual), time along the last axis; many traces
            at once as rows of a 2-D array.

        Returns
        -------
        numpy.ndarray, shape (..., n)
            ``theta_n = alpha |r_n| + beta I_n``.

        Examples
        --------
        >>> import numpy as np
        >>> Narendra(1.0, 0.0, 0.0, 0.1).evaluate(np.array([[1.0, 3.0], [2.0, 0.5]]))
        array([[1. , 3. ],
               [2. , 0.5]])
        """
        abs_r = np.asarray(abs_r, dtype=float)
        theta = self.integral(abs_r)
        theta *= self._beta
        theta += self._alpha * abs_r
        return theta

    def stepper(self) -> NarendraStepper:
        """Online, one-row-at-a-time version of :meth:`evaluate`.

        Examples
        --------
        >>> st = Narendra(0.5, 1.0, 0.0, 0.1).stepper()
        >>> st.reset()
        >>> [round(st.step(2.0), 12) for _ in range(3)]
        [1.0, 1.2, 1.4]
        """
        return NarendraStepper(self)


class NarendraStepper:
    """Scalar-state online realisation of :class:`Narendra` (plain Python floats).

    Parameters
    ----------
    narendra : Narendra

    Examples
    --------
    >>> st = NarendraStepper(Narendra(0.0, 1.0, 0.0, 0.5)); st.reset()
    >>> st.step(1.0), st.step(1.0), st.step(1.0)
    (0.0, 0.5, 1.0)
    """

    __slots__ = ("_alpha", "_beta", "_e", "_g", "_i")

    def __init__(self, narendra: Narendra) -> None:
        self._alpha = narendra.alpha
        self._beta = narendra.beta
        self._e = narendra.decay
        self._g = narendra.gain
        self._i = 0.0

    def reset(self) -> None:
        """Start a new trace: ``I_0 = 0``."""
        self._i = 0.0

    def step(self, abs_r: float) -> float:
        """``theta_n`` from ``|r_n|``; advances the integral to ``I_{n+1}``."""
        i = self._i
        theta = self._alpha * abs_r + self._beta * i
        self._i = abs_r * self._g + self._e * i
        return theta
