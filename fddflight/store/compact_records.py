"""Compaction of the records: per-run ``runs/<run_id>.json`` into a few record parts.

Run by :func:`fddflight.store.compact.compact` after the traces, in the same order and
generation scheme, so a ``kill -9`` at any moment is harmless:

1. each part ``record_parts/part-<gen>-<k>.parquet`` (the record files' bytes, one row
   per run, :data:`RECORD_PART_MAX_RUNS` at most) is written atomically (temporary
   name, fsync, rename, directory fsync), then read back and compared with the files;
2. then the generation's index ``record_parts/_index/<gen>.parquet``, atomically: the
   commit point, from here on the parts are the runs' records;
3. only then are the per-run files removed (each only while it still has the bytes the
   index names).

:func:`recover_records` (called first by every compaction) finishes or rolls back an
interrupted one: parts no index names are removed (step 2 never happened: the per-run
files are all still there); per-run files whose bytes a verifying part holds are removed
(step 3 was cut short). Between the steps every reader sees the same records: a per-run
file wins over a part (``records.record_files``) and holds the same bytes.

A record is compacted when its status is final (:data:`RECORD_STATUSES`; ``error`` runs
are redone on resume and keep their file) and its trace is compacted too (no per-run
trace file, and an index entry for the checksum the record names) or it has none: a run
whose trace stays a per-run file (damaged, not final) keeps its record beside it.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from fddflight.store._atomic import (
    atomic_write_bytes,
    atomic_write_with,
    clean_temp_files,
    fsync_dir,
    remove_unchanged,
)
from fddflight.store._killpoint import kill_point
from fddflight.store.integrity import CHECKSUM_KEY, digest
from fddflight.store.parts import load_index
from fddflight.store.record_parts import (
    PART_SCHEMA,
    RECORD_INDEX_SCHEMA,
    RecordEntry,
    entry_problem,
    load_record_index,
    part_texts,
    record_index_dir,
    record_index_files,
    record_parts_dir,
)
from fddflight.store.records import RUNS_DIR, parse_record, record_files, record_path
from fddflight.store.traces import trace_path

#: runs per record part: a record is 2-4 KB of JSON (0.2-0.4 KB compressed), so a part
#: holds at most some 20 MB of text in a reader's memory (``record_parts.ROWS_CACHE_PARTS``)
RECORD_PART_MAX_RUNS = 5000
#: statuses whose records are compacted: the final ones (``error`` runs are redone)
RECORD_STATUSES = frozenset({"ok", "diverged", "trim_failed"})


@dataclass
class RecordCompactResult:
    """What :func:`compact_records` did: parts written, runs moved, files removed."""

    parts: int = 0
    runs: int = 0
    removed: int = 0
    rolled_back: int = 0


class _Held:
    """Bytes already read, as a location :func:`parse_record` reads (read once only)."""

    __slots__ = ("data", "stem")

    def __init__(self, stem: str, data: bytes):
        self.stem, self.data = stem, data

    def read_bytes(self) -> bytes:
        return self.data


def _candidates(
    store_dir: Path, run_ids: Iterable[str] | None
) -> tuple[list[tuple[str, str, bytes]], list[RecordEntry]]:
    """(runs to move: id, status, bytes; entries whose part already holds the file)."""
    keep = None if run_ids is None else set(run_ids)
    index = load_record_index(store_dir)
    traces = load_index(store_dir)  # once: a lookup per run re-lists the index folder
    todo, redundant = [], []
    for path in record_files(store_dir, compacted=False):
        rid = path.stem
        if keep is not None and rid not in keep:
            continue
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            continue
        record = parse_record(_Held(rid, data))
        if record is None or record["status"] not in RECORD_STATUSES:
            continue
        if record.get("trace_file") and (
            trace_path(store_dir, rid).exists()
            or not any(e.source_checksum == record.get(CHECKSUM_KEY) for e in traces.get(rid, ()))
        ):
            continue  # its trace is still a per-run file (or missing): keep them together
        held = index.get(rid)
        if (
            held is not None
            and held.checksum == digest(data)
            and not entry_problem(store_dir, held)
        ):
            redundant.append(held)  # killed between the index and the removal
        else:
            todo.append((rid, record["status"], data))
    return todo, redundant


def _next_generation(store_dir: Path) -> int:
    gens = [int(p.stem) for p in record_index_files(store_dir) if p.stem.isdigit()]
    for p in record_parts_dir(store_dir).glob("part-*.parquet"):
        head = p.stem.split("-")[1]
        if head.isdigit():
            gens.append(int(head))
    return max(gens, default=0) + 1


def _write_part(
    store_dir: Path, name: str, chunk: list[tuple[str, str, bytes]]
) -> list[RecordEntry]:
    """Write one part atomically, read it back and check every record; its entries."""
    table = pa.table(
        {
            "run_id": [c[0] for c in chunk],
            "status": [c[1] for c in chunk],
            "record": [c[2].decode() for c in chunk],
        },
        schema=PART_SCHEMA,
    )
    path = record_parts_dir(store_dir) / name
    atomic_write_with(
        path,
        lambda tmp: pq.write_table(
            table, str(tmp), compression="zstd", write_page_checksum=True, use_dictionary=["status"]
        ),
        size=sum(len(c[2]) for c in chunk),
    )
    on_disk = path.read_bytes()
    size, checksum = len(on_disk), digest(on_disk)
    texts = part_texts(store_dir, name, size, checksum)
    for (rid, _, data), text in zip(chunk, texts, strict=True):
        if text.encode() != data:  # pragma: no cover - a write that did not keep the bytes
            raise OSError(f"record part {name}: {rid} did not read back as written")
    return [
        RecordEntry(rid, digest(data), name, size, checksum, row)
        for row, (rid, _, data) in enumerate(chunk)
    ]


def compact_records(
    store_dir: Path | str,
    *,
    run_ids: Iterable[str] | None = None,
    max_runs: int = RECORD_PART_MAX_RUNS,
) -> RecordCompactResult:
    """Move the finished runs' record files into a generation of record parts.

    ``run_ids`` limits it to those runs. See the module docstring for which records are
    moved and the order that makes a kill harmless. Returns what was done.
    """
    store_dir = Path(store_dir)
    result = RecordCompactResult(rolled_back=recover_records(store_dir))
    todo, redundant = _candidates(store_dir, run_ids)
    result.removed += _remove_sources(store_dir, redundant)
    todo = [t for t in todo if _is_utf8(t[2])]
    if not todo:
        return result
    todo.sort(key=lambda t: t[0])
    gen = _next_generation(store_dir)
    record_index_dir(store_dir).mkdir(parents=True, exist_ok=True)
    written: list[RecordEntry] = []
    for k, start in enumerate(range(0, len(todo), max_runs), start=1):
        written += _write_part(
            store_dir, f"part-{gen:05d}-{k:04d}.parquet", todo[start : start + max_runs]
        )
        result.parts += 1
        kill_point("record_part")
    table = pa.Table.from_pylist([e.__dict__ for e in written], schema=RECORD_INDEX_SCHEMA)
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink, compression="zstd")
    atomic_write_bytes(
        record_index_dir(store_dir) / f"{gen:05d}.parquet", sink.getvalue().to_pybytes()
    )
    kill_point("record_index")
    result.runs = len(written)
    result.removed += _remove_sources(store_dir, written)
    return result


def _is_utf8(data: bytes) -> bool:
    try:
        data.decode()
    except UnicodeDecodeError:  # pragma: no cover - write_record writes ASCII JSON
        return False
    return True


def _remove_sources(store_dir: Path, entries: Iterable[RecordEntry]) -> int:
    """Remove the per-run files the entries hold (only a file with the entry's bytes: a
    run flown again since has another record, which stays and wins)."""
    files = ((record_path(store_dir, e.run_id), e.checksum) for e in entries)
    return remove_unchanged(store_dir / RUNS_DIR, files, "record_unlink")


def _named_parts(store_dir: Path) -> set[str]:
    """Every part any record index names (older generations' too)."""
    named: set[str] = set()
    for p in record_index_files(store_dir):
        named.update(pq.read_table(p, columns=["part"]).column("part").to_pylist())
    return named


def recover_records(store_dir: Path | str) -> int:
    """Finish or roll back an interrupted record compaction; return the parts rolled back.

    Parts no index names are removed (their runs' per-run files are all still there);
    per-run files whose bytes the newest entry of their run holds, in a part that
    verifies, are removed.
    """
    store_dir = Path(store_dir)
    pdir = record_parts_dir(store_dir)
    if not pdir.is_dir():
        return 0
    clean_temp_files(pdir)
    clean_temp_files(record_index_dir(store_dir))
    named = _named_parts(store_dir)
    rolled = 0
    for p in sorted(pdir.glob("part-*.parquet")):
        if p.name not in named:
            p.unlink()
            rolled += 1
    if rolled:
        fsync_dir(pdir)
    index = load_record_index(store_dir)
    left = [p.stem for p in record_files(store_dir, compacted=False) if p.stem in index]
    _remove_sources(
        store_dir, [index[r] for r in left if entry_problem(store_dir, index[r]) is None]
    )
    return rolled


__all__ = [
    "RECORD_PART_MAX_RUNS",
    "RECORD_STATUSES",
    "RecordCompactResult",
    "compact_records",
    "recover_records",
]
