"""``lfilter``: :func:`scipy.signal.lfilter` to the bit, with a compiled first-order path.

Every filter the FDD system runs is first order: the Narendra evaluation
(``b = [alpha, beta g - alpha e], a = [1, -e]``) and the residual's pole. The tuning
and the searches run it over millions of samples per ``eta``, where scipy's general
loop costs about 6 ns a sample. :mod:`fddflight.fdd._iir` runs the same recursion in
C, four rows at once so that their independent chains overlap: 0.6-0.8 ns a
sample, 7 to 10 times faster (``benchmarks/bench_fdd_criteria.py``).

It is scipy's arithmetic, not an approximation: its direct form II transposed, in its
order, with its normalisation by ``a[0]``, compiled without fused multiply-adds.
Anything else (higher orders, other dtypes or axes, a build without a C compiler, a
stale build) goes to scipy itself. ``tests/test_fdd_iir.py`` compares the bits.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from fddflight.compiled import built_from_source

__all__ = ["compiled_filter", "lfilter"]


@cache
def compiled_filter() -> Any:
    """``_iir.first_order_rows``, or None where it is not built or was built from another
    ``_iir.pyx`` than the one beside it (a stale build: warned once; rebuild with
    ``pip install -e .``)."""
    try:
        from fddflight.fdd import _iir
    except ModuleNotFoundError:  # a build without a C compiler: scipy runs
        return None
    if not built_from_source(_iir, Path(__file__).with_name("_iir.pyx"), "scipy's lfilter"):
        return None
    return _iir.first_order_rows


def _first_order(b: np.ndarray, a: np.ndarray) -> tuple[float, float, float] | None:
    """``(b0, b1, a1)`` normalised as scipy normalises them, or None if not first order
    (a one-coefficient ``a`` is scipy's FIR path, whose arithmetic differs)."""
    if a.ndim != 1 or b.ndim != 1 or a.size != 2 or b.size not in (1, 2):
        return None
    if a[0] == 0.0:
        return None  # scipy's own error
    bb, aa = np.zeros(2), np.zeros(2)
    bb[: b.size], aa[: a.size] = b, a
    if aa[0] != 1.0:
        bb, aa = bb / aa[0], aa / aa[0]
    return float(bb[0]), float(bb[1]), float(aa[1])


def _real_double(v: np.ndarray) -> bool:
    """Integers or floats no wider than float64 (scipy keeps a longdouble, a complex)."""
    return v.dtype.kind in "iu" or (v.dtype.kind == "f" and v.dtype.itemsize <= 8)


def _is_state_of(zi: Any, x_shape: tuple[int, ...]) -> bool:
    """``zi`` is one real delay per row, shaped as scipy wants it: ``x.shape[:-1] + (1,)``
    (other shapes go to scipy, which broadcasts or refuses them)."""
    return np.shape(zi) == (*x_shape[:-1], 1) and _real_double(np.asarray(zi))


def lfilter(b: Any, a: Any, x: Any, axis: int = -1, zi: Any = None) -> Any:
    """:func:`scipy.signal.lfilter`, the same bits; first-order filters of float64 rows
    along the last axis run compiled.

    Parameters and returns as scipy's: ``y``, or ``(y, zf)`` when ``zi`` is given.

    Examples
    --------
    The Narendra filter of a constant ``|r| = 2`` (``theta = b(z)/a(z) |r|``):

    >>> import numpy as np
    >>> from scipy import signal
    >>> b, a, x = [0.0, 0.5], [1.0, -0.5], np.full(4, 2.0)
    >>> lfilter(b, a, x).tolist()
    [0.0, 1.0, 1.5, 1.75]
    >>> bool(np.array_equal(lfilter(b, a, x), signal.lfilter(b, a, x)))
    True
    """
    kernel = compiled_filter()
    x_arr = x if isinstance(x, np.ndarray) else np.asarray(x)
    coef = None
    if (
        kernel is not None
        and x_arr.dtype == np.float64
        and x_arr.ndim in (1, 2)
        and axis in (-1, x_arr.ndim - 1)
        and (zi is None or _is_state_of(zi, x_arr.shape))
    ):
        b_arr, a_arr = np.asarray(b), np.asarray(a)
        if _real_double(b_arr) and _real_double(a_arr):
            coef = _first_order(b_arr.astype(float), a_arr.astype(float))
    if coef is None:
        # imported here: scipy.signal takes about a second to import, and every
        # process of a campaign imports this module (the workers, the stop rule)
        from scipy import signal

        return signal.lfilter(b, a, x, axis=axis, zi=zi)
    n_rows = x_arr.shape[0] if x_arr.ndim == 2 else 1
    rows = x_arr.reshape(n_rows, x_arr.shape[-1])  # a view, any strides
    z0 = np.zeros(n_rows) if zi is None else np.array(zi, dtype=float).reshape(n_rows)
    y, zf = np.empty(rows.shape), np.empty(n_rows)
    kernel(rows, *coef, z0, y, zf)
    y = y.reshape(x_arr.shape)
    return y if zi is None else (y, zf.reshape(np.shape(zi)))
