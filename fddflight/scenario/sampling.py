"""Sampling plans as plain functions on value ranges: rows of axis values.

Each function takes the ``(lo, hi)`` range of every axis and returns a list of rows
(tuples of floats, one value per axis); :func:`fddflight.scenario.models.sample_points`
turns them into envelope points. Nothing here knows the scenario models (no import
circle). numpy is imported only where a plan needs it (``scenario check`` of a corners
plan stays light).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

__all__ = ["corners", "factorial", "latin_hypercube", "unique_rows"]

Row = tuple[float, ...]


def corners(ranges: Sequence[tuple[float, float]]) -> list[Row]:
    """The 2^d corners, ``itertools.product`` order (first axis slowest, lo before hi)."""
    return [tuple(float(v) for v in row) for row in itertools.product(*ranges)]


def factorial(ranges: Sequence[tuple[float, float]], levels: Sequence[int]) -> list[Row]:
    """``levels[i]`` evenly spaced values on axis i (ends included), product order."""
    import numpy as np

    axes = [np.linspace(lo, hi, n).tolist() for (lo, hi), n in zip(ranges, levels, strict=True)]
    return [tuple(float(v) for v in row) for row in itertools.product(*axes)]


def latin_hypercube(ranges: Sequence[tuple[float, float]], n: int, seed: int) -> list[Row]:
    """``n`` rows, one per stratum ``[k/n, (k+1)/n)`` of every axis, strata shuffled per
    axis, from ``numpy.random.default_rng(seed)``."""
    import numpy as np

    rng = np.random.default_rng(seed)
    d = len(ranges)
    u = (rng.permuted(np.tile(np.arange(n), (d, 1)), axis=1).T + rng.random((n, d))) / n
    lo = np.array([r[0] for r in ranges])
    hi = np.array([r[1] for r in ranges])
    x = lo + u * (hi - lo)
    return [tuple(float(v) for v in row) for row in x]


def unique_rows(rows: Sequence[Row]) -> list[Row]:
    """``rows`` without repeats (an axis with ``lo == hi``), first occurrence kept."""
    return list(dict.fromkeys(tuple(float(v) for v in r) for r in rows))
