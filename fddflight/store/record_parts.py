"""Compacted records: the index of ``record_parts/`` and reading one record from a part.

``fddflight.store.compact_records`` writes the parts and their index (one of each per
compaction, a *generation*). A part ``record_parts/part-<gen>-<k>.parquet`` holds the
runs' record files as they were, byte for byte (column ``record``: the JSON text), one
row per run; the index ``record_parts/_index/<gen>.parquet`` names each run's part,
row, the checksum of its record's bytes and the part's size and checksum.

A compacted record is read through the same loader as a per-run file: a
:class:`CompactedRecord` is a location with the ``stem`` and ``read_bytes()`` that
:func:`fddflight.store.records.parse_record` uses, and ``read_bytes()`` gives exactly the
bytes the per-run file held (checked against the index: the part's size and checksum,
then the record's). ``record_files`` lists them beside the per-run files; a run with a
per-run file is never listed from a part (the per-run file wins, as for traces), and of
several generations holding a run the newest wins. See ``docs/store.md``.
"""

from __future__ import annotations

import os
import threading
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from fddflight.store._fs import folder_stamp, generation_order, location
from fddflight.store.integrity import digest

RECORD_PARTS_DIR = "record_parts"
INDEX_DIR = "_index"  # as in trace_parts/: dataset readers skip names starting with "_"
PART_SCHEMA = pa.schema([("run_id", pa.string()), ("status", pa.string()), ("record", pa.string())])
RECORD_INDEX_SCHEMA = pa.schema(
    [
        ("run_id", pa.string()),
        ("checksum", pa.string()),
        ("part", pa.string()),
        ("part_bytes", pa.int64()),
        ("part_checksum", pa.string()),
        ("row", pa.int64()),
    ]
)


@dataclass(frozen=True)
class RecordEntry:
    """Where one run's record is in a record part (a row of a record index)."""

    run_id: str
    #: ``xxh3_128:<hex>`` of the record file's bytes (the part's ``record`` text, UTF-8)
    checksum: str
    part: str
    part_bytes: int
    part_checksum: str
    row: int


class RecordPartDamaged(OSError):
    """A compacted record that cannot be read back intact (``str()``: one line why)."""


def record_parts_dir(store_dir: Path | str) -> Path:
    return Path(store_dir) / RECORD_PARTS_DIR


def record_index_dir(store_dir: Path | str) -> Path:
    return record_parts_dir(store_dir) / INDEX_DIR


def record_index_files(store_dir: Path | str) -> list[Path]:
    """The record index files, oldest generation first; none on an object store
    (compaction runs on local stores only: ``compact.compaction_enabled``)."""
    if not isinstance(location(store_dir), Path):
        return []
    d = record_index_dir(store_dir)
    if not d.is_dir():
        return []
    files = (p for p in d.iterdir() if p.suffix == ".parquet" and not p.name.startswith("."))
    return sorted(files, key=lambda p: generation_order(p.name))


_INDEX_CACHE: dict[str, tuple[tuple[Any, ...], dict[str, RecordEntry]]] = {}
#: parts whose texts stay in memory (the last used): a part holds at most
#: ``compact_records.RECORD_PART_MAX_RUNS`` runs of a few KB, so this bounds the cache at
#: some 50 MB whatever the store's size (docs/scale.md: 10^6 runs)
ROWS_CACHE_PARTS = 4
_ROWS_CACHE: OrderedDict[tuple[str, str], tuple[tuple[int, int], list[str]]] = OrderedDict()
_LOCK = threading.Lock()


def load_record_index(store_dir: Path | str) -> dict[str, RecordEntry]:
    """The newest entry of every compacted run, by run id.

    Cached per process while the index folder's files are the same
    (:func:`~fddflight.store._fs.folder_stamp`: it serves a lookup per run in
    ``find_record``).
    """
    if not isinstance(location(store_dir), Path):
        return {}
    d = record_index_dir(store_dir)
    key = folder_stamp(d, ".parquet")
    if key is None:
        return {}
    name = os.path.abspath(d)
    with _LOCK:
        hit = _INDEX_CACHE.get(name)
        if hit is not None and hit[0] == key:
            return hit[1]
    out: dict[str, RecordEntry] = {}
    for f in key:  # oldest first: a later generation's entry wins
        for row in pq.read_table(d / f[0]).to_pylist():
            out[row["run_id"]] = RecordEntry(**row)
    with _LOCK:
        _INDEX_CACHE[name] = (key, out)
    return out


