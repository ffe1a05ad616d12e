"""The per-run results table: every run under every eta, one row per (eta, run).

Written by the tuning stage (``tuning/per_run.parquet`` and ``.csv``: the grid runs under
the nominal and every tuned eta) and the worst-case stage (``worstcase/per_run.parquet``
and ``.csv``: the grid and every search point under every eta); the criteria of
Table 1 and Table 2 are extremes of its columns (:func:`criteria_from_table` reads them
back), and the report, the maps and ``fddflight check`` read it.

Columns (:data:`RESULT_COLUMNS`): the eta (``eta`` label, ``alpha, beta, gamma, a``,
``J_th``), what the run is (``run_id``, ``run``: its name by what it is,
:func:`fddflight.scenario.naming.run_name`, the flight condition, ``mach`` at row 0,
``maneuver_id``, ``disturbance_id``, ``fault_id``, ``fault_kind``, ``onset_s``,
``is_fault``, ``source``) and its metrics (``max_theta``, ``max_theta_pre``,
``window_max``, ``detection_time_s``: ``inf`` when missed, ``alarm``: the run's verdict
with ``J_th``, a false alarm when fault-free and a detection when faulty).
"""

from __future__ import annotations

import io
import math
import os
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from fddflight.evidence.encoding import csv_cell
from fddflight.evidence.etas import LabelledEta
from fddflight.evidence.metrics import RunMetrics
from fddflight.fdd.criteria import robustness
from fddflight.scenario.naming import run_name

if TYPE_CHECKING:
    from fddflight.store import Location

__all__ = [
    "RESULT_COLUMNS",
    "criteria_from_table",
    "read_results_table",
    "results_rows",
    "write_results_table",
]

#: columns of the per-run results table, in order
RESULT_COLUMNS = (
    "eta",
    "alpha",
    "beta",
    "gamma",
    "a",
    "J_th",
    "run_id",
    "run",
    "source",
    "altitude_ft",
    "cas_kt",
    "mass_t",
    "cg_mac",
    "mach",
    "maneuver_id",
    "disturbance_id",
    "fault_id",
    "fault_kind",
    "onset_s",
    "is_fault",
    "max_theta",
    "max_theta_pre",
    "window_max",
    "detection_time_s",
    "alarm",
)
_FLOATS = (
    "alpha",
    "beta",
    "gamma",
    "a",
    "J_th",
    "altitude_ft",
    "cas_kt",
    "mass_t",
    "cg_mac",
    "mach",
    "onset_s",
    "max_theta",
    "max_theta_pre",
    "window_max",
    "detection_time_s",
)


def results_rows(
    info: pd.DataFrame, etas: Sequence[LabelledEta], metrics: Mapping[str, RunMetrics], source: str
) -> pd.DataFrame:
    """The table's rows for runs ``info`` (a :class:`~fddflight.evidence.Traces` info,
    trace-set order) under each eta of ``etas`` (``metrics[label]`` in the same order)."""
    parts = []
    names = [run_name(r) for r in info.to_dict("records")]
    for spec in etas:
        m = metrics[spec.label]
        if m.max_theta.size != len(info):
            raise ValueError(f"{spec.label}: {m.max_theta.size} metrics for {len(info)} runs")
        df = pd.DataFrame(
            {
                "eta": spec.label,
                "alpha": spec.alpha,
                "beta": spec.beta,
                "gamma": spec.gamma,
                "a": math.nan if spec.a is None else spec.a,
                "J_th": m.threshold,
                "run_id": info["run_id"].astype(str).to_numpy(),
                "run": names,
                "source": source,
            }
        )
        for c in ("altitude_ft", "cas_kt", "mass_t", "cg_mac", "mach"):
            df[c] = pd.to_numeric(info[c], errors="coerce").to_numpy() if c in info else math.nan
        for c in ("maneuver_id", "disturbance_id", "fault_id", "fault_kind"):
            df[c] = info[c].to_numpy() if c in info else None
        df["onset_s"] = info["onset_s"].to_numpy(dtype=float)
        df["is_fault"] = m.is_fault
        df["max_theta"] = m.max_theta
        df["max_theta_pre"] = m.max_theta_pre
        df["window_max"] = m.window_max
        df["detection_time_s"] = m.detection_time
        df["alarm"] = m.alarm
        parts.append(df)
    if not parts:
        return pd.DataFrame(columns=list(RESULT_COLUMNS))
    return _typed(pd.concat(parts, ignore_index=True))


