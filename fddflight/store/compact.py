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

import json
import os
import threading
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from fddflight.store._atomic import atomic_write_bytes, clean_temp_files, fsync_dir
from fddflight.store.integrity import CHECKSUM_KEY, digest, trace_problem
from fddflight.store.records import parse_record, record_files
from fddflight.store.traces import (
    COMPRESSION,
    COMPRESSION_LEVEL,
    TRACES_DIR,
    canonical_json,
    trace_path,
)

PARTS_DIR = "trace_parts"
INDEX_DIR = "_index"  # inside PARTS_DIR: dataset readers skip names starting with "_"
#: the columns a part adds after ``run_id`` (from the run's record; null when absent)
KEY_COLUMNS = ("fault_id", "maneuver_id", "disturbance_id")
#: a part is closed at this many runs or bytes (sum of the per-run files), whichever
#: comes first: 60 s full traces (0.6 MB) give about 110 runs per part, search traces more
PART_MAX_RUNS = 1000
PART_MAX_BYTES = 64 * 1024 * 1024
#: statuses whose traces are compacted (``error`` runs are redone on resume)
FINAL_STATUSES = frozenset({"ok", "diverged"})
#: environment hook for the kill tests: ``<step>:<n>`` kills this process with SIGKILL
#: at the n-th time it reaches ``step`` (``part``: after a part is written; ``index``:
#: after the index; ``unlink``: after a per-run file is removed)
KILL_ENV = "FDDFLIGHT_COMPACT_KILL_AT"
#: ``0`` turns compaction off (the test suite's per-run-file tests set it; see conftest)
ENABLE_ENV = "FDDFLIGHT_COMPACT"


def compaction_enabled() -> bool:
    """Whether stages compact their stores (:data:`ENABLE_ENV` is not ``0``)."""
    return os.environ.get(ENABLE_ENV, "1").strip().lower() not in ("0", "false", "no", "off")


INDEX_SCHEMA = pa.schema(
    [
        ("run_id", pa.string()),
        ("source_checksum", pa.string()),
        ("part", pa.string()),
        ("part_bytes", pa.int64()),
        ("part_checksum", pa.string()),
        ("row_group", pa.int32()),
        ("rows", pa.int64()),
        ("range_offset", pa.int64()),
        ("range_length", pa.int64()),
        ("range_checksum", pa.string()),
        ("footer_offset", pa.int64()),
        ("footer_length", pa.int64()),
        ("footer_checksum", pa.string()),
        ("metadata", pa.string()),
    ]
)


@dataclass(frozen=True)
class Entry:
    """Where one run's trace is in a part (a row of an index)."""

    run_id: str
    source_checksum: str
    part: str
    part_bytes: int
    part_checksum: str
    row_group: int
    rows: int
    range_offset: int
    range_length: int
    range_checksum: str
    footer_offset: int
    footer_length: int
    footer_checksum: str
    metadata: str


@dataclass
class CompactResult:
    """What :func:`compact` did: parts written, runs moved, per-run files removed."""

    parts: int = 0
    runs: int = 0
    removed: int = 0
    rolled_back: int = 0


def parts_dir(store_dir: Path | str) -> Path:
    return Path(store_dir) / PARTS_DIR


def index_dir(store_dir: Path | str) -> Path:
    return parts_dir(store_dir) / INDEX_DIR


def _kill_point(step: str) -> None:
    """The kill tests' hook (:data:`KILL_ENV`); a no-op unless the variable is set."""
    spec = os.environ.get(KILL_ENV)
    if not spec:
        return
    want, _, n = spec.partition(":")
    if want != step:
        return
    count = _KILL_COUNTS.get(step, 0) + 1
    _KILL_COUNTS[step] = count
    if count >= int(n or 1):
        import signal

        os.kill(os.getpid(), signal.SIGKILL)


_KILL_COUNTS: dict[str, int] = {}


# --------------------------------------------------------------------------- the index


def _index_files(store_dir: Path | str) -> list[Path]:
    d = index_dir(store_dir)
    if not d.is_dir():
        return []
    return sorted(p for p in d.iterdir() if p.suffix == ".parquet" and not p.name.startswith("."))


def _read_index_file(path: Path) -> list[Entry]:
    table = pq.read_table(path)
    return [Entry(**row) for row in table.to_pylist()]


_CACHE: dict[str, tuple[tuple[Any, ...], dict[str, list[Entry]]]] = {}
_CACHE_LOCK = threading.Lock()


