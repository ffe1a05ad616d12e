"""The timing convention of a scenario, shared by the plant and the FDD side.

A fault with onset ``t_f`` acts from row :func:`onset_row` ``(t_f, dt)`` on: the plant
applies it to the command of that row, and every reader of a stored trace (the evidence
layer, the per-run summary of ``runs.parquet``, the report) counts that row as the
first faulty one. Rows are compared by index, never by their stored float times ``t_s``
(``n * dt`` rounds either side of ``k/120``).

Imports nothing of the package (plain math), so every layer can use it.
"""

from __future__ import annotations

import math

__all__ = ["NEVER_ROW", "ONSET_TOL_S", "onset_row"]

#: onsets closer than this to a row's time count as at that row [s]
ONSET_TOL_S = 1e-9
#: the row index :func:`onset_row` gives an infinite onset (no fault): no run reaches it
NEVER_ROW = 1 << 62


def onset_row(onset_s: float, dt: float) -> int:
    """The first row ``n`` at which a fault with onset ``onset_s`` acts: the first with
    ``n * dt >= onset_s - 1e-9``, the float product rounded as the plant's loop rounds
    it; 0 for an onset of ``-inf``, :data:`NEVER_ROW` for ``inf`` or NaN (no row's time
    compares as reaching it). ``dt`` must be > 0.

    The actuator, the evidence layer, the run summary and the report all take the
    onset row from here, so a trace's faulty rows are the same to each of them.

    Examples
    --------
    >>> onset_row(10.0, 1 / 120), onset_row(0.0, 0.1), onset_row(0.25, 0.1)
    (1200, 0, 3)
    """
    onset, dt = float(onset_s) - ONSET_TOL_S, float(dt)
    if not dt > 0.0:
        raise ValueError(f"onset_row: dt must be > 0, got {dt!r}")
    if onset == -math.inf:
        return 0
    if not math.isfinite(onset):
        return NEVER_ROW
    n = max(0, math.ceil(onset / dt))
    while n > 0 and (n - 1) * dt >= onset:
        n -= 1
    while n * dt < onset:
        n += 1
    return n
