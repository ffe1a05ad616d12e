"""One encoding for every output file and printed table.

- **JSON** (:func:`json_value`, :func:`dumps`, :func:`json_number`): strict JSON;
  ``+inf``/``-inf`` are the strings ``"inf"``/``"-inf"`` (a missed detection's
  ``C_DT`` stays distinguishable from a value that does not exist), NaN is ``null``;
  numpy scalars and arrays, paths, sets and enums become plain values.
- **CSV cells** (:func:`csv_cell`): ``""`` for None and NaN, ``inf``/``-inf``,
  ``repr`` of a float (every digit: CSV is data), ``true``/``false``.
- **Printed numbers** (:func:`fmt_num`, :func:`fmt_seconds`): ``-`` for None, ``n/a``
  for NaN, ``inf`` for infinity, else ``digits`` significant digits.

pandas reads these CSV files back as numbers (``inf`` is a float, an empty cell NaN).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["csv_cell", "dumps", "fmt_num", "fmt_seconds", "json_number", "json_value"]


def json_value(obj: Any) -> Any:
    """``obj`` with every value JSON can hold as written by :func:`dumps`."""
    if isinstance(obj, bool) or obj is None or isinstance(obj, str | int):
        return obj
    if isinstance(obj, float | np.floating):
        v = float(obj)
        if math.isnan(v):
            return None
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return v
    if isinstance(obj, np.integer | np.bool_):
        return obj.item()
    if isinstance(obj, dict):
        return {str(k): json_value(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple | np.ndarray):
        return [json_value(v) for v in obj]
    if isinstance(obj, set | frozenset):
        return [json_value(v) for v in sorted(obj)]
    if isinstance(obj, Path):
        return str(obj)
    value = getattr(obj, "value", None)  # enums (RunStatus is a str enum)
    if value is not None:
        return json_value(value)
    raise TypeError(f"cannot write a {type(obj).__name__} as JSON")


def dumps(obj: Any) -> str:
    """Indented strict JSON of :func:`json_value` ``(obj)``, with a final newline."""
    return json.dumps(json_value(obj), indent=2, allow_nan=False) + "\n"


def json_number(v: Any) -> float:
    """A number as :func:`json_value` wrote it: ``"inf"`` is infinity, null is NaN."""
    if v is None:
        return math.nan
    if isinstance(v, str):
        return {"inf": math.inf, "-inf": -math.inf}.get(v, math.nan)
    return float(v)


def csv_cell(v: Any) -> Any:
    """A value as a CSV cell (see the module docstring)."""
    if v is None:
        return ""
    if isinstance(v, bool | np.bool_):
        return "true" if v else "false"
    if isinstance(v, float | np.floating):
        v = float(v)
        if math.isnan(v):
            return ""
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, np.integer):
        return int(v)
    return v


def fmt_num(v: Any, digits: int = 4, nan: str = "n/a") -> str:
    """A number for a printed table: ``digits`` significant digits (``nan`` for NaN: a
    table cell of a frame, where NaN is a missing value, passes ``"-"``)."""
    if v is None:
        return "-"
    if isinstance(v, bool | np.bool_):
        return str(bool(v))
    if isinstance(v, int | float | np.number):
        v = float(v)
        if math.isnan(v):
            return nan
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return f"{v:.{digits}g}"
    return str(v)


def fmt_seconds(v: Any, digits: int = 2, missed: str = "inf (missed)") -> str:
    """A time [s] for a printed table (fixed ``digits`` decimals; ``missed`` for inf)."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    if v == math.inf:
        return missed
    return f"{float(v):.{digits}f} s"
