"""Per-run records ``runs/<run_id>.json`` and their consolidation into ``runs.parquet``.

A record is one flat JSON object (see ``docs/store.md`` for the columns). It is written
atomically and only after the run's trace, so a parsable record is the proof that the
run finished; ``runs.parquet`` is derived from the records and can always be rebuilt
(``fddflight campaign status DIR`` does).

After compaction a finished run's record file may live in a record part instead
(``fddflight.store.record_parts``): :func:`record_files` and :func:`find_record` then
give a location whose ``read_bytes()`` returns the file's bytes, so every reader still
goes through the one loader, :func:`parse_record`, and sees the same dict.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Iterator, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from fddflight.store._atomic import RUN_FILES_DURABLE
from fddflight.store._fs import (
    Location,
    ObjectPath,
    listdir,
    location,
    write_bytes_atomic,
    write_with,
)
from fddflight.store.record_parts import CompactedRecord, compacted_records, load_record_index
from fddflight.store.traces import canonical_json, finite_or_none, json_default

RUNS_DIR = "runs"
RUNS_PARQUET = "runs.parquet"

#: every status a record can carry (the plant's RunStatus values)
STATUSES = ("ok", "diverged", "trim_failed", "error")
#: columns every record has, first in runs.parquet, with their Arrow types
BASE_COLUMNS: dict[str, pa.DataType] = {
    "run_id": pa.string(),
    "status": pa.string(),
    "reason": pa.string(),
}
#: bookkeeping columns, last in runs.parquet
TAIL_COLUMNS: dict[str, pa.DataType] = {
    "wall_time_s": pa.float64(),
    "worker": pa.string(),
    "finished_at": pa.string(),
    "trace_file": pa.string(),
    "trace_rows": pa.int64(),
    "trace_bytes": pa.int64(),
    "trace_checksum": pa.string(),
}
#: columns that differ between two executions of the same run
NONDETERMINISTIC_COLUMNS = ("wall_time_s", "worker", "finished_at")
#: records a scan holds at once (:func:`parsed_records`, ``Store.checked``): a bound on
#: its memory (8-10 KB a parsed record: 10 GB at 10^6 runs if held whole)
SCAN_CHUNK = 2048
#: records of an object store read at once (:func:`parsed_records`)
READ_THREADS = 16


class RecordError(ValueError):
    """A record that cannot be stored (missing run_id/status, unknown status)."""


def flatten(obj: Mapping[str, Any], prefix: str = "", sep: str = ".") -> dict[str, Any]:
    """Flatten nested mappings into ``a.b.c`` keys; lists/tuples become JSON strings.

    ``{"point": {"altitude_ft": 1}, "fault": None}`` gives
    ``{"point.altitude_ft": 1, "fault": None}``.
    """
    out: dict[str, Any] = {}
    for key, value in obj.items():
        name = f"{prefix}{sep}{key}" if prefix else str(key)
        if isinstance(value, Mapping):
            if value:
                out.update(flatten(value, name, sep))
            else:
                out[name] = None
        elif isinstance(value, list | tuple):
            out[name] = json.dumps(finite_or_none(list(value)), default=json_default)
        else:
            out[name] = value
    return out


def record_path(store_dir: Location | str, run_id: str) -> Location:
    return location(store_dir) / RUNS_DIR / f"{run_id}.json"


def write_record(store_dir: Location | str, record: Mapping[str, Any]) -> Location:
    """Write ``runs/<run_id>.json`` atomically (flat, strict JSON; NaN/inf become null)."""
    run_id = record.get("run_id")
    status = record.get("status")
    if not isinstance(run_id, str) or not run_id:
        raise RecordError("a record needs a non-empty string run_id")
    if status not in STATUSES:
        raise RecordError(f"record {run_id}: unknown status {status!r}")
    flat = flatten(record)
    data = json.dumps(
        finite_or_none(flat), default=json_default, allow_nan=False, indent=0
    ).encode()
    path = record_path(store_dir, run_id)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_bytes_atomic(path, data + b"\n", durable=RUN_FILES_DURABLE)
    return path


def parse_record(path: Location | CompactedRecord) -> dict[str, Any] | None:
    """The record in ``path``, or None when it is unreadable, unparsable or inconsistent.

    ``path`` is a per-run file or a :class:`CompactedRecord` (:func:`record_files`,
    :func:`find_record`): the same bytes give the same dict.
    """
    try:
        raw = path.read_bytes()
        record = json.loads(raw)
    except (OSError, ValueError):
        return None
    if not isinstance(record, dict):
        return None
    if record.get("run_id") != path.stem or record.get("status") not in STATUSES:
        return None
    return record


def record_problem(path: Location | CompactedRecord) -> str:
    """Why :func:`parse_record` gives None for ``path`` (one line; a damaged record part
    is named)."""
    if isinstance(path, CompactedRecord):
        return path.problem() or "record does not parse"
    return "record does not parse"


def record_files(
    store_dir: Location | str, *, compacted: bool = True
) -> list[Location | CompactedRecord]:
    """The records of a store, sorted by run id (temporary files excluded).

    The per-run files ``runs/<run_id>.json``, and with ``compacted`` the runs held only
    in a record part (a per-run file wins over a part: a run flown again after
    compaction has its new record there).
    """
    directory = location(store_dir) / RUNS_DIR
    files: list[Location | CompactedRecord] = [
        directory / e.name for e in listdir(directory, suffix=".json")
    ]
    if not compacted:
        return files
    held = compacted_records(store_dir)
    if not held:
        return files
    for p in files:
        held.pop(p.stem, None)
    return sorted([*files, *held.values()], key=lambda p: p.name)  # as listdir sorts


def find_record(store_dir: Location | str, run_id: str) -> Location | CompactedRecord:
    """Where the record of ``run_id`` is: its per-run file when there is one, else its
    record part's entry, else the per-run path (which does not exist)."""
    path = record_path(store_dir, run_id)
    if isinstance(path, Path) and not path.exists():
        held = load_record_index(store_dir).get(run_id)
        if held is not None:
            return CompactedRecord(store_dir, held)
    return path


