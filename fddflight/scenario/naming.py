"""The one name of a run, as a person reads it: what was flown, not a hash.

:func:`run_name` turns a run's info (a row of :class:`~fddflight.evidence.Traces`
``info``, of a per-run results table, a run record or a worst-case point) into

    jam_turn_left, calm, 20500 ft 290 kt 42 t 20 %MAC          (a fault run)
    turn_left_30, light_turbulence, 15000 ft 260 kt 82 t 25 %MAC   (fault-free)

the fault (or, fault-free, the maneuver), the disturbance and the flight condition;
a fault amplitude when it has one (``bias_turn_left 0.05``). Every table, failure
message, JUnit test case, plot legend and log line that names a run uses it; the
run id stays beside it only where a file has to be found (:func:`run_label`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

__all__ = ["condition_text", "run_label", "run_name"]


def _num(row: Mapping[str, Any], key: str) -> float | None:
    v = row.get(key)
    try:
        x = float(v)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _g(x: float, digits: int) -> str:
    """``x`` with up to ``digits`` significant digits, no exponent for flight values."""
    text = f"{x:.{digits}g}"
    if "e" in text:
        text = f"{x:.0f}"
    return text


def condition_text(row: Mapping[str, Any]) -> str:
    """``20500 ft 290 kt 42 t 20 %MAC`` (the axes the row has; grid corners print as
    whole numbers, search points with 4 significant digits, altitude to the foot)."""
    parts = []
    for key, unit, digits in (
        ("altitude_ft", "ft", 0),
        ("cas_kt", "kt", 4),
        ("mass_t", "t", 4),
        ("cg_mac", "%MAC", 3),
    ):
        x = _num(row, key)
        if x is None:
            continue
        parts.append(f"{x:.0f} {unit}" if digits == 0 else f"{_g(x, digits)} {unit}")
    return " ".join(parts)


def _text(row: Mapping[str, Any], key: str) -> str | None:
    v = row.get(key)
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return None
    s = str(v)
    return s or None


def run_name(row: Mapping[str, Any]) -> str:
    """The name of a run by what it is (see the module docstring).

    Examples
    --------
    >>> run_name({"fault_id": "jam_turn_left", "disturbance_id": "calm",
    ...           "altitude_ft": 20500.0, "cas_kt": 290.0, "mass_t": 42.0, "cg_mac": 20.0})
    'jam_turn_left, calm, 20500 ft 290 kt 42 t 20 %MAC'
    >>> run_name({"maneuver_id": "level", "disturbance_id": "calm", "fault_id": None,
    ...           "altitude_ft": 17321.4, "cas_kt": 271.26, "mass_t": 55.55, "cg_mac": 23.41})
    'level, calm, 17321 ft 271.3 kt 55.55 t 23.4 %MAC'
    """
    what = _text(row, "fault_id") or _text(row, "maneuver_id") or "run"
    amp = _num(row, "fault_amplitude")
    if _text(row, "fault_id") and amp is not None:
        what += f" {_g(amp, 3)}"
    parts = [what]
    dist = _text(row, "disturbance_id")
    if dist:
        parts.append(dist)
    cond = condition_text(row)
    if cond:
        parts.append(cond)
    if len(parts) == 1:
        rid = _text(row, "run_id")
        return rid or what
    return ", ".join(parts)


def run_label(row: Mapping[str, Any]) -> str:
    """:func:`run_name` with the run id after it, for text that must also let one find
    the run's files: ``jam_turn_left, calm, 20500 ft ... [f-jam_turn_left-calm-079c...]``."""
    name = run_name(row)
    rid = _text(row, "run_id")
    return name if not rid or rid == name else f"{name} [{rid}]"
