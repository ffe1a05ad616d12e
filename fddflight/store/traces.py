"""Per-run traces: ``traces/<run_id>.parquet``, one zstd Parquet file per run.

Float columns use the BYTE_STREAM_SPLIT encoding (read by pyarrow, pandas and DuckDB).

Columns: ``run_id`` (dictionary-encoded string, the same value on every row) followed
by the plant's columns in the plant's order, with the plant's dtypes. The run's inputs
and the plant's metadata are JSON strings in the file's key-value metadata (keys
``fddflight.*``, see :data:`META_PREFIX`). The files of a store read as one dataset::

    pyarrow.dataset.dataset("results/x/traces", format="parquet")
    pandas.read_parquet("results/x/traces")
    duckdb.sql("SELECT * FROM read_parquet('results/x/traces/*.parquet')")
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from fddflight.store._atomic import atomic_write_with

TRACES_DIR = "traces"
META_PREFIX = "fddflight."
COMPRESSION = "zstd"
COMPRESSION_LEVEL = 3


class TraceError(ValueError):
    """Columns that cannot form a trace (unequal lengths, not one-dimensional)."""


def json_default(obj: Any) -> Any:
    """``json.dumps`` fallback for numpy scalars/arrays, paths, enums and sets."""
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (set, frozenset)):
        return sorted(obj)
    if isinstance(obj, Path):
        return str(obj)
    value = getattr(obj, "value", None)  # enums (RunStatus is a str enum)
    if value is not None:
        return value
    raise TypeError(f"cannot store a {type(obj).__name__} as JSON")


def finite_or_none(obj: Any) -> Any:
    """Replace non-finite floats (anywhere in nested dicts/lists) by None: strict JSON."""
    if isinstance(obj, float | np.floating):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite_or_none(v) for v in obj]
    return obj


def canonical_json(obj: Any) -> str:
    """Compact, key-sorted, strict JSON (non-finite floats become null)."""
    return json.dumps(
        finite_or_none(obj),
        sort_keys=True,
        separators=(",", ":"),
        default=json_default,
        allow_nan=False,
    )


def trace_path(store_dir: Path | str, run_id: str) -> Path:
    return Path(store_dir) / TRACES_DIR / f"{run_id}.parquet"


def trace_table(
    run_id: str, columns: Mapping[str, Any], metadata: Mapping[str, Any] | None = None
) -> pa.Table:
    """The Arrow table written for one run (see the module docstring)."""
    if "run_id" in columns:
        raise TraceError("the plant's columns must not contain 'run_id'")
    arrays: dict[str, pa.Array] = {}
    n: int | None = None
    for name, values in columns.items():
        arr = np.asarray(values)
        if arr.ndim != 1:
            raise TraceError(f"trace column {name!r} has shape {arr.shape}, expected 1-D")
        if n is None:
            n = len(arr)
        elif len(arr) != n:
            raise TraceError(f"trace column {name!r} has {len(arr)} rows, expected {n}")
        arrays[name] = pa.array(arr)
    n = n or 0
    run_col = pa.DictionaryArray.from_arrays(
        pa.array(np.zeros(n, dtype=np.int32)), pa.array([run_id], type=pa.string())
    )
    table = pa.table({"run_id": run_col, **arrays})
    kv = {f"{META_PREFIX}{k}": canonical_json(v) for k, v in (metadata or {}).items()}
    return table.replace_schema_metadata(kv)


def write_trace(
    store_dir: Path | str,
    run_id: str,
    columns: Mapping[str, Any],
    metadata: Mapping[str, Any] | None = None,
) -> tuple[Path, int, int]:
    """Write ``traces/<run_id>.parquet`` atomically; return (path, rows, bytes).

    ``metadata`` values are stored as JSON under ``fddflight.<key>``; keep them
    deterministic (no wall times) so the same run gives a byte-identical file.
    """
    table = trace_table(run_id, columns, metadata)
    path = trace_path(store_dir, run_id)
    path.parent.mkdir(parents=True, exist_ok=True)

    # floats: BYTE_STREAM_SPLIT before zstd (about 20 % smaller than plain, and faster)
    floats = [f.name for f in table.schema if pa.types.is_floating(f.type)]

    def write(tmp: Path) -> None:
        pq.write_table(
            table,
            tmp,
            compression=COMPRESSION,
            compression_level=COMPRESSION_LEVEL,
            use_dictionary=["run_id"],
            use_byte_stream_split=floats or False,
        )

    atomic_write_with(path, write)
    return path, table.num_rows, path.stat().st_size


def read_trace(store_dir: Path | str, run_id: str) -> pa.Table:
    """One run's trace as an Arrow table (its metadata in ``table.schema.metadata``)."""
    return pq.read_table(trace_path(store_dir, run_id))


def read_columns(
    store_dir: Path | str,
    run_ids: Sequence[str],
    columns: Sequence[str],
    *,
    threads: int = 8,
) -> list[dict[str, np.ndarray] | str]:
    """Read ``columns`` of each run's trace, ``threads`` files at a time.

    Returns, in the order of ``run_ids``, ``{column: array}`` for each run, or a
    one-line string (the error) where a trace is missing or unreadable.
    """

    def one(run_id: str) -> dict[str, np.ndarray] | str:
        try:
            table = pq.read_table(trace_path(store_dir, run_id), columns=list(columns))
            return {c: table.column(c).to_numpy() for c in columns}
        except Exception as exc:  # noqa: BLE001 - reported per run by the caller
            return f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"

    if not run_ids:
        return []
    with ThreadPoolExecutor(max_workers=max(1, min(threads, len(run_ids)))) as pool:
        return list(pool.map(one, run_ids))


def trace_metadata(path: Path | str) -> dict[str, Any]:
    """The ``fddflight.*`` key-value metadata of a trace file, JSON-decoded, prefix removed."""
    raw = pq.read_schema(path).metadata or {}
    out: dict[str, Any] = {}
    for key, value in raw.items():
        k = key.decode()
        if k.startswith(META_PREFIX):
            out[k[len(META_PREFIX) :]] = json.loads(value)
    return out


def trace_is_readable(path: Path | str) -> bool:
    """True when the file's Parquet footer parses (a cheap integrity check)."""
    try:
        pq.read_metadata(path)
    except (OSError, pa.ArrowException):
        return False
    return True
