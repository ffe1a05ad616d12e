"""Compaction: per-run trace files into a few large Parquet parts, crash-safe.

After a stage, :func:`compact` moves the finished runs' ``traces/<run_id>.parquet``
into ``trace_parts/part-<gen>-<k>.parquet`` (one row group per run, with ``run_id``,
``fault_id``, ``maneuver_id`` and ``disturbance_id`` as columns, so DuckDB, pandas and
pyarrow filter the dataset without a join) and an index ``trace_parts/_index/<gen>.parquet``
mapping each run to its part, row group, byte range and checksums. The order makes a
``kill -9`` at any moment harmless:

1. each part is written atomically (temporary name, fsync, rename, directory fsync);
2. then the generation's index, atomically: from here on the parts are the runs' traces;
3. only then are the per-run files removed.

:func:`recover` (called by :func:`compact` and by :meth:`Store.open_for`) finishes or
rolls back an interrupted compaction: parts no index names are removed (step 2 never
happened: the per-run files are all still there); per-run files an index already
holds, in a part that verifies, are removed (step 3 was cut short). Nothing is ever
rewritten in place: a later compaction adds a generation.

A run's record is unchanged by compaction (it still names ``traces/<id>.parquet`` and
the checksum of that file, which the index keeps as ``source_checksum``): the record
is the proof, and a run's trace is found by :func:`locate` -- its per-run file when it
exists (a run flown again after compaction), else the index entry whose
``source_checksum`` is the record's checksum.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator, Mapping
from concurrent.futures import ThreadPoolExecutor
from contextlib import closing
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq
import xxhash

from fddflight.store._atomic import (
    atomic_write_bytes,
    atomic_write_with,
    clean_temp_files,
    fsync_dir,
    remove_unchanged,
)

# the kill tests' hook, KILL_ENV = "<step>:<n>": SIGKILL at the n-th time ``step`` is
# reached (``part``: after a part is written; ``index``: after the index; ``unlink``:
# after a per-run file is removed; ``record_part``, ``record_index``, ``record_unlink``:
# the same steps of the record compaction, ``compact_records``)
from fddflight.store._killpoint import KILL_ENV
from fddflight.store._killpoint import kill_point as _kill_point
from fddflight.store._prefetch import prefetched
from fddflight.store.compact_records import (
    RECORD_PART_MAX_RUNS,
    RecordCompactResult,
    compact_records,
    recover_records,
)
from fddflight.store.integrity import ALGORITHM, CHECKSUM_KEY, digest, trace_problem
from fddflight.store.parts import (
    INDEX_DIR,
    INDEX_SCHEMA,
    KEY_COLUMNS,
    PARTS_DIR,
    Entry,
    compacted_problem,
    entry_problem,
    index_dir,
    index_files,
    load_index,
    parts_dir,
    reader_entry,
)
from fddflight.store.records import parse_record, record_files
from fddflight.store.rowgroups import (
    RowGroupSource,
    empty_file_of,
    layout_of,
    source_of,
    write_part,
)
from fddflight.store.traces import (
    COMPRESSION,
    TRACES_DIR,
    canonical_json,
    key_arrays,
    parquet_options,
    trace_bytes,
    trace_path,
)

#: a part is closed at this many runs or bytes (sum of the per-run files), whichever
#: comes first: 60 s full traces (0.35 MB) give about 270 runs per part, search traces
#: more
PART_MAX_RUNS = 1000
PART_MAX_BYTES = 96 * 1024 * 1024
#: parts written at once (one per core; each holds PREFETCH + 2 runs' files at most)
COMPACT_THREADS = max(1, min(4, os.cpu_count() or 1))
#: runs of a part read and parsed ahead of the one being copied (``store._prefetch.prefetched``)
PREFETCH = 2
#: statuses whose traces are compacted (``error`` runs are redone on resume)
FINAL_STATUSES = frozenset({"ok", "diverged"})
#: ``0`` turns compaction off (the test suite's per-run-file tests set it; see conftest)
ENABLE_ENV = "FDDFLIGHT_COMPACT"


def compaction_enabled(root: object = None) -> bool:
    """Whether stages compact their stores (:data:`ENABLE_ENV` is not ``0``).

    Not on an object store (``root`` not a local path): compaction reads parts with
    local file operations, and a store there keeps its per-run files for now.
    """
    if root is not None and not isinstance(root, Path):
        return False
    return os.environ.get(ENABLE_ENV, "1").strip().lower() not in ("0", "false", "no", "off")


@dataclass
class CompactResult:
    """What :func:`compact` did: parts written, runs moved, per-run files removed (traces;
    ``records`` is what :func:`~fddflight.store.compact_records.compact_records` did)."""

    parts: int = 0
    runs: int = 0
    removed: int = 0
    rolled_back: int = 0
    records: RecordCompactResult = field(default_factory=RecordCompactResult)
    #: search stores :func:`compact_stores` left alone: a stage was using them
    skipped: list[str] = field(default_factory=list)
    #: run id -> the trace checksum of its record, for the runs whose trace this
    #: compaction read and checked against that record and left in a part (the entry a
    #: reader takes): a status taken at once under the same lock need not read them
    #: again while the record names that trace (``Store.status(verified=...)``)
    verified: dict[str, str] = field(default_factory=dict)


# --------------------------------------------------------------------------- writing


def _stored_table(data: bytes) -> pa.Table:
    return pq.ParquetFile(pa.BufferReader(data), page_checksum_verification=True).read()


def _with_keys(table: pa.Table, record: Mapping[str, Any]) -> pa.Table:
    """``table`` with the key columns (``traces.key_arrays`` of ``record``) after
    ``run_id``, in place of any it has, and no metadata: one table built, not one per
    added column (0.05 ms a run against 0.47 ms, which held the GIL)."""
    keys = key_arrays(table.num_rows, record)
    kept = [(n, c) for n, c in zip(table.column_names, table.columns, strict=True)]
    kept = [(n, c) for n, c in kept if n not in KEY_COLUMNS]
    names = [kept[0][0], *KEY_COLUMNS, *(n for n, _ in kept[1:])]
    return pa.Table.from_arrays([kept[0][1], *keys, *(c for _, c in kept[1:])], names=names)


def _decoded(data: bytes, record: Mapping[str, Any]) -> tuple[dict[str, str], pa.Table]:
    """A per-run file decoded for a part: its key-value metadata (what the index keeps)
    and its table with the record's key columns, without metadata."""
    stored = _stored_table(data)
    kv = {k.decode(): v.decode() for k, v in (stored.schema.metadata or {}).items()}
    return kv, _with_keys(stored, record)


