"""Per-run traces: ``traces/<run_id>.parquet``, one zstd Parquet file per run.

Float columns use the BYTE_STREAM_SPLIT encoding (read by pyarrow, pandas and DuckDB).
Page checksums (CRC-32) are on, and :func:`write_trace` returns the checksum of the
file's bytes for the run's record; :func:`read_trace` and :func:`read_columns` verify
both (``fddflight.store.integrity``), so a corrupted trace is refused, never read.

Columns: ``run_id`` and the :data:`KEY_COLUMNS` (``fault_id``, ``maneuver_id``,
``disturbance_id``: dictionary-encoded strings, the same value on every row, so that a
filter needs no join and a compacted part's row group is the file's own, copied as it
is) followed by the plant's columns in the plant's order, stored as
:data:`STORED_DTYPES` says: the FDD signals (u, x, y; the online detector's r and theta
when a caller stores them) at float64, bit for bit; logged-only flight-state columns at
float32, each rounded to its stated resolution (:data:`RESOLUTION`); ``t_s`` left out
when it is ``n * dt`` (it always is for the plant) and given back by the reader
(:func:`read_verified`), which also drops the key columns and widens float32 columns to
float64, so a caller sees what the plant wrote, to the precision of ``docs/store.md``.
The key ``fddflight.trace`` of the metadata (:data:`TRACE_KEY`) says what was done; a
file without it (written before) is read as it is. The run's inputs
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
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from fddflight.store._atomic import RUN_FILES_DURABLE
from fddflight.store._fs import Location, location, write_bytes_atomic
from fddflight.store.integrity import TraceCorrupt, digest, verified_bytes

if TYPE_CHECKING:  # parts imports this module
    from fddflight.store.parts import IndexView

TRACES_DIR = "traces"
META_PREFIX = "fddflight."
COMPRESSION = "zstd"
COMPRESSION_LEVEL = 3
#: the trace-format marker in a file's key-value metadata (absent: format 1, as written)
TRACE_KEY = f"{META_PREFIX}trace"
#: 3: float32 columns rounded to :data:`RESOLUTION` and the key columns after ``run_id``
#: (2: float32 to nearest, no key columns); every format is read alike
TRACE_FORMAT = 3
#: the columns after ``run_id`` that say what a run is (from its record; null when absent);
#: readers of one run leave them out (its record has them)
KEY_COLUMNS = ("fault_id", "maneuver_id", "disturbance_id")
#: columns left out of the file and derived by the reader (``t_s = n * dt``)
DERIVED = ("t_s",)
#: how each plant column is stored (the one table of ``docs/store.md``). float64: what
#: the FDD criteria read (the residual reads ``u_deg`` and ``y_deg``; ``x_deg`` is the
#: rod), the online detector's output when a caller stores it, and ``mach`` (the
#: report's maps read it from the trace, ``load_traces(columns=("mach",))``), exact.
#: float32 at the resolution of :data:`RESOLUTION`: logged only, read by no verdict,
#: table or map (plots only). A column not listed keeps the dtype it is given.
STORED_DTYPES: dict[str, str] = {
    "u_deg": "float64",
    "x_deg": "float64",
    "y_deg": "float64",
    "r_deg": "float64",
    "theta": "float64",
    "mach": "float64",
    "pos_limited": "bool",
    "rate_limited": "bool",
    "alarm": "bool",
}
#: the stated precision of each float32 column: the step, in the column's unit, that its
#: values are rounded to (half to even) before the cast. Powers of two, so the rounded
#: value is exact in float32 (below 2**24 steps) and the error is at most half a step;
#: each is far finer than what an air-data or inertial unit sends on the avionics bus
#: (ARINC 429 BNR words: pressure altitude to 1 ft, altitude rate to 16 ft/min, angular
#: rates to 0.015 deg/s; these steps are about 60 times finer). The noise bits below a
#: step are what kept the columns from compressing (``docs/store.md``, "Trace size").
RESOLUTION: dict[str, float] = {
    "actuator_gain_1ps": 2.0**-12,  # 1/s
    "hinge_load_N": 2.0**-2,  # N
    "altitude_ft": 2.0**-6,  # ft, 0.016
    "cas_kt": 2.0**-8,  # kt, 0.004
    "qbar_psf": 2.0**-8,  # lbf/ft^2
    **dict.fromkeys(
        ("alpha_deg", "pitch_deg", "bank_deg", "beta_deg", "heading_deg"), 2.0**-12
    ),  # deg, 0.00024
    **dict.fromkeys(("nx_g", "ny_g", "nz_g", "load_factor"), 2.0**-16),  # g, 1.5e-5
    **dict.fromkeys(("q_dps", "p_dps", "r_dps"), 2.0**-12),  # deg/s, 0.00024
    "hdot_fps": 2.0**-8,  # ft/s, 0.004
    **dict.fromkeys(
        (
            "aileron_norm",
            "rudder_norm",
            "throttle_norm",
            "gear_pos_norm",
            "flap_pos_norm",
            "speedbrake_pos_norm",
        ),
        2.0**-16,
    ),  # normalised, 1.5e-5
}
STORED_DTYPES.update(dict.fromkeys(RESOLUTION, "float32"))


def at_resolution(values: np.ndarray, step: float) -> np.ndarray:
    """``values`` rounded (half to even) to a multiple of ``step`` and cast to float32:
    the error is at most ``max(step / 2, 2**-24 |v|)``; NaN and infinities pass as they are.
    """
    with np.errstate(invalid="ignore", over="ignore"):
        return (np.rint(np.asarray(values, dtype=np.float64) / step) * step).astype(np.float32)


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


def stored_columns(columns: Mapping[str, Any]) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The columns as a trace file stores them, and the marker saying how (:data:`TRACE_KEY`).

    ``t_s`` is left out when it equals ``arange(n) * dt`` bit for bit, with ``dt`` its
    row 1 (kept as stored otherwise); float columns are cast to :data:`STORED_DTYPES`,
    those with a :data:`RESOLUTION` rounded to it first (the marker lists the steps).
    """
    out: dict[str, np.ndarray] = {}
    marker: dict[str, Any] = {"format": TRACE_FORMAT, "derived": [], "dt_s": None, "resolution": {}}
    for name, values in columns.items():
        arr = np.asarray(values)
        if name == "t_s" and arr.ndim == 1 and arr.dtype.kind == "f":
            dt = float(arr[1]) if arr.size > 1 else 0.0
            if arr.size and np.array_equal(np.arange(arr.size) * dt, arr):
                marker["derived"].append(name)
                marker["dt_s"] = dt
                continue
        want = STORED_DTYPES.get(name)
        step = RESOLUTION.get(name)
        if step is not None and arr.dtype.kind == "f":
            arr = at_resolution(arr, step)
            marker["resolution"][name] = step
        elif want is not None and arr.dtype.kind == "f" and arr.dtype != want:
            arr = arr.astype(want)
        out[name] = arr
    return out, marker


