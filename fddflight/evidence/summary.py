"""Per-run summary metrics: the numbers a campaign keeps for each run in ``runs.parquet``.

:func:`summarize` reduces one trace (the plant's columns, with the online detector's
``r_deg``, ``theta``, ``alarm``) to the scalars of :data:`METRICS`. A metric whose
input column is missing, or that does not apply (a detection time of a fault-free run),
is None. Times are seconds from the start of the run unless named ``*_after_*``.

The alarm metrics (``first_alarm_s``, ``false_alarm``, ``detected``,
``detection_time_s``) are the online detector's in flight, for the scenario's fixed
``fdd.threshold``. Under the default ``threshold: null`` (J_th is derived by tuning,
``(1 + eps) J_f``) the flying detector has no threshold, so they are null ("not
known"), never a misleading false: the detection time and alarm of every run under
every eta are in the per-run results tables (``tuning/per_run.parquet``,
``worstcase/per_run.parquet``; :mod:`fddflight.evidence.table`).

The fault's rows are those from :func:`fddflight.scenario.timing.onset_row` on (the
plant's first faulty row), the window ``[t_f, t_f + t_d]`` has
:func:`fddflight.fdd.criteria.window_samples` rows and a detection time is
``(row - onset row) dt``: the evidence layer's rules, so a run's summary agrees with
its share of the criteria.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import pyarrow as pa

from fddflight.fdd.criteria import window_samples
from fddflight.scenario.timing import onset_row

#: name -> (Arrow type, unit, meaning); the order is the column order in runs.parquet
METRICS: dict[str, tuple[pa.DataType, str, str]] = {
    "n_rows": (pa.int64(), "-", "rows in the trace (0 when the run has no trace)"),
    "end_time_s": (pa.float64(), "s", "time of the last row"),
    "max_theta": (pa.float64(), "deg", "max of theta over the whole run"),
    "max_theta_before_fault": (
        pa.float64(),
        "deg",
        "max of theta before t_f (the whole run when fault-free): the false-alarm side, J_f",
    ),
    "max_theta_fault_window": (
        pa.float64(),
        "deg",
        "max of theta over [t_f, t_f + t_d] (fault runs): the detectability side, J_d",
    ),
    "max_abs_r_deg": (pa.float64(), "deg", "max |r|"),
    "first_alarm_s": (pa.float64(), "s", "first row with alarm (theta >= J_th), any time"),
    "false_alarm": (pa.bool_(), "-", "an alarm before t_f (or at all when fault-free)"),
    "detected": (pa.bool_(), "-", "an alarm at or after t_f (fault runs)"),
    "detection_time_s": (
        pa.float64(),
        "s",
        "first alarm time at or after t_f minus t_f (null: missed or fault-free)",
    ),
    "altitude_loss_ft": (
        pa.float64(),
        "ft",
        "altitude at t_f (row 0 when fault-free) minus the lowest altitude after it, >= 0",
    ),
    "max_altitude_dev_ft": (pa.float64(), "ft", "max |altitude - altitude at row 0|"),
    "min_nz_g": (pa.float64(), "g", "lowest normal load factor"),
    "max_nz_g": (pa.float64(), "g", "highest normal load factor"),
    "max_abs_bank_deg": (pa.float64(), "deg", "max |bank|"),
    "max_abs_alpha_deg": (pa.float64(), "deg", "max |angle of attack|"),
    "max_abs_beta_deg": (pa.float64(), "deg", "max |sideslip|"),
    "max_abs_q_dps": (pa.float64(), "deg/s", "max |pitch rate|"),
    "min_cas_kt": (pa.float64(), "kt", "lowest calibrated airspeed"),
    "max_cas_kt": (pa.float64(), "kt", "highest calibrated airspeed"),
    "max_abs_u_minus_x_deg": (pa.float64(), "deg", "max |command - rod position|"),
    "pos_limited_s": (pa.float64(), "s", "time the rod spent at a position limit"),
    "rate_limited_s": (pa.float64(), "s", "time the rod spent rate limited"),
}

#: Arrow types of the metric columns, for ``fddflight.store.consolidate(types=...)``
METRIC_TYPES: dict[str, pa.DataType] = {k: v[0] for k, v in METRICS.items()}


def _f(x: Any) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _max(a: np.ndarray | None) -> float | None:
    if a is None or a.size == 0:
        return None
    return _f(np.nanmax(a)) if np.isfinite(a).any() else None


def _min(a: np.ndarray | None) -> float | None:
    if a is None or a.size == 0:
        return None
    return _f(np.nanmin(a)) if np.isfinite(a).any() else None


def _abs_max(a: np.ndarray | None) -> float | None:
    return None if a is None else _max(np.abs(a))


def summarize(
    columns: Mapping[str, Any],
    *,
    dt_s: float,
    fault_onset_s: float | None = None,
    t_d_s: float | None = None,
    threshold: float | None = None,
) -> dict[str, Any]:
    """The :data:`METRICS` of one trace.

    Parameters
    ----------
    columns : mapping of str to array
        The trace (at least ``t_s``; every other column optional).
    dt_s : float
        The simulation step (for the time spent limited).
    fault_onset_s : float, optional
        The fault onset t_f; None for a fault-free run.
    t_d_s : float, optional
        The detectability window t_d (``requirements.t_d_s``); without it
        ``max_theta_fault_window`` is None.
    threshold : float, optional
        The flying detector's ``J_th``; infinite (no fixed threshold) leaves the alarm
        metrics None.
    """
    out: dict[str, Any] = dict.fromkeys(METRICS)

    def col(name: str) -> np.ndarray | None:
        v = columns.get(name)
        return None if v is None else np.asarray(v)

    t = col("t_s")
    n = 0 if t is None else len(t)
    out["n_rows"] = n
    if n == 0:
        return out
    out["end_time_s"] = _f(t[-1])
    faulty = fault_onset_s is not None
    # rows, not float times: the first faulty row is the plant's (scenario.timing)
    on = onset_row(fault_onset_s, dt_s) if faulty else n
    rows = np.arange(n)
    before = rows < on
    after = ~before

    theta = col("theta")
    if theta is not None:
        out["max_theta"] = _max(theta)
        out["max_theta_before_fault"] = _max(theta[before])
        if faulty and t_d_s is not None:
            window = after & (rows < on + window_samples(t_d_s, dt_s))
            out["max_theta_fault_window"] = _max(theta[window])
    r = col("r_deg")
    out["max_abs_r_deg"] = _abs_max(r)
    alarm = col("alarm")
    if threshold is not None and not math.isfinite(threshold):
        alarm = None  # no threshold in flight: no alarm verdict (see the module docstring)
    if alarm is not None:
        alarm = alarm.astype(bool)
        hits = np.flatnonzero(alarm)
        out["first_alarm_s"] = _f(t[hits[0]]) if hits.size else None
        out["false_alarm"] = bool(alarm[before].any())
        if faulty:
            later = np.flatnonzero(alarm & after)
            out["detected"] = bool(later.size)
            out["detection_time_s"] = _f((later[0] - on) * dt_s) if later.size else None

    alt = col("altitude_ft")
    if alt is not None:
        ref = on if faulty and on < n else 0
        low = _min(alt[ref:])
        if low is not None and math.isfinite(alt[ref]):
            out["altitude_loss_ft"] = max(0.0, float(alt[ref]) - low)
        out["max_altitude_dev_ft"] = _abs_max(alt - alt[0])
    nz = col("nz_g")
    out["min_nz_g"], out["max_nz_g"] = _min(nz), _max(nz)
    out["max_abs_bank_deg"] = _abs_max(col("bank_deg"))
    out["max_abs_alpha_deg"] = _abs_max(col("alpha_deg"))
    out["max_abs_beta_deg"] = _abs_max(col("beta_deg"))
    out["max_abs_q_dps"] = _abs_max(col("q_dps"))
    cas = col("cas_kt")
    out["min_cas_kt"], out["max_cas_kt"] = _min(cas), _max(cas)
    u, x = col("u_deg"), col("x_deg")
    if u is not None and x is not None:
        out["max_abs_u_minus_x_deg"] = _abs_max(u - x)
    for flag in ("pos_limited", "rate_limited"):
        v = col(flag)
        if v is not None:
            out[f"{flag}_s"] = float(np.count_nonzero(v)) * dt_s
    return out