def _part_schema(schema: pa.Schema) -> pa.Schema:
    """The schema of a part holding runs stored with ``schema``: the key columns after
    ``run_id`` (files written before them lack them), no metadata."""
    keys = _with_keys(schema.remove_metadata().empty_table(), {}).schema
    return keys.remove_metadata()


def _write_part(store_dir: Path, name: str, chunk: list[Any], schema: pa.Schema) -> list[Entry]:
    """Write one part atomically from the runs of ``chunk`` (stored with ``schema``, as
    :func:`_part_schema` gives it); return its index entries.

    Each run's per-run file is read (and checked against its record) once more here and
    its row group copied into the part's temporary file as it is
    (``store.rowgroups``); a file in another layout (written before the key columns)
    is decoded and re-encoded into the part's first. A few runs are in memory at once
    (``store._prefetch.prefetched``); a run whose file changed since is left out. The checksums
    are then taken from the part as it is on disk, after its fsync and rename, and each
    run's row group there is checked against the bytes copied.
    """
    try:
        layout = layout_of(empty_file_of(schema, trace_bytes))
    except ValueError:  # a column type the footer codec cannot write: pyarrow writes it
        return _write_encoded_part(store_dir, name, chunk, schema)
    runs: list[tuple[str, str, str]] = []
    bodies: list[str] = []  # each copied row group's checksum, checked in the part

    def load(item: tuple[str, dict, int]) -> tuple[str, str, str, RowGroupSource] | None:
        rid, record, _ = item
        data = _verified_source(store_dir, rid, record)
        if data is None:
            return None
        src = source_of(data, layout)
        if src is None or not _keys_match(src, record):
            # another layout (or key columns that are not the record's): decoded, the
            # record's keys put in, encoded as a per-run file; left out if even that fails
            kv, table = _decoded(data, record)
            src = source_of(trace_bytes(table).to_pybytes(), layout)
            if src is None:
                return None  # e.g. longer than one row group holds: stays a per-run file
            src = replace(src, metadata=kv)
        return rid, record[CHECKSUM_KEY], canonical_json(src.metadata), src

    def sources() -> Iterator[RowGroupSource]:
        # closed on the way out, a writer's error too: no read-ahead outlives the part
        with closing(prefetched(load, chunk, PREFETCH)) as loaded_runs:
            for loaded in loaded_runs:
                if loaded is not None:
                    runs.append(loaded[:3])
                    bodies.append(digest(loaded[3].body))
                    yield loaded[3]

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as sink, closing(sources()) as part_sources:
            write_part(sink, layout, part_sources)

    path = parts_dir(store_dir) / name
    atomic_write_with(path, write, size=sum(item[2] for item in chunk))
    entries = _entries_or_none(path, runs)
    for e, body in zip(entries, bodies, strict=True):
        if e.range_checksum != body:  # never indexed, so nothing is lost: the files stay
            path.unlink()
            raise ValueError(f"part {name}: run {e.run_id}'s row group was not copied intact")
    return entries