def restore_columns(table: pa.Table, columns: Sequence[str] | None = None) -> pa.Table:
    """A stored trace as the plant wrote it: key columns left out, derived columns back,
    float32 widened.

    ``columns`` (None: all) are those asked for; ``t_s`` goes back in its place after
    ``run_id``. A file without the marker (format 1) is returned as it is.
    """
    keys = [n for n in KEY_COLUMNS if n in table.column_names]
    if keys:
        table = table.drop_columns(keys)
    raw = (table.schema.metadata or {}).get(TRACE_KEY.encode())
    if raw is None:
        return table
    marker = json.loads(raw)
    for i, f in enumerate(table.schema):
        if pa.types.is_float32(f.type):
            table = table.set_column(i, f.name, table.column(i).cast(pa.float64()))
    for name in marker.get("derived", ()):
        if name != "t_s" or (columns is not None and name not in columns):
            continue
        t = np.arange(table.num_rows) * float(marker.get("dt_s") or 0.0)
        at = 1 if table.num_columns and table.column_names[0] == "run_id" else 0
        table = table.add_column(at, name, pa.array(t))
    return table


def trace_path(store_dir: Location | str, run_id: str) -> Location:
    return location(store_dir) / TRACES_DIR / f"{run_id}.parquet"


def key_arrays(n: int, keys: Mapping[str, Any]) -> list[pa.DictionaryArray]:
    """The :data:`KEY_COLUMNS` of ``n`` rows: dictionary strings of one value each, null
    where ``keys`` has none (or NaN); the indices from numpy, zero-copy."""
    zeros = pa.array(np.zeros(n, np.int32))
    nulls = None
    out = []
    for key in KEY_COLUMNS:
        value = keys.get(key)
        if value is None or (isinstance(value, float) and value != value):
            nulls = pa.nulls(n, pa.int32()) if nulls is None else nulls
            out.append(pa.DictionaryArray.from_arrays(nulls, pa.array([""], type=pa.string())))
        else:
            out.append(pa.DictionaryArray.from_arrays(zeros, pa.array([str(value)], pa.string())))
    return out