def iter_records(store_dir: Location | str) -> Iterator[dict[str, Any]]:
    """Every valid record of a store, in run-id order (invalid ones are skipped)."""
    return parsed_records(record_files(store_dir))


def parsed_records(
    paths: Sequence[Location | CompactedRecord], *, threads: int = READ_THREADS
) -> Iterator[dict[str, Any]]:
    """:func:`parse_record` of each of ``paths``, in their order, the invalid left out.

    On an object store each record is a request (7-10 ms on a loopback S3 server, more on
    a real one), so they are read ``threads`` at a time, :data:`SCAN_CHUNK` at once (a
    bound on what a read holds). A local folder's records are read in this thread:
    opening and parsing a small file costs less than handing it to another.
    """
    if not paths:
        return
    if not isinstance(paths[0], ObjectPath) or threads <= 1:
        for path in paths:
            record = parse_record(path)
            if record is not None:
                yield record
        return
    with ThreadPoolExecutor(max_workers=min(threads, len(paths))) as pool:
        for start in range(0, len(paths), SCAN_CHUNK):
            for record in pool.map(parse_record, paths[start : start + SCAN_CHUNK]):
                if record is not None:
                    yield record


# --------------------------------------------------------------------------- parquet


def _type_of(values_seen: set[str]) -> pa.DataType:
    kinds = values_seen - {"null"}
    if not kinds:
        return pa.float64()
    if kinds == {"bool"}:
        return pa.bool_()
    if kinds == {"int"}:
        return pa.int64()
    if kinds <= {"int", "float"}:
        return pa.float64()
    return pa.string()


def _kind(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int):
        return "int"
    if isinstance(value, float):
        return "float"
    return "str"


