"""Online fault detector: residual, evaluation and decision in one monitor.

:class:`OnlineDetector` implements the monitor protocol of
``docs/architecture.md`` that the plant calls every simulation step::

    monitor.reset(y0, u0)             # once, at row 0, before the first step
    monitor.step(y_n, u_n) -> (r_n, theta_n, alarm_n)   # every row n = 0, 1, ...

``step`` is called for row 0 as well (with ``y_0, u_0``), so the returned columns
have the length of the trace. It runs inside the simulation loop, so for a
first-order residual (the usual case) it is a handful of float multiply-adds on
plain Python floats with the state in ``__slots__``; pass Python floats (numpy
scalars work but are slower). :meth:`OnlineDetector.offline` computes the same
arrays from whole traces with the same arithmetic.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from fddflight.fdd.evaluation import Narendra
from fddflight.fdd.residual import LinearResidual, ResidualStepper

__all__ = ["OnlineDetector"]


class OnlineDetector:
    """Residual generator + Narendra evaluation + threshold, stepped row by row.

    Parameters
    ----------
    residual : LinearResidual
        Residual generator (any order; order 1 takes the fast path).
    narendra : Narendra
        Evaluation filter (its ``dt`` should equal ``residual.dt``).
    threshold : float
        ``J_th``; the alarm is ``theta >= threshold`` (eq. 9).

    Attributes
    ----------
    step : callable ``(y, u) -> (r, theta, alarm)``
        One row: residual ``r_n``, evaluation ``theta_n`` and ``theta_n >= J_th``
        from ``y_n`` and ``u_n`` (``u_n`` enters the residual from the next row on).
        A closure, not a method, for speed in the simulation loop.

    Raises
    ------
    ValueError
        For a NaN threshold or mismatched sample times.

    Examples
    --------
    >>> res = LinearResidual.actuator_first_order(a=10.0, k0=15.7, dt=1 / 120)
    >>> det = OnlineDetector(res, Narendra(1.0, 0.0, 0.0, 1 / 120), threshold=0.5)
    >>> det.reset(2.0, 2.0)
    >>> r, theta, alarm = det.step(2.0, 2.0)     # trimmed: r is rounding-level
    >>> abs(r) < 1e-12, alarm
    (True, False)
    """

    __slots__ = (
        "_residual",
        "_narendra",
        "_threshold",
        "_by0",
        "_by1",
        "_bu1",
        "_na1",
        "_alpha",
        "_beta",
        "_e",
        "_g",
        "_general",
        "step",
        "_load",
        "_state",
    )

    def __init__(self, residual: LinearResidual, narendra: Narendra, threshold: float) -> None:
        if not isinstance(residual, LinearResidual):
            raise TypeError(f"residual must be a LinearResidual, got {type(residual).__name__}")
        if not isinstance(narendra, Narendra):
            raise TypeError(f"narendra must be a Narendra, got {type(narendra).__name__}")
        threshold = float(threshold)
        if math.isnan(threshold):
            raise ValueError("threshold must not be NaN")
        if not math.isclose(residual.dt, narendra.dt, rel_tol=1e-12):
            raise ValueError(
                f"residual.dt = {residual.dt!r} differs from narendra.dt = {narendra.dt!r}"
            )
        self._residual = residual
        self._narendra = narendra
        self._threshold = threshold
        by, bu, a = residual.common
        self._by0 = float(by[0])
        self._by1 = float(by[1])
        self._bu1 = float(bu[1])
        self._na1 = -float(a[1])
        self._alpha = narendra.alpha
        self._beta = narendra.beta
        self._e = narendra.decay
        self._g = narendra.gain
        self._general: ResidualStepper | None = residual.stepper() if residual.order > 1 else None
        self.step, self._load, self._state = self._build_step()
        self.reset(0.0, 0.0)

    def _build_step(self):
        """The per-row step as a closure over float constants and nonlocal state.

        It runs every simulation step inside the plant's loop, where attribute loads
        and stores on ``self`` would cost about as much as the arithmetic.
        """
        by0, by1, bu1, na1 = self._by0, self._by1, self._bu1, self._na1
        alpha, beta, e, g, threshold = self._alpha, self._beta, self._e, self._g, self._threshold
        general = self._general
        yp = up = rp = i = 0.0

        def load(y0: float, u0: float, r0: float, i0: float = 0.0) -> None:
            nonlocal yp, up, rp, i
            yp, up, rp, i = y0, u0, r0, i0

        def state() -> tuple[float, float, float, float]:
            return yp, up, rp, i

        def step(y: float, u: float) -> tuple[float, float, bool]:
            """One row: residual, evaluation and alarm from ``y_n`` and ``u_n``.

            ``u_n`` only enters the residual from the next row on (strictly causal
            ``u`` path). Returns ``(r_n, theta_n, theta_n >= J_th)``.
            """
            nonlocal yp, up, rp, i
            if general is not None:
                r = general.step(y, u)
            else:
                r = by0 * y + by1 * yp + bu1 * up + na1 * rp
                yp = y
                up = u
                rp = r
            ar = r if r >= 0.0 else -r
            theta = alpha * ar + beta * i
            i = ar * g + e * i
            return r, theta, theta >= threshold

        return step, load, state

    def folded(self) -> dict[str, float] | None:
        """The first-order step's constants, for a compiled loop that does ``step``'s
        very arithmetic inline (:mod:`fddflight.plant._cloop`, tested bit for bit
        against this class); None for a higher order (call :attr:`step` then).

        With :meth:`state` and :meth:`set_state` (``(y, u, r)`` of the last row and the
        evaluation integral) the caller takes the state over after :meth:`reset` and
        hands it back at its end.
        """
        if self._general is not None:
            return None
        names = ("by0", "by1", "bu1", "na1", "alpha", "beta", "e", "g", "threshold")
        return {n: getattr(self, f"_{n}") for n in names}

    def state(self) -> tuple[float, float, float, float]:
        """``(y_n, u_n, r_n, I_{n+1})``: what the next :attr:`step` starts from."""
        return self._state()

    def set_state(self, state: tuple[float, float, float, float]) -> None:
        """Continue from ``state`` (as :meth:`state` gives it; first order only)."""
        if self._general is not None:
            raise ValueError("set_state is for a first-order residual")
        self._load(*(float(v) for v in state))

    @property
    def residual(self) -> LinearResidual:
        """The residual generator."""
        return self._residual

    @property
    def narendra(self) -> Narendra:
        """The evaluation filter."""
        return self._narendra

    @property
    def threshold(self) -> float:
        """``J_th``."""
        return self._threshold

    def reset(self, y0: float, u0: float) -> None:
        """Start a trace in the steady state of the trim ``y0``, ``u0`` (row 0).

        The residual filter is put at rest as if ``y0``, ``u0`` had been applied
        forever before row 0, and the evaluation integral to ``I_0 = 0``. Call
        :meth:`step` next for row 0 itself.
        """
        y0, u0 = float(y0), float(u0)
        self._load(y0, u0, float(self._residual.steady_state(y0, u0)))
        if self._general is not None:
            self._general.reset(y0, u0)

    def offline(
        self, y: npt.ArrayLike, u: npt.ArrayLike
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The same ``(r, theta, alarm)`` as stepping through whole traces.

        Parameters
        ----------
        y, u : array_like, shape (..., n)
            Measurement and command, time along the last axis.

        Returns
        -------
        r, theta : numpy.ndarray, shape (..., n)
        alarm : numpy.ndarray of bool, shape (..., n)

        Examples
        --------
        >>> import numpy as np
        >>> res = LinearResidual.actuator_first_order(a=10.0, k0=15.7, dt=0.01)
        >>> det = OnlineDetector(res, Narendra(1.0, 0.0, 0.0, 0.01), threshold=0.5)
        >>> y = np.array([1.0, 1.0, 1.0, 2.0])   # trimmed at 1 deg, then y jumps
        >>> r, theta, alarm = det.offline(y, np.ones(4))
        >>> alarm
        array([False, False, False,  True])
        """
        r = self._residual.filter(y, u)
        theta = self._narendra.evaluate(np.abs(r))
        return r, theta, theta >= self._threshold