def load_index(store_dir: Path | str) -> dict[str, list[Entry]]:
    """Every index entry of a store by run id (later generations last); cached per process
    while the index folder's files are unchanged."""
    files = _index_files(store_dir)
    key = tuple((p.name, p.stat().st_size, p.stat().st_mtime_ns) for p in files)
    name = str(Path(store_dir).resolve())
    with _CACHE_LOCK:
        hit = _CACHE.get(name)
        if hit is not None and hit[0] == key:
            return hit[1]
    out: dict[str, list[Entry]] = {}
    for p in files:
        for e in _read_index_file(p):
            out.setdefault(e.run_id, []).append(e)
    with _CACHE_LOCK:
        _CACHE[name] = (key, out)
    return out


def entry_for(store_dir: Path | str, run_id: str, record: Mapping[str, Any] | None) -> Entry | None:
    """The index entry holding the trace ``record`` names (its checksum), or None.

    Without a record (or a record without a checksum) the latest entry of the run.
    """
    entries = load_index(store_dir).get(run_id)
    if not entries:
        return None
    want = None if not record else record.get(CHECKSUM_KEY)
    if not want:
        return entries[-1] if not record else None
    held = [e for e in entries if e.source_checksum == want]
    if len(held) > 1:  # compacted again after its first part was damaged: the newest
        held.sort(key=lambda e: e.part)
    return held[-1] if held else None


def compacted_metadata(store_dir: Path | str, run_id: str) -> dict[str, Any]:
    """The run's trace metadata (as ``trace_metadata`` gives it) from its latest entry."""
    from fddflight.store.traces import metadata_of

    entry = entry_for(store_dir, run_id, None)
    if entry is None:
        return {}
    return metadata_of({k.encode(): v.encode() for k, v in json.loads(entry.metadata).items()})


# --------------------------------------------------------------------------- reading


class _Ranges:
    """A read-only file of ``size`` bytes that serves only verified byte ranges."""

    def __init__(self, size: int, ranges: list[tuple[int, bytes]]):
        self.size = size
        self.ranges = ranges
        self.pos = 0
        self.closed = False

    def seek(self, offset: int, whence: int = 0) -> int:
        base = {0: 0, 1: self.pos, 2: self.size}[whence]
        self.pos = base + offset
        return self.pos

    def tell(self) -> int:
        return self.pos

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def writable(self) -> bool:
        return False

    def close(self) -> None:
        self.closed = True

    def read(self, n: int = -1) -> bytes:
        # bytes outside the verified ranges read as zeros: Parquet's reader asks for the
        # file's last 64 KiB to find the footer and uses only the footer of it; a column
        # chunk read outside a range would fail its page checksum, never pass unchecked
        lo = self.pos
        hi = self.size if n < 0 else min(self.size, lo + n)
        out = bytearray(max(0, hi - lo))
        for start, data in self.ranges:
            a, b = max(lo, start), min(hi, start + len(data))
            if a < b:
                out[a - lo : b - lo] = data[a - start : b - start]
        self.pos = hi
        return bytes(out)


_FOOTERS: dict[tuple[str, str], pq.FileMetaData] = {}


def read_entry_bytes(
    store_dir: Path | str, e: Entry, *, cached: bool = True
) -> tuple[pq.FileMetaData | None, bytes] | str:
    """(part footer, row group bytes) of an entry, checked against the index, or why not.

    A part's footer is read, checked and parsed once per process (then cached by its
    checksum); ``cached=False`` reads and checks it again (and does not parse it).
    """
    path = parts_dir(store_dir) / e.part
    key = (str(path.resolve()), e.footer_checksum)
    meta = _FOOTERS.get(key) if cached else None
    try:
        with open(path, "rb") as f:
            if os.fstat(f.fileno()).st_size != e.part_bytes:
                return f"part {e.part} has another size than its index says"
            if meta is None:
                f.seek(e.footer_offset)
                footer = f.read(e.footer_length)
            f.seek(e.range_offset)
            body = f.read(e.range_length)
    except FileNotFoundError:
        return f"is missing (its part {e.part} is gone)"
    except OSError as exc:
        return f"part {e.part} unreadable ({exc.strerror or exc})"
    if meta is None:
        if digest(footer) != e.footer_checksum:
            return f"part {e.part}: footer does not match its checksum (corrupted on disk)"
        if cached:
            src = _Ranges(e.part_bytes, [(e.footer_offset, footer)])
            meta = _FOOTERS[key] = pq.read_metadata(pa.PythonFile(src, mode="r"))
    if digest(body) != e.range_checksum:
        return f"part {e.part}: row group {e.row_group} does not match its checksum"
    return meta, body