def _write_encoded_part(
    store_dir: Path, name: str, chunk: list[Any], schema: pa.Schema
) -> list[Entry]:
    """:func:`_write_part` for a schema the footer codec cannot write: every run decoded
    and encoded by pyarrow's writer, one row group each, with the per-run files' options
    (``traces.parquet_options``)."""
    runs: list[tuple[str, str, str]] = []

    def load(item: tuple[str, dict, int]) -> tuple[str, str, str, pa.Table] | None:
        rid, record, _ = item
        data = _verified_source(store_dir, rid, record)
        if data is None:
            return None
        kv, table = _decoded(data, record)
        return rid, record[CHECKSUM_KEY], canonical_json(kv), table

    def write(tmp: Path) -> None:
        with (
            closing(prefetched(load, chunk, PREFETCH)) as loaded_runs,
            pq.ParquetWriter(str(tmp), schema, **parquet_options(schema)) as writer,
        ):
            for loaded in loaded_runs:
                if loaded is not None:
                    runs.append(loaded[:3])
                    writer.write_table(loaded[3], row_group_size=max(1, loaded[3].num_rows))

    path = parts_dir(store_dir) / name
    atomic_write_with(path, write, size=sum(item[2] for item in chunk))
    return _entries_or_none(path, runs)


def _entries_or_none(path: Path, runs: list[tuple[str, str, str]]) -> list[Entry]:
    """The part's index entries; a part that holds no run (every file changed or could
    not be put in its layout) is removed at once: no index would ever name it."""
    if runs:
        return _entries(path, runs)
    path.unlink()
    return []


def _keys_match(src: RowGroupSource, record: Mapping[str, Any]) -> bool:
    """Whether the key columns of a per-run file hold its record's values (a file
    written by another caller of ``write_trace`` may hold none): the part's keys are
    the record's, as they were when every run was decoded and encoded."""
    for key in KEY_COLUMNS:
        value = record.get(key)
        missing = value is None or (isinstance(value, float) and value != value)
        known, held = src.constant(key)
        if not known or held != (None if missing else str(value).encode()):
            return False
    return True


def _entries(path: Path, runs: list[tuple[str, str, str]]) -> list[Entry]:
    """Index rows of the part at ``path``: one per row group (= run), in order."""
    md = pq.read_metadata(path)
    size = path.stat().st_size
    whole = xxhash.xxh3_128()
    with open(path, "rb") as f:
        while block := f.read(1 << 22):
            whole.update(block)
        f.seek(size - 8)
        footer_length = 8 + int.from_bytes(f.read(4), "little")
        footer_offset = size - footer_length
        f.seek(footer_offset)
        footer_ck = digest(f.read(footer_length))
        part_ck = f"{ALGORITHM}:{whole.hexdigest()}"
        out = []
        for i, (run_id, source, meta) in enumerate(runs):
            rg = md.row_group(i)
            starts, ends = [], []
            for c in range(rg.num_columns):
                col = rg.column(c)
                start = col.data_page_offset
                if col.has_dictionary_page and col.dictionary_page_offset is not None:
                    start = min(start, col.dictionary_page_offset)
                starts.append(start)
                ends.append(start + col.total_compressed_size)
            lo, hi = min(starts), max(ends)
            f.seek(lo)
            out.append(
                Entry(
                    run_id, source, path.name, size, part_ck, i, rg.num_rows, lo, hi - lo,
                    digest(f.read(hi - lo)), footer_offset, footer_length, footer_ck, meta,
                )
            )  # fmt: skip
    return out


def _candidates(store_dir: Path, run_ids: Iterable[str] | None) -> list[tuple[str, dict, int]]:
    """(run id, record, file size) of finished runs whose per-run file verifies."""
    keep = None if run_ids is None else set(run_ids)
    out = []
    # per-run records only: a compacted record's trace is in a part already (records are
    # compacted after their traces, and a run flown again has a per-run record)
    for path in record_files(store_dir, compacted=False):
        if keep is not None and path.stem not in keep:
            continue
        record = parse_record(path)
        if (
            record is None
            or record.get("status") not in FINAL_STATUSES
            or not record.get("trace_file")
            or not record.get(CHECKSUM_KEY)
        ):
            continue
        data = _verified_source(store_dir, path.stem, record)
        if data is not None:  # only what compaction reads: a parsed record is 8 KB
            out.append((path.stem, {k: record.get(k) for k in _KEPT}, len(data)))
    return out