def part_texts(store_dir: Path | str, part: str, size: int, checksum: str) -> list[str]:
    """The ``record`` column of a part, after checking its size and checksum.

    Read once per process and cached (:data:`ROWS_CACHE_PARTS` parts, the last used) while
    the file's size and mtime are unchanged: a verify of 10^5 compacted runs, in run-id
    order, reads each part about once, not once per run.

    Raises
    ------
    RecordPartDamaged
        One line naming the part: missing, another size, checksum or Parquet damaged.
    """
    path = record_parts_dir(store_dir) / part
    rel = f"{RECORD_PARTS_DIR}/{part}"
    try:
        st = path.stat()
    except FileNotFoundError:
        raise RecordPartDamaged(f"record part {rel} is missing") from None
    stamp = (st.st_size, st.st_mtime_ns)
    key = (os.path.abspath(path), checksum)
    with _LOCK:
        hit = _ROWS_CACHE.get(key)
        if hit is not None and hit[0] == stamp:
            _ROWS_CACHE.move_to_end(key)
            return hit[1]
    if st.st_size != size:
        raise RecordPartDamaged(f"record part {rel} has another size than its index says")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise RecordPartDamaged(f"record part {rel} unreadable ({exc.strerror or exc})") from None
    if digest(data) != checksum:
        raise RecordPartDamaged(f"record part {rel} does not match its checksum (corrupted)")
    try:
        pf = pq.ParquetFile(pa.BufferReader(data), page_checksum_verification=True)
        texts = pf.read(columns=["record"]).column("record").to_pylist()
    except (OSError, ValueError, pa.ArrowException) as exc:  # pragma: no cover - checksum first
        raise RecordPartDamaged(f"record part {rel} does not parse ({exc})") from None
    with _LOCK:
        _ROWS_CACHE[key] = (stamp, texts)
        _ROWS_CACHE.move_to_end(key)
        while len(_ROWS_CACHE) > ROWS_CACHE_PARTS:
            _ROWS_CACHE.popitem(last=False)
    return texts


def entry_bytes(store_dir: Path | str, e: RecordEntry) -> bytes:
    """The record file's bytes of entry ``e``, checked (:class:`RecordPartDamaged` if not)."""
    texts = part_texts(store_dir, e.part, e.part_bytes, e.part_checksum)
    if e.row >= len(texts) or texts[e.row] is None:
        raise RecordPartDamaged(f"record part {RECORD_PARTS_DIR}/{e.part} has no row {e.row}")
    data = texts[e.row].encode()
    if digest(data) != e.checksum:
        raise RecordPartDamaged(
            f"record part {RECORD_PARTS_DIR}/{e.part}: row {e.row} does not match its checksum"
        )
    return data


def entry_problem(store_dir: Path | str, e: RecordEntry) -> str | None:
    """Why the record of ``e`` cannot be read back intact (None: it can)."""
    try:
        entry_bytes(store_dir, e)
    except RecordPartDamaged as exc:
        return str(exc)
    return None


class CompactedRecord:
    """A run's record held in a record part, as a location the record loader reads.

    It has what :func:`~fddflight.store.records.parse_record` and the record listings use
    of a ``Path``: ``stem`` and ``name`` (those of ``runs/<run_id>.json``), ``exists()``
    and ``read_bytes()`` (the file's bytes, checked; :class:`RecordPartDamaged`, an
    ``OSError``, when the part is damaged). ``problem()`` says why it cannot be read.
    """

    __slots__ = ("entry", "store_dir")

    def __init__(self, store_dir: Path | str, entry: RecordEntry):
        self.store_dir = Path(store_dir)
        self.entry = entry

    @property
    def stem(self) -> str:
        return self.entry.run_id

    @property
    def name(self) -> str:
        return f"{self.entry.run_id}.json"

    def exists(self) -> bool:
        return True

    def read_bytes(self) -> bytes:
        return entry_bytes(self.store_dir, self.entry)

    def problem(self) -> str | None:
        return entry_problem(self.store_dir, self.entry)

    def __str__(self) -> str:
        return f"{record_parts_dir(self.store_dir) / self.entry.part}[{self.entry.run_id}]"

    def __repr__(self) -> str:
        return f"CompactedRecord({str(self)!r})"


def compacted_records(store_dir: Path | str) -> dict[str, CompactedRecord]:
    """Every run held in a record part (its newest entry), by run id."""
    return {rid: CompactedRecord(store_dir, e) for rid, e in load_record_index(store_dir).items()}


__all__ = [
    "INDEX_DIR",
    "PART_SCHEMA",
    "RECORD_INDEX_SCHEMA",
    "RECORD_PARTS_DIR",
    "CompactedRecord",
    "RecordEntry",
    "RecordPartDamaged",
    "compacted_records",
    "entry_bytes",
    "entry_problem",
    "load_record_index",
    "part_texts",
    "record_index_dir",
    "record_index_files",
    "record_parts_dir",
]