def trace_table(
    run_id: str,
    columns: Mapping[str, Any],
    metadata: Mapping[str, Any] | None = None,
    keys: Mapping[str, Any] | None = None,
) -> pa.Table:
    """The Arrow table written for one run (see the module docstring); ``keys`` (the
    run's record, or what of it names the run) adds the :data:`KEY_COLUMNS`."""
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
    head: dict[str, pa.Array] = {"run_id": run_col}
    if keys is not None:
        head.update(zip(KEY_COLUMNS, key_arrays(n, keys), strict=True))
    table = pa.table({**head, **arrays})
    kv = {f"{META_PREFIX}{k}": canonical_json(v) for k, v in (metadata or {}).items()}
    return table.replace_schema_metadata(kv)


class WrittenTrace(NamedTuple):
    """What :func:`write_trace` wrote: the record's ``trace_*`` fields."""

    path: Location
    rows: int
    nbytes: int
    checksum: str | None


def parquet_options(schema: pa.Schema, *, page_checksums: bool = True) -> dict[str, Any]:
    """How a trace of ``schema`` is encoded (a per-run file, a part's row group): zstd,
    dictionaries for ``run_id`` and the keys only, BYTE_STREAM_SPLIT floats (about 20 %
    smaller than plain before zstd, and faster), CRC-32 page checksums."""
    floats = [f.name for f in schema if pa.types.is_floating(f.type)]
    return {
        "compression": COMPRESSION,
        "compression_level": COMPRESSION_LEVEL,
        "use_dictionary": [n for n in ("run_id", *KEY_COLUMNS) if n in schema.names],
        "use_byte_stream_split": floats or False,
        "write_page_checksum": page_checksums,
    }


def trace_bytes(table: pa.Table, *, page_checksums: bool = True) -> pa.Buffer:
    """The Parquet file of one run's table, in memory (:func:`parquet_options`)."""
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink, **parquet_options(table.schema, page_checksums=page_checksums))
    return sink.getvalue()


def write_trace(
    store_dir: Location | str,
    run_id: str,
    columns: Mapping[str, Any],
    metadata: Mapping[str, Any] | None = None,
    *,
    keys: Mapping[str, Any] | None = None,
    checksums: bool = True,
) -> WrittenTrace:
    """Write ``traces/<run_id>.parquet`` atomically; return (path, rows, bytes, checksum).

    ``keys`` give the :data:`KEY_COLUMNS` (null where absent: every file has them, so
    that compaction copies its row group as it is; it checks them against the run's
    record first and encodes a file whose keys are not the record's again).

    The file is built in memory and its checksum (XXH3-128) taken over exactly the bytes then
    written (not re-read). ``metadata`` values are stored as JSON under
    ``fddflight.<key>``; keep them deterministic (no wall times) so the same run
    gives a byte-identical file. ``checksums=False`` (page checksums off, no hash)
    exists only so ``benchmarks/bench_checksums.py`` can measure what they cost.
    """
    stored, marker = stored_columns(columns)
    table = trace_table(run_id, stored, {**(metadata or {})}, keys or {})
    kv = dict(table.schema.metadata or {})
    kv[TRACE_KEY.encode()] = canonical_json(marker).encode()
    table = table.replace_schema_metadata(kv)
    path = trace_path(store_dir, run_id)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = trace_bytes(table, page_checksums=checksums)
    checksum = digest(data) if checksums else None
    write_bytes_atomic(path, data, durable=RUN_FILES_DURABLE)
    return WrittenTrace(path, table.num_rows, data.size, checksum)