def parse_entry(
    e: Entry, meta: pq.FileMetaData, body: bytes, columns: list[str] | None
) -> pa.Table:
    """The run's table as its per-run file held it (key columns dropped, metadata back)."""
    src = _Ranges(e.part_bytes, [(e.range_offset, body)])
    pf = pq.ParquetFile(
        pa.PythonFile(src, mode="r"), metadata=meta, page_checksum_verification=True
    )
    names = [n for n in pf.schema_arrow.names if n not in KEY_COLUMNS]
    if columns is not None:
        names = [n for n in names if n in columns]
    table = pf.read_row_group(e.row_group, columns=names)
    meta_kv = {k.encode(): v.encode() for k, v in json.loads(e.metadata).items()}
    return table.replace_schema_metadata(meta_kv)


def entry_problem(store_dir: Path | str, e: Entry) -> str | None:
    """Why the run of ``e`` cannot be read from its part (None: its bytes are intact).

    Reads the part's footer and the run's row group from disk and checks both against
    the index: what every read checks (a read caches the footer once checked).
    """
    got = read_entry_bytes(store_dir, e, cached=False)
    return got if isinstance(got, str) else None


def compacted_problem(store_dir: Path | str, run_id: str, record: Mapping[str, Any]) -> str | None:
    """Why the compacted trace ``record`` names is not intact (None: it is)."""
    entry = entry_for(store_dir, run_id, record)
    if entry is None:
        return "is missing"
    return entry_problem(store_dir, entry)


# --------------------------------------------------------------------------- writing


def _stored_table(data: bytes) -> pa.Table:
    return pq.ParquetFile(pa.BufferReader(data), page_checksum_verification=True).read()


def _key_array(value: Any, n: int) -> pa.Array:
    v = None if value is None or (isinstance(value, float) and value != value) else str(value)
    return pa.DictionaryArray.from_arrays(
        pa.array([0] * n if v is not None else [None] * n, type=pa.int32()),
        pa.array([v if v is not None else ""], type=pa.string()),
    )


def _with_keys(table: pa.Table, record: Mapping[str, Any]) -> pa.Table:
    n = table.num_rows
    for i, key in enumerate(KEY_COLUMNS, start=1):
        table = table.add_column(i, key, _key_array(record.get(key), n))
    return table.replace_schema_metadata(None)


def _write_part(tables: list[pa.Table]) -> pa.Buffer:
    schema = tables[0].schema
    floats = [f.name for f in schema if pa.types.is_floating(f.type)]
    sink = pa.BufferOutputStream()
    with pq.ParquetWriter(
        sink,
        schema,
        compression=COMPRESSION,
        compression_level=COMPRESSION_LEVEL,
        use_dictionary=["run_id", *KEY_COLUMNS],
        use_byte_stream_split=floats or False,
        write_page_checksum=True,
    ) as writer:
        for t in tables:
            writer.write_table(t, row_group_size=max(1, t.num_rows))
    return sink.getvalue()


def _entries(name: str, data: pa.Buffer, runs: list[tuple[str, str, str]]) -> list[Entry]:
    """Index rows of a part's bytes: one per row group (= run), in order."""
    raw = data.to_pybytes()
    md = pq.ParquetFile(pa.BufferReader(data)).metadata
    footer_length = 8 + int.from_bytes(raw[-8:-4], "little")
    footer_offset = len(raw) - footer_length
    footer_ck = digest(raw[footer_offset:])
    part_ck = digest(raw)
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
        out.append(
            Entry(
                run_id, source, name, len(raw), part_ck, i, rg.num_rows, lo, hi - lo,
                digest(raw[lo:hi]), footer_offset, footer_length, footer_ck, meta,
            )
        )  # fmt: skip
    return out


def _candidates(store_dir: Path, run_ids: Iterable[str] | None) -> list[tuple[str, dict, bytes]]:
    """(run id, record, per-run file bytes) of finished runs whose per-run file verifies."""
    keep = None if run_ids is None else set(run_ids)
    out = []
    for path in record_files(store_dir):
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
        try:
            data = trace_path(store_dir, path.stem).read_bytes()
        except FileNotFoundError:
            continue
        if trace_problem(data, record) is None:
            out.append((path.stem, record, data))
    return out