#: the record fields compaction reads (the trace's size and checksum, the key columns)
_KEPT = ("status", "trace_file", "trace_bytes", CHECKSUM_KEY, *KEY_COLUMNS)


def _verified_source(store_dir: Path, run_id: str, record: Mapping[str, Any]) -> bytes | None:
    try:
        data = trace_path(store_dir, run_id).read_bytes()
    except FileNotFoundError:
        return None
    return data if trace_problem(data, record) is None else None


def _next_generation(store_dir: Path) -> int:
    gens = [int(p.stem) for p in index_files(store_dir) if p.stem.isdigit()]
    d = parts_dir(store_dir)
    if d.is_dir():
        for p in d.glob("part-*.parquet"):
            head = p.stem.split("-")[1]
            if head.isdigit():
                gens.append(int(head))
    return max(gens, default=0) + 1


def compact(
    store_dir: Path | str,
    *,
    run_ids: Iterable[str] | None = None,
    max_runs: int = PART_MAX_RUNS,
    max_bytes: int = PART_MAX_BYTES,
    record_max_runs: int = RECORD_PART_MAX_RUNS,
) -> CompactResult:
    """Move the finished runs' per-run trace files into parts (the module docstring), then
    their record files into record parts (``store.compact_records``).

    ``run_ids`` limits it to those runs. A run's trace is moved when its record has a
    final status (:data:`FINAL_STATUSES`) and names a trace whose file matches it; runs
    already in a part are left there. ``max_runs``/``max_bytes`` close a trace part,
    ``record_max_runs`` a record part. Returns what was done.
    """
    store_dir = Path(store_dir)
    run_ids = None if run_ids is None else list(run_ids)  # read twice: traces, records
    result = _compact_traces(store_dir, run_ids, max_runs, max_bytes)
    # records after traces: a record is moved only once its trace is (the traces'
    # compaction finds the record of each trace it moves, and a part it names)
    result.records = compact_records(store_dir, run_ids=run_ids, max_runs=record_max_runs)
    return result


def _compact_traces(
    store_dir: Path, run_ids: Iterable[str] | None, max_runs: int, max_bytes: int
) -> CompactResult:
    result = CompactResult(rolled_back=recover(store_dir))
    index = load_index(store_dir)
    todo = []
    redundant = []
    for rid, record, size in _candidates(store_dir, run_ids):
        held = reader_entry(index.get(rid, []), record[CHECKSUM_KEY])
        if held is not None and entry_problem(store_dir, held) is None:
            redundant.append(held)  # flown again with the same bytes: the part holds it
            result.verified[rid] = record[CHECKSUM_KEY]
        else:  # new, or the entry a reader takes is damaged: into a new part
            todo.append((rid, record, size))
    result.removed += _remove_sources(store_dir, redundant)
    if not todo:
        return result
    # one schema per part: group runs by the part schema their stored schema gives (the
    # key columns added to a file without them), in run-id order
    groups: dict[str, list[Any]] = {}
    schemas: dict[str, pa.Schema] = {}
    part_schemas: dict[str, pa.Schema] = {}  # a stored schema's part schema, made once
    for item in todo:
        stored = pq.read_schema(trace_path(store_dir, item[0])).remove_metadata()
        schema = part_schemas.get(stored.to_string())
        if schema is None:
            schema = part_schemas[stored.to_string()] = _part_schema(stored)
        groups.setdefault(schema.to_string(), []).append(item)
        schemas.setdefault(schema.to_string(), schema)
    gen = _next_generation(store_dir)
    index_dir(store_dir).mkdir(parents=True, exist_ok=True)
    jobs: list[tuple[str, list[Any], pa.Schema]] = []  # (part name, runs, schema)
    for key, items in groups.items():
        chunk: list[Any] = []
        size = 0
        for j, item in enumerate(items):
            chunk.append(item)
            size += item[2]
            if j == len(items) - 1 or len(chunk) >= max_runs or size >= max_bytes:
                jobs.append((f"part-{gen:05d}-{len(jobs) + 1:04d}.parquet", chunk, schemas[key]))
                chunk, size = [], 0
    # Parts are written COMPACT_THREADS at a time: file reads, hashing and writes release
    # the GIL (the footer parses hold it). A part written but not yet indexed when a sibling
    # fails (or the process is killed) is one that recover() removes, as for one writer.
    written: list[Entry] = []
    with ThreadPoolExecutor(max_workers=min(COMPACT_THREADS, len(jobs))) as pool:
        for entries in pool.map(lambda job: _write_part(store_dir, *job), jobs):
            written += entries
            result.parts += 1 if entries else 0
            result.runs += len(entries)
            _kill_point("part")
    if written:
        _write_index(store_dir, gen, written)
    _kill_point("index")
    result.removed += _remove_sources(store_dir, written)
    result.verified.update((e.run_id, e.source_checksum) for e in written)
    return result