def _convert(value: Any, typ: pa.DataType) -> Any:
    if value is None:
        return None
    if pa.types.is_string(typ) and not isinstance(value, str):
        return json.dumps(value, default=json_default)
    if pa.types.is_floating(typ):
        return float(value)
    return value


def records_schema(
    records: Iterable[Mapping[str, Any]], types: Mapping[str, pa.DataType] | None = None
) -> pa.Schema:
    """The Arrow schema of ``runs.parquet`` for ``records``.

    Columns: :data:`BASE_COLUMNS`, then every other key in order of first appearance,
    then :data:`TAIL_COLUMNS`. A key's type is ``types[key]`` when given, else
    inferred (bool, int64, float64 for numbers, string otherwise; all-null gives
    float64). A key that is always null and is the prefix of flattened keys (a
    ``fault: null`` beside ``fault.kind``) is dropped.
    """
    types = dict(types or {})
    seen: dict[str, set[str]] = {}
    for record in records:
        for key, value in record.items():
            seen.setdefault(key, set()).add(_kind(value))
    middle = [k for k in seen if k not in BASE_COLUMNS and k not in TAIL_COLUMNS]
    prefixes = {k.rsplit(".", i)[0] for k in middle for i in range(1, k.count(".") + 1)}
    middle = [k for k in middle if not (seen[k] == {"null"} and k in prefixes)]
    fields = [pa.field(k, t) for k, t in BASE_COLUMNS.items()]
    fields += [pa.field(k, types.get(k) or _type_of(seen[k])) for k in middle]
    fields += [pa.field(k, t) for k, t in TAIL_COLUMNS.items()]
    return pa.schema(fields)


def records_table(records: list[Mapping[str, Any]], schema: pa.Schema | None = None) -> pa.Table:
    """Records as an Arrow table with ``schema`` (inferred when not given)."""
    schema = schema or records_schema(records)
    columns = {
        f.name: pa.array([_convert(r.get(f.name), f.type) for r in records], type=f.type)
        for f in schema
    }
    return pa.table(columns, schema=schema)


def consolidate(
    store_dir: Location | str,
    *,
    run_ids: Iterable[str] | None = None,
    types: Mapping[str, pa.DataType] | None = None,
    batch_size: int = 1000,
) -> tuple[Location, int]:
    """(Re)build ``runs.parquet`` from the records, atomically; return (path, rows).

    Only records whose id is in ``run_ids`` are kept when it is given (the campaign's
    expected run set). Rows are in run-id order. Two passes over the record files
    (schema, then batches of ``batch_size`` rows) keep memory bounded however many
    runs the store holds.
    """
    store_dir = location(store_dir)
    keep = set(run_ids) if run_ids is not None else None
    files = [p for p in record_files(store_dir) if keep is None or p.stem in keep]

    def valid() -> Iterator[dict[str, Any]]:
        return parsed_records(files)

    schema = records_schema(valid(), types)
    rows = 0

    def write(tmp: Any) -> None:
        nonlocal rows
        with pq.ParquetWriter(tmp, schema, compression="zstd") as writer:
            batch: list[dict[str, Any]] = []
            for record in valid():
                batch.append(record)
                if len(batch) >= batch_size:
                    writer.write_table(records_table(batch, schema))
                    rows += len(batch)
                    batch = []
            if batch or rows == 0:
                writer.write_table(records_table(batch, schema))
                rows += len(batch)

    path = store_dir / RUNS_PARQUET
    write_with(path, write)
    return path, rows


__all__ = [
    "BASE_COLUMNS",
    "NONDETERMINISTIC_COLUMNS",
    "RUNS_DIR",
    "RUNS_PARQUET",
    "STATUSES",
    "TAIL_COLUMNS",
    "RecordError",
    "canonical_json",
    "consolidate",
    "find_record",
    "flatten",
    "iter_records",
    "parse_record",
    "record_files",
    "record_path",
    "record_problem",
    "records_schema",
    "records_table",
    "write_record",
]