def _next_generation(store_dir: Path) -> int:
    gens = [int(p.stem) for p in _index_files(store_dir) if p.stem.isdigit()]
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
) -> CompactResult:
    """Move the finished runs' per-run trace files into parts (the module docstring).

    ``run_ids`` limits it to those runs. A run is moved when its record has a final
    status (:data:`FINAL_STATUSES`) and names a trace whose file matches it; runs
    already in a part are left there. Returns what was done.
    """
    store_dir = Path(store_dir)
    result = CompactResult(rolled_back=recover(store_dir))
    index = load_index(store_dir)
    todo = []
    redundant = []
    for rid, record, data in _candidates(store_dir, run_ids):
        held = [e for e in index.get(rid, []) if e.source_checksum == record[CHECKSUM_KEY]]
        good = [e for e in held if entry_problem(store_dir, e) is None]
        if good:
            redundant.append(good[-1])  # flown again with the same bytes: the part holds it
        else:
            todo.append((rid, record, data))  # new, or its part is damaged: a new part
    result.removed += _remove_sources(store_dir, redundant)
    if not todo:
        return result
    tables = []
    for rid, record, data in todo:
        stored = _stored_table(data)
        meta = {k.decode(): v.decode() for k, v in (stored.schema.metadata or {}).items()}
        tables.append((rid, record, len(data), _with_keys(stored, record), canonical_json(meta)))
    # one schema per part: group runs by their stored schema, in run-id order
    groups: dict[str, list[Any]] = {}
    for item in tables:
        groups.setdefault(item[3].schema.to_string(), []).append(item)
    gen = _next_generation(store_dir)
    pdir = parts_dir(store_dir)
    index_dir(store_dir).mkdir(parents=True, exist_ok=True)
    written: list[Entry] = []
    k = 0
    for items in groups.values():
        chunk: list[Any] = []
        size = 0
        for j, item in enumerate(items):
            chunk.append(item)
            size += item[2]
            last = j == len(items) - 1
            if not (last or len(chunk) >= max_runs or size >= max_bytes):
                continue
            k += 1
            name = f"part-{gen:05d}-{k:04d}.parquet"
            data = _write_part([it[3] for it in chunk])
            runs = [(it[0], it[1][CHECKSUM_KEY], it[4]) for it in chunk]
            entries = _entries(name, data, runs)
            atomic_write_bytes(pdir / name, data.to_pybytes())
            written += entries
            result.parts += 1
            result.runs += len(chunk)
            _kill_point("part")
            chunk, size = [], 0
    _write_index(store_dir, gen, written)
    _kill_point("index")
    result.removed += _remove_sources(store_dir, written)
    return result


def _write_index(store_dir: Path, gen: int, entries: list[Entry]) -> None:
    table = pa.Table.from_pylist([e.__dict__ for e in entries], schema=INDEX_SCHEMA)
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink, compression=COMPRESSION)
    atomic_write_bytes(index_dir(store_dir) / f"{gen:05d}.parquet", sink.getvalue().to_pybytes())


def _remove_sources(store_dir: Path, entries: Iterable[Entry]) -> int:
    """Remove the per-run files the entries hold (only a file with the entry's checksum)."""
    removed = 0
    for e in entries:
        path = trace_path(store_dir, e.run_id)
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            continue
        if digest(data) != e.source_checksum:
            continue  # the run was flown again since: its new file is the trace
        path.unlink()
        removed += 1
        _kill_point("unlink")
    if removed:
        fsync_dir(Path(store_dir) / TRACES_DIR)
    return removed


def recover(store_dir: Path | str) -> int:
    """Finish or roll back an interrupted compaction; return the parts rolled back.

    Parts no index names are removed (their runs' per-run files are still there);
    per-run files an index holds in a part that verifies are removed.
    """
    store_dir = Path(store_dir)
    pdir = parts_dir(store_dir)
    if not pdir.is_dir():
        return 0
    clean_temp_files(pdir)
    clean_temp_files(index_dir(store_dir))
    index = load_index(store_dir)
    named = {e.part for entries in index.values() for e in entries}
    rolled = 0
    for p in sorted(pdir.glob("part-*.parquet")):
        if p.name not in named:
            p.unlink()
            rolled += 1
    if rolled:
        fsync_dir(pdir)
    tdir = store_dir / TRACES_DIR
    left = {p.stem for p in tdir.glob("*.parquet")} if tdir.is_dir() else set()
    pending = [e for rid in sorted(left & set(index)) for e in index[rid]]
    _remove_sources(store_dir, [e for e in pending if entry_problem(store_dir, e) is None])
    return rolled


def compact_stores(root: Path | str, folders: Iterable[str]) -> CompactResult:
    """Compact the search stores ``root/<folder>`` that exist (worst case, C_LF, Monte
    Carlo: stores of the same layout without a manifest); the sum of what was done."""
    total = CompactResult()
    for name in folders:
        sub = Path(root) / name
        if (sub / TRACES_DIR).is_dir():
            r = compact(sub)
            total.parts += r.parts
            total.runs += r.runs
            total.removed += r.removed
            total.rolled_back += r.rolled_back
    return total


__all__ = [
    "ENABLE_ENV",
    "INDEX_DIR",
    "KEY_COLUMNS",
    "PARTS_DIR",
    "CompactResult",
    "Entry",
    "compact",
    "compact_stores",
    "compacted_metadata",
    "compacted_problem",
    "compaction_enabled",
    "entry_for",
    "entry_problem",
    "load_index",
    "recover",
]