def _typed(df: pd.DataFrame) -> pd.DataFrame:
    df = df.reindex(columns=list(RESULT_COLUMNS))
    unnamed = df["run"].isna().to_numpy()
    if unnamed.any():  # rows built elsewhere (the worst case's points) or older files
        df["run"] = df["run"].astype(object)
        df.loc[unnamed, "run"] = [run_name(r) for r in df[unnamed].to_dict("records")]
    for c in _FLOATS:
        df[c] = pd.to_numeric(df[c], errors="coerce").astype(float)
    for c in ("is_fault", "alarm"):
        df[c] = df[c].astype(bool)
    for c in (
        "eta",
        "run_id",
        "run",
        "source",
        "maneuver_id",
        "disturbance_id",
        "fault_id",
        "fault_kind",
    ):
        df[c] = df[c].astype(object).where(df[c].notna(), None)
    return df


def write_results_table(
    df: pd.DataFrame, out_dir: str | os.PathLike[str] | Location
) -> tuple[Location, Location]:
    """``per_run.parquet`` (data) and ``per_run.csv`` (the same, one encoding) in ``out_dir``."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from fddflight.store import atomic_write_bytes, atomic_write_with, location

    out = location(out_dir)  # a folder or an object-store prefix
    out.mkdir(parents=True, exist_ok=True)
    df = _typed(df)
    table = pa.Table.from_pandas(df, preserve_index=False)
    pq_path, csv_path = out / "per_run.parquet", out / "per_run.csv"
    atomic_write_with(pq_path, lambda tmp: pq.write_table(table, tmp, compression="zstd"))
    lines = [",".join(RESULT_COLUMNS)]
    for row in df.itertuples(index=False):
        lines.append(",".join(_csv_text(csv_cell(_plain(v))) for v in row))
    atomic_write_bytes(csv_path, ("\n".join(lines) + "\n").encode())
    return pq_path, csv_path


def _plain(v: Any) -> Any:
    if isinstance(v, np.generic):
        return v.item()
    return v


def _csv_text(v: Any) -> str:
    s = str(v)
    return f'"{s.replace(chr(34), chr(34) * 2)}"' if any(ch in s for ch in ',"\n') else s


def read_results_table(path: str | os.PathLike[str]) -> pd.DataFrame | None:
    """A results table written by :func:`write_results_table` (None when absent)."""
    from fddflight.store import ObjectPath, location

    path = location(path)
    try:
        source = io.BytesIO(path.read_bytes()) if isinstance(path, ObjectPath) else path
    except FileNotFoundError:
        return None
    if not isinstance(path, ObjectPath) and not path.exists():
        return None
    return _typed(pd.read_parquet(source))


def criteria_from_table(df: pd.DataFrame, label: str) -> dict[str, float]:
    """``J_f, J_d, C_RB, C_DT, J_th`` of one eta from its rows of a results table.

    The same extremes :func:`fddflight.evidence.criteria_of` takes of the same per-run
    metrics, so they equal the stage's criteria exactly.
    """
    rows = df[df["eta"] == label]
    free, fault = rows[~rows["is_fault"]], rows[rows["is_fault"]]
    if not len(free) or not len(fault):
        raise ValueError(f"eta {label!r}: the table holds no fault-free and fault runs")
    j_f = float(free["max_theta"].max())
    j_d = float(fault["window_max"].min())
    return {
        "J_f": j_f,
        "J_d": j_d,
        "C_RB": robustness(j_f, j_d),
        "C_DT": float(fault["detection_time_s"].max()),
        "J_th": float(rows["J_th"].iloc[0]),
    }
