"""Decision making: threshold test of the evaluation signal (paper eq. 9).

``iota_n = 1`` (fault) when ``theta_n >= J_th``, else 0. Detection times count from
the fault onset row to the first alarm at or after it.

Ragged traces
-------------
Functions working on many traces take a 2-D ``theta`` of shape ``(m, n)`` padded
to a common length, and optionally ``lengths`` (the valid number of rows of each
trace, e.g. for runs that diverged early). Entries at or beyond a trace's length
are ignored whatever they hold. NaN padding works too without ``lengths``: a NaN
never raises an alarm (``NaN >= J_th`` is false).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

__all__ = ["alarm", "first_alarm_index", "detection_times"]


def _threshold(threshold: float) -> float:
    try:
        threshold = float(threshold)
    except (TypeError, ValueError):
        raise ValueError(f"threshold must be a real number, got {threshold!r}") from None
    if math.isnan(threshold):
        raise ValueError("threshold must not be NaN")
    return threshold


def alarm(theta: npt.ArrayLike, threshold: float) -> np.ndarray:
    """Decision signal ``iota = theta >= threshold`` (eq. 9).

    Parameters
    ----------
    theta : array_like
        Evaluation signal.
    threshold : float
        ``J_th``.

    Returns
    -------
    numpy.ndarray of bool

    Examples
    --------
    >>> alarm([0.5, 1.0, 1.5], 1.0)
    array([False,  True,  True])
    """
    return np.asarray(theta, dtype=float) >= _threshold(threshold)


def _as_rows(
    theta: npt.ArrayLike, onset_index: npt.ArrayLike, lengths: npt.ArrayLike | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    theta = np.asarray(theta, dtype=float)
    scalar = theta.ndim == 1
    if theta.ndim not in (1, 2):
        raise ValueError(f"theta must have shape (n,) or (m, n), got {theta.shape}")
    theta2 = theta.reshape(1, -1) if scalar else theta
    m, n = theta2.shape
    onset = np.broadcast_to(np.asarray(onset_index), (m,))
    if not np.issubdtype(onset.dtype, np.integer):
        raise ValueError("onset_index must be integer row indices")
    if np.any(onset < 0):
        raise ValueError("onset_index must be >= 0")
    if lengths is None:
        length = np.full(m, n, dtype=np.int64)
    else:
        length = np.broadcast_to(np.asarray(lengths), (m,))
        if not np.issubdtype(length.dtype, np.integer):
            raise ValueError("lengths must be integers")
        if np.any(length < 0) or np.any(length > n):
            raise ValueError(f"lengths must be in [0, {n}]")
    return theta2, onset.astype(np.int64), length.astype(np.int64), scalar


def first_alarm_index(
    theta: npt.ArrayLike,
    onset_index: npt.ArrayLike,
    threshold: float,
    lengths: npt.ArrayLike | None = None,
) -> np.ndarray | int:
    """Index of the first row ``n >= onset`` with ``theta_n >= threshold``.

    Parameters
    ----------
    theta : array_like, shape (n,) or (m, n)
        Evaluation signal, one trace per row.
    onset_index : int or array_like of int, shape (m,)
        Fault onset row of each trace (broadcast).
    threshold : float
        ``J_th``.
    lengths : int or array_like of int, shape (m,), optional
        Valid rows of each trace; later entries are ignored. Default: all.

    Returns
    -------
    int or numpy.ndarray of int
        The row index, or -1 where no alarm occurs in ``[onset, length)``; a
        Python int for a 1-D ``theta``.

    Examples
    --------
    >>> first_alarm_index([[3.0, 0.0, 2.0, 5.0], [0.0, 0.0, 0.0, 9.0]], [1, 0], 2.0, [4, 3])
    array([ 2, -1])
    """
    thr = _threshold(threshold)
    theta2, onset, length, scalar = _as_rows(theta, onset_index, lengths)
    idx = first_crossing(theta2, thr, window_mask(theta2.shape, onset, length))
    return int(idx[0]) if scalar else idx


def detection_times(
    theta: npt.ArrayLike,
    onset_index: npt.ArrayLike,
    threshold: float,
    dt: float,
    lengths: npt.ArrayLike | None = None,
) -> np.ndarray | float:
    """Time from fault onset to the first alarm, ``np.inf`` when missed.

    The detection time of a trace is ``(n - onset) dt`` for the first row
    ``n >= onset`` (and ``n < length``) with ``theta_n >= threshold``; 0 when the
    alarm is already on at the onset row.

    Parameters
    ----------
    theta : array_like, shape (n,) or (m, n)
        Evaluation signal, one trace per row (see the module notes on padding).
    onset_index : int or array_like of int, shape (m,)
        Fault onset row ``k`` (``t_f = k dt``) of each trace.
    threshold : float
        ``J_th``.
    dt : float
        Sample time [s].
    lengths : int or array_like of int, shape (m,), optional
        Valid rows of each trace. Default: all ``n``.

    Returns
    -------
    float or numpy.ndarray of float, shape (m,)
        Detection times [s]; ``np.inf`` for a missed detection.

    Examples
    --------
    >>> import numpy as np
    >>> theta = np.array([[0.0, 0.0, 0.5, 1.0, 2.0], [0.0, 0.1, 0.2, 0.3, 0.4]])
    >>> detection_times(theta, onset_index=1, threshold=1.0, dt=0.5)
    array([ 1., inf])
    """
    dt = float(dt)
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt must be a finite positive number, got {dt!r}")
    thr = _threshold(threshold)
    theta2, onset, length, scalar = _as_rows(theta, onset_index, lengths)
    idx = first_crossing(theta2, thr, window_mask(theta2.shape, onset, length))
    times = np.where(idx >= 0, (idx - onset) * dt, np.inf)
    return float(times[0]) if scalar else times


def window_mask(shape: tuple[int, int], start: np.ndarray, stop: np.ndarray) -> np.ndarray:
    """Boolean mask of ``start[i] <= col < stop[i]`` per row."""
    col = np.arange(shape[1])
    return (col >= start[:, None]) & (col < stop[:, None])


def first_crossing(theta: np.ndarray, threshold: float, valid: np.ndarray) -> np.ndarray:
    """First column with ``theta >= threshold`` inside ``valid`` per row, -1 if none."""
    hit = np.greater_equal(theta, threshold)
    hit &= valid
    idx = hit.argmax(axis=1)
    found = hit[np.arange(hit.shape[0]), idx]
    return np.where(found, idx, -1)
