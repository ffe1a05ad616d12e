"""``C_LF`` (paper eq. 14-16): the least detectable fault amplitude, by bisection.

The callback runs new simulations (the tuning's :mod:`fddflight.tune.clf` flies them);
this module only brackets and bisects, so it is tested against analytic callbacks.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

__all__ = ["LeastDetectableFault", "least_detectable_fault"]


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