def _record_of(store_dir: Location | str, run_id: str) -> dict[str, Any] | None:
    from fddflight.store.records import find_record, parse_record

    return parse_record(find_record(store_dir, run_id))  # per-run file, else its record part


def _parse(data: bytes, columns: Sequence[str] | None = None) -> pa.Table:
    """The table in ``data`` (page checksums verified); ``columns`` it lacks are left out."""
    pf = pq.ParquetFile(pa.BufferReader(data), page_checksum_verification=True)
    wanted = columns
    if columns is not None:
        names = set(pf.schema_arrow.names)
        columns = [c for c in columns if c in names]
    table = pf.read(columns=None if columns is None else list(columns))
    return restore_columns(table.replace_schema_metadata(pf.schema_arrow.metadata), wanted)


def read_verified(
    store_dir: Location | str,
    run_id: str,
    columns: Sequence[str] | None = None,
    *,
    record: Mapping[str, Any] | None = None,
    index: IndexView | None = None,
) -> pa.Table:
    """One run's trace, verified against its record, as an Arrow table.

    The one reader every stage goes through: the file is read once, its size and
    checksum compared with the record's (``record``, default ``runs/<run_id>.json``;
    a trace without a record is checked by its page checksums only), then parsed
    with page-checksum verification. ``columns`` the file lacks are left out of
    the table. ``index``: a batch's view of the compaction index (``parts.index_view``).

    Raises
    ------
    TraceCorrupt
        One line naming the run and its flight condition: the file is missing, has
        another size or checksum, or does not parse.
    """
    if record is None:
        record = _record_of(store_dir, run_id)
    path = trace_path(store_dir, run_id)
    if not path.exists():
        compacted = _read_compacted(store_dir, run_id, columns, record, index)
        if compacted is not None:
            return compacted
    try:
        data = verified_bytes(path, run_id, record)
    except TraceCorrupt:
        # a compaction may have moved the file into a part since the check above
        compacted = None if path.exists() else _read_compacted(store_dir, run_id, columns, record)
        if compacted is None:
            raise
        return compacted
    try:
        return _parse(data, columns)
    except (OSError, pa.ArrowException) as exc:
        raise TraceCorrupt(run_id, record, f"does not parse ({_first_line(exc)})") from None


def _first_line(exc: BaseException) -> str:
    return str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__


def _read_compacted(
    store_dir: Path | str,
    run_id: str,
    columns: Sequence[str] | None,
    record: Mapping[str, Any] | None,
    index: IndexView | None = None,
) -> pa.Table | None:
    """The run's trace from its compacted part (``fddflight.store.compact``), verified
    against the index's checksums; None when no index entry holds the record's trace.
    ``index``: the view of a batch read (``parts.index_view``), asked again when it is
    older than the index and does not hold the run or names a part no longer there."""
    from fddflight.store.parts import index_view, parse_entry, read_entry_bytes

    view = index if index is not None else index_view(store_dir)
    entry = view.entry_for(run_id, record)
    got = None if entry is None else read_entry_bytes(store_dir, entry)
    if (entry is None or isinstance(got, str)) and index is not None:
        fresh = view.fresher()
        if fresh is not None:
            return _read_compacted(store_dir, run_id, columns, record, fresh)
    if entry is None:
        return None
    if isinstance(got, str):
        raise TraceCorrupt(run_id, record, got)
    assert got is not None
    try:
        cols = None if columns is None else list(columns)
        table = parse_entry(entry, *got, cols, view.metadata(entry))
    except (OSError, pa.ArrowException) as exc:
        raise TraceCorrupt(run_id, record, f"does not parse ({_first_line(exc)})") from None
    return restore_columns(table, columns)