def _write_index(store_dir: Path, gen: int, entries: list[Entry]) -> None:
    """The generation's index, one row group a part (a reader of one run's metadata
    reads its part's row group only: ``parts.IndexView.metadata``)."""
    sink = pa.BufferOutputStream()
    by_part: dict[str, list[dict[str, Any]]] = {}
    for e in entries:
        by_part.setdefault(e.part, []).append(e.__dict__)
    with pq.ParquetWriter(sink, INDEX_SCHEMA, compression=COMPRESSION) as writer:
        for rows in by_part.values():
            writer.write_table(pa.Table.from_pylist(rows, schema=INDEX_SCHEMA))
    atomic_write_bytes(index_dir(store_dir) / f"{gen:05d}.parquet", sink.getvalue().to_pybytes())


def _remove_sources(store_dir: Path, entries: Iterable[Entry]) -> int:
    """Remove the per-run files the entries hold (only a file with the entry's checksum:
    a run flown again since has a new file, which is its trace)."""
    files = ((trace_path(store_dir, e.run_id), e.source_checksum) for e in entries)
    return remove_unchanged(Path(store_dir) / TRACES_DIR, files, "unlink")


def recover(store_dir: Path | str) -> int:
    """Finish or roll back an interrupted compaction; return the parts rolled back.

    Parts no index names are removed (their runs' per-run files are still there);
    per-run files an index holds in the part a reader takes, intact, are removed. The same for the
    records (``compact_records.recover_records``; its parts count in the result).
    """
    store_dir = Path(store_dir)
    pdir = parts_dir(store_dir)
    rolled = recover_records(store_dir)
    if not pdir.is_dir():
        return rolled
    clean_temp_files(pdir)
    clean_temp_files(index_dir(store_dir))
    index = load_index(store_dir)
    named = {e.part for entries in index.values() for e in entries}
    for p in sorted(pdir.glob("part-*.parquet")):
        if p.name not in named:
            p.unlink()
            rolled += 1
    if rolled:
        fsync_dir(pdir)
    tdir = store_dir / TRACES_DIR
    left = {p.stem for p in tdir.glob("*.parquet")} if tdir.is_dir() else set()
    # per checksum, the entry a reader takes, if intact: an older intact copy is no copy
    # once a newer one is damaged
    taken = [
        reader_entry(index[rid], checksum)
        for rid in sorted(left & set(index))
        for checksum in sorted({e.source_checksum for e in index[rid]})
    ]
    _remove_sources(store_dir, [e for e in taken if e and entry_problem(store_dir, e) is None])
    return rolled


def compact_stores(root: Path | str, folders: Iterable[str]) -> CompactResult:
    """Compact the search stores ``root/<folder>`` that exist (worst case, C_LF, Monte
    Carlo: stores of the same layout without a manifest); the sum of what was done.

    Each under its own lock (:func:`fddflight.store.lock.hold`): a store that a stage is
    using (the worst case and Monte Carlo hold theirs, every ``fddflight tune`` holds
    ``clf/`` shared) is left as it is and named in ``skipped``; its next compaction
    moves its runs.
    """
    from fddflight.store.lock import StoreInUse, hold

    total = CompactResult()
    for name in folders:
        sub = Path(root) / name
        if not (sub / TRACES_DIR).is_dir():
            continue
        try:
            with hold(sub):
                r = compact(sub)
        except StoreInUse:
            total.skipped.append(name)
            continue
        total.parts += r.parts
        total.runs += r.runs
        total.removed += r.removed
        total.rolled_back += r.rolled_back
        for key in ("parts", "runs", "removed", "rolled_back"):
            setattr(total.records, key, getattr(total.records, key) + getattr(r.records, key))
    return total


__all__ = [
    "ENABLE_ENV",
    "INDEX_DIR",
    "KILL_ENV",
    "KEY_COLUMNS",
    "PARTS_DIR",
    "CompactResult",
    "Entry",
    "compact",
    "compact_stores",
    "compacted_problem",
    "compaction_enabled",
    "entry_problem",
    "load_index",
    "recover",
]