def read_trace(store_dir: Location | str, run_id: str) -> pa.Table:
    """One run's trace as an Arrow table (its metadata in ``table.schema.metadata``).

    Verified as :func:`read_verified` does (raises :class:`TraceCorrupt`).
    """
    return read_verified(store_dir, run_id)


def read_columns(
    store_dir: Location | str,
    run_ids: Sequence[str],
    columns: Sequence[str],
    *,
    threads: int | None = None,
    records: Mapping[str, Mapping[str, Any]] | None = None,
    optional: Sequence[str] = (),
) -> list[dict[str, np.ndarray] | str]:
    """Read ``columns`` of each run's trace, ``threads`` files at a time (default
    :func:`read_threads`), verified.

    Returns, in the order of ``run_ids``, ``{column: array}`` for each run, or a
    one-line string (the error) where a trace is missing, unreadable, lacks one of
    ``columns`` or does not match its record (the :class:`TraceCorrupt` message: run id
    and flight condition). ``optional`` columns are read in the same pass where the
    trace has them and left out of its dict where it does not. ``records`` (by run id)
    saves reading ``runs/<id>.json`` again.
    """
    from fddflight.store.parts import index_view

    if not run_ids:
        return []
    wanted = [*columns, *(c for c in optional if c not in columns)]
    index = index_view(store_dir)  # the index folder listed once for the batch

    def one(run_id: str) -> dict[str, np.ndarray] | str:
        try:
            rec = None if records is None else records.get(run_id)
            table = read_verified(store_dir, run_id, wanted, record=rec, index=index)
            out = {c: table.column(c).to_numpy() for c in columns}
            out.update({c: table.column(c).to_numpy() for c in optional if c in table.column_names})
            return out
        except Exception as exc:  # noqa: BLE001 - reported per run by the caller
            if isinstance(exc, TraceCorrupt):
                return str(exc)
            return f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"

    threads = read_threads(store_dir) if threads is None else threads
    if threads <= 1 or len(run_ids) == 1:
        return [one(r) for r in run_ids]
    with ThreadPoolExecutor(max_workers=min(threads, len(run_ids))) as pool:
        return list(pool.map(one, run_ids))


#: trace files read at once from an object store, where each read waits on the network
REMOTE_READ_THREADS = 8


def read_threads(store_dir: Location | str) -> int:
    """How many trace files :func:`read_columns` reads at once from ``store_dir``.

    A local read is CPU under the GIL (pyarrow's parse of a small file, the arrays):
    threads only add contention there. Measured on 600 traces, local, 2 cores: one
    thread 0.73-0.81 ms a trace (CPU 0.72-0.80 ms), two 0.78-0.90 ms (CPU 0.93-1.11),
    eight 1.00-1.37 ms (CPU 1.34-1.80). So 1 for a local folder, and
    :data:`REMOTE_READ_THREADS` for an object store.
    """
    return 1 if isinstance(location(store_dir), Path) else REMOTE_READ_THREADS


def _source(path: Location | str) -> Any:
    """What pyarrow reads ``path`` from: the local path, or the object's bytes."""
    loc = location(path)
    return loc if isinstance(loc, Path) else pa.BufferReader(loc.read_bytes())


def trace_metadata(path: Location | str) -> dict[str, Any]:
    """The ``fddflight.*`` key-value metadata of a trace file, JSON-decoded, prefix removed
    (the store's own format marker, :data:`TRACE_KEY`, left out)."""
    return metadata_of(pq.read_schema(_source(path)).metadata)


def metadata_of(raw: Mapping[bytes, bytes] | None) -> dict[str, Any]:
    """The ``fddflight.*`` entries of a schema's key-value metadata, as :func:`trace_metadata`."""
    out: dict[str, Any] = {}
    for key, value in (raw or {}).items():
        k = key.decode()
        if k.startswith(META_PREFIX) and k != TRACE_KEY:
            out[k[len(META_PREFIX) :]] = json.loads(value)
    return out


def trace_is_readable(path: Location | str) -> bool:
    """True when the file's Parquet footer parses (a cheap integrity check)."""
    try:
        pq.read_metadata(_source(path))
    except (OSError, pa.ArrowException):
        return False
    return True
