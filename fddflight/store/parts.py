"""Compacted traces: the index of ``trace_parts/`` and reading one run from a part.

``fddflight.store.compact`` writes the parts and their index; this module finds a run's
entry (:func:`entry_for`: by the checksum its record names), reads the part's footer
(checked once per process, then cached) and the run's row group (checked on every read)
and gives the table the per-run file held (:func:`parse_entry`). See ``docs/store.md``.
"""

from __future__ import annotations

import json
import os
import threading
from collections import OrderedDict
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from fddflight.store._fs import folder_stamp, generation_order, location
from fddflight.store.integrity import CHECKSUM_KEY, digest
from fddflight.store.traces import KEY_COLUMNS

PARTS_DIR = "trace_parts"
INDEX_DIR = "_index"  # inside PARTS_DIR: dataset readers skip names starting with "_"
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
    #: the per-run file's key-value metadata as JSON; None in :func:`load_index`'s
    #: entries (see :func:`entry_metadata`)
    metadata: str | None


def parts_dir(store_dir: Path | str) -> Path:
    return Path(store_dir) / PARTS_DIR


def index_dir(store_dir: Path | str) -> Path:
    return parts_dir(store_dir) / INDEX_DIR


# --------------------------------------------------------------------------- the index


def index_files(store_dir: Path | str) -> list[Path]:
    """The index files of a store, oldest generation first; none on an object store
    (compaction runs on local stores only: ``compact.compaction_enabled``)."""
    if not isinstance(location(store_dir), Path):
        return []
    d = index_dir(store_dir)
    if not d.is_dir():
        return []
    files = (p for p in d.iterdir() if p.suffix == ".parquet" and not p.name.startswith("."))
    return sorted(files, key=lambda p: generation_order(p.name))


#: the index columns :func:`load_index` keeps in memory: all but the metadata, which is
#: a few KB a run and read only with a trace (a resume or a status of 10^6 runs would
#: otherwise hold a second copy of every run's inputs; docs/scale.md)
_LOCATION_COLUMNS = [f.name for f in INDEX_SCHEMA if f.name != "metadata"]


def _read_index_file(path: Path) -> list[Entry]:
    table = pq.read_table(path, columns=_LOCATION_COLUMNS)
    return [Entry(**row, metadata=None) for row in table.to_pylist()]


_CACHE: dict[str, tuple[tuple[Any, ...], dict[str, list[Entry]], dict[str, Path]]] = {}
#: how many runs' metadata stay in memory, those of the parts used last (3-5 KB a run:
#: about 100 MB): a read of one trace held the metadata of every run of the store (3-5 GB
#: at 10^6 runs)
META_CACHE_RUNS = 25_000
#: (index folder, file name, inode, size, mtime, part) -> {row group: metadata JSON}
_META_CACHE: OrderedDict[tuple[Any, ...], dict[int, str]] = OrderedDict()
_CACHE_LOCK = threading.Lock()
_META_LOAD_LOCK = threading.Lock()


def _index_key(store_dir: Path | str) -> tuple[list[Path], tuple[Any, ...], str]:
    if not isinstance(location(store_dir), Path):  # an object store: never compacted
        return [], (), str(store_dir)
    d = index_dir(store_dir)
    key = folder_stamp(d, ".parquet") or ()
    return [d / f[0] for f in key], key, os.path.abspath(d)


@dataclass(frozen=True)
class IndexView:
    """A store's compaction index as one listing of its index folder saw it
    (:func:`index_view`): what a read of many runs looks entries up in, so that the
    folder is listed once for the batch, not two or three times a run (a listing is
    several system calls, each a hand-over of the GIL between the reading threads).

    A view can be older than the folder: a reader that finds no entry in it, or one
    that cannot be read, asks :func:`index_view` again (:func:`fresher`).
    """

    store_dir: str
    key: tuple[Any, ...]
    files: tuple[Path, ...]
    name: str
    entries: dict[str, list[Entry]]
    #: part name -> the index file that names it
    part_files: dict[str, Path]

    def entry_for(self, run_id: str, record: Mapping[str, Any] | None) -> Entry | None:
        """The entry holding the trace ``record`` names (its checksum), or None; without
        a record (or a record without a checksum) the latest entry of the run."""
        entries = self.entries.get(run_id)
        if not entries:
            return None
        want = None if not record else record.get(CHECKSUM_KEY)
        if not want:
            return entries[-1] if not record else None
        return reader_entry(entries, want)

    def metadata(self, e: Entry) -> str:
        """The metadata JSON of entry ``e``, read with those of its part's other runs
        from the row groups of its index file that may hold that part (one a part since
        issue 13's ninth stop); those of the parts used last stay (:data:`META_CACHE_RUNS`;
        an entry's metadata never changes: index files are only added, part names are
        their generation's)."""
        if e.metadata is not None:
            return e.metadata
        path = self.part_files[e.part]
        # the index folder's absolute path and the file's name, inode, size and mtime: a
        # relative path, or a store restarted at the same path, must not meet old entries
        stamp = next(f for f in self.key if f[0] == path.name)
        key = (self.name, *stamp, e.part)
        with _CACHE_LOCK:
            hit = _META_CACHE.get(key)
            if hit is not None:
                _META_CACHE.move_to_end(key)
        if hit is None:
            with _META_LOAD_LOCK:  # one reader reads; the batch's other threads wait for it
                with _CACHE_LOCK:
                    hit = _META_CACHE.get(key)
                if hit is None:
                    read = _part_metadata(path, e.part)  # each part of the row groups read
                    hit = read.pop(e.part, None)
                    if hit is None:  # not cached: a later index may be read again
                        raise OSError(f"index {path.name} holds no run of part {e.part}")
                    with _CACHE_LOCK:
                        for part, rows in read.items():  # an index written before: many
                            _META_CACHE.setdefault((*key[:-1], part), rows)
                        _META_CACHE[key] = hit
                        _META_CACHE.move_to_end(key)
                        held = sum(len(rows) for rows in _META_CACHE.values())
                        while held > META_CACHE_RUNS and len(_META_CACHE) > 1:
                            held -= len(_META_CACHE.popitem(last=False)[1])
        if e.row_group not in hit:
            raise OSError(
                f"index {path.name} holds no run of part {e.part}, row group {e.row_group}"
            )
        return hit[e.row_group]

    def fresher(self) -> IndexView | None:
        """The index as the folder holds it now, when that differs from this view."""
        now = index_view(self.store_dir)
        return None if now.key == self.key else now


def index_view(store_dir: Path | str) -> IndexView:
    """The store's index as its folder is now (one listing,
    :func:`~fddflight.store._fs.folder_stamp`); its entries read once per process while
    the folder's files are unchanged, without the runs' metadata (:meth:`IndexView.metadata`)."""
    files, key, name = _index_key(store_dir)
    with _CACHE_LOCK:
        hit = _CACHE.get(name)
    if hit is None or hit[0] != key:
        out: dict[str, list[Entry]] = {}
        where: dict[str, Path] = {}
        for p in files:
            for e in _read_index_file(p):
                out.setdefault(e.run_id, []).append(e)
                where.setdefault(e.part, p)
        hit = (key, out, where)
        with _CACHE_LOCK:
            _CACHE[name] = hit
    return IndexView(str(store_dir), key, tuple(files), name, hit[1], hit[2])


def _part_metadata(path: Path, part: str) -> dict[str, dict[int, str]]:
    """part -> {row group: metadata JSON} of the runs in the row groups of the index file
    ``path`` whose ``part`` statistics may hold ``part`` (only those are read)."""
    pf = pq.ParquetFile(path)
    col = pf.schema_arrow.get_field_index("part")
    out: dict[str, dict[int, str]] = {}
    for i in range(pf.metadata.num_row_groups):
        stats = pf.metadata.row_group(i).column(col).statistics
        if stats is not None and stats.has_min_max and not stats.min <= part <= stats.max:
            continue
        t = pf.read_row_group(i, columns=["part", "row_group", "metadata"]).to_pydict()
        for p, rg, meta in zip(t["part"], t["row_group"], t["metadata"], strict=True):
            out.setdefault(p, {})[rg] = meta
    return out


def load_index(store_dir: Path | str) -> dict[str, list[Entry]]:
    """Every index entry of a store by run id (later generations last), without the runs'
    metadata (:func:`entry_metadata`); cached per process while the index folder's
    files are unchanged (:func:`~fddflight.store._fs.folder_stamp`)."""
    return index_view(store_dir).entries


def entry_metadata(store_dir: Path | str, e: Entry) -> str:
    """The metadata JSON of entry ``e`` (:meth:`IndexView.metadata`)."""
    return e.metadata if e.metadata is not None else index_view(store_dir).metadata(e)


def entry_for(store_dir: Path | str, run_id: str, record: Mapping[str, Any] | None) -> Entry | None:
    """The index entry holding the trace ``record`` names (:meth:`IndexView.entry_for`)."""
    return index_view(store_dir).entry_for(run_id, record)


def reader_entry(entries: Iterable[Entry], checksum: str) -> Entry | None:
    """Of a run's ``entries``, the one a reader takes for the trace of ``checksum``: the
    newest part holding it (compacted again after an older part was damaged), or None.
    The one rule for every reader, and for what compaction may remove."""
    held = [e for e in entries if e.source_checksum == checksum]
    return max(held, key=lambda e: generation_order(e.part)) if held else None


def compacted_metadata(store_dir: Path | str, run_id: str) -> dict[str, Any]:
    """The run's trace metadata (as ``trace_metadata`` gives it) from its latest entry."""
    from fddflight.store.traces import metadata_of

    entry = entry_for(store_dir, run_id, None)
    if entry is None:
        return {}
    meta = json.loads(entry_metadata(store_dir, entry))
    return metadata_of({k.encode(): v.encode() for k, v in meta.items()})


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
_FOOTER_DAMAGED = "part {part}: footer does not match its checksum (corrupted on disk)"


def _footer_problem(path: Path, e: Entry) -> str | None:
    """Why the footer of the part at ``path`` does not match the index (None: it does)."""
    try:
        with open(path, "rb") as f:
            if os.fstat(f.fileno()).st_size != e.part_bytes:
                return f"part {e.part} has another size than its index says"
            f.seek(e.footer_offset)
            footer = f.read(e.footer_length)
    except FileNotFoundError:
        return f"is missing (its part {e.part} is gone)"
    except OSError as exc:
        return f"part {e.part} unreadable ({exc.strerror or exc})"
    return None if digest(footer) == e.footer_checksum else _FOOTER_DAMAGED.format(part=e.part)


class Scan:
    """What the checks of one scan of many runs share: each part's footer checked once
    (``footers``: (part path, footer checksum) -> its problem or None; a footer, 1-3 MB
    for 1000 runs, was read and hashed again for each of its runs) and one view of each
    store's index (:meth:`view`; the index folder was listed again for each run)."""

    def __init__(self) -> None:
        self.footers: dict[tuple[str, str], str | None] = {}
        self.views: dict[str, IndexView] = {}
        self.lock = threading.Lock()

    def view(self, store_dir: Path | str) -> IndexView:
        """The index of ``store_dir`` as this scan first saw it (:func:`index_view`)."""
        with self.lock:  # the scan's threads list the folder once between them
            hit = self.views.get(str(store_dir))
            if hit is None:
                hit = self.views[str(store_dir)] = index_view(store_dir)
            return hit


def read_entry_bytes(
    store_dir: Path | str, e: Entry, *, cached: bool = True, scan: Scan | None = None
) -> tuple[pq.FileMetaData | None, bytes] | str:
    """(part footer, row group bytes) of an entry, checked against the index, or why not.

    A part's footer is read, checked and parsed once per process (then cached by its
    checksum); ``cached=False`` reads and checks it again (and does not parse it), but
    only once per :class:`Scan`.
    """
    path = parts_dir(store_dir) / e.part
    key = (os.path.abspath(path), e.footer_checksum)
    meta = _FOOTERS.get(key) if cached else None
    check_footer = meta is None
    if check_footer and scan is not None:
        with scan.lock:  # the first check of a part in this scan, by one thread only
            if key not in scan.footers:
                scan.footers[key] = _footer_problem(path, e)
        problem = scan.footers[key]
        if problem is not None:  # this scan found the part's footer damaged
            return problem
        check_footer = False
    try:
        with open(path, "rb") as f:
            if os.fstat(f.fileno()).st_size != e.part_bytes:
                return f"part {e.part} has another size than its index says"
            if check_footer:
                f.seek(e.footer_offset)
                footer = f.read(e.footer_length)
            f.seek(e.range_offset)
            body = f.read(e.range_length)
    except FileNotFoundError:
        return f"is missing (its part {e.part} is gone)"
    except OSError as exc:
        return f"part {e.part} unreadable ({exc.strerror or exc})"
    if check_footer:
        if digest(footer) != e.footer_checksum:
            return _FOOTER_DAMAGED.format(part=e.part)
        if cached:
            src = _Ranges(e.part_bytes, [(e.footer_offset, footer)])
            meta = _FOOTERS[key] = pq.read_metadata(pa.PythonFile(src, mode="r"))
    if digest(body) != e.range_checksum:
        return f"part {e.part}: row group {e.row_group} does not match its checksum"
    return meta, body


def parse_entry(
    e: Entry, meta: pq.FileMetaData, body: bytes, columns: list[str] | None, metadata: str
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
    meta_kv = {k.encode(): v.encode() for k, v in json.loads(metadata).items()}
    return table.replace_schema_metadata(meta_kv)


def entry_problem(store_dir: Path | str, e: Entry, scan: Scan | None = None) -> str | None:
    """Why the run of ``e`` cannot be read from its part (None: its bytes are intact).

    Reads the part's footer (once per ``scan``, see :func:`read_entry_bytes`) and the
    run's row group from disk and checks both against the index: what every read checks
    (a read caches the footer once checked).
    """
    got = read_entry_bytes(store_dir, e, cached=False, scan=scan)
    return got if isinstance(got, str) else None


def compacted_problem(
    store_dir: Path | str, run_id: str, record: Mapping[str, Any], scan: Scan | None = None
) -> str | None:
    """Why the compacted trace ``record`` names is not intact (None: it is); in a
    :class:`Scan`, looked up in its view of the index, asked again where that view is
    older than the index and finds no intact entry."""
    view = index_view(store_dir) if scan is None else scan.view(store_dir)
    while True:
        entry = view.entry_for(run_id, record)
        problem = "is missing" if entry is None else entry_problem(store_dir, entry, scan)
        fresh = None if problem is None or scan is None else view.fresher()
        if fresh is None:
            return problem
        with scan.lock:  # the rest of the scan looks up in the newer view
            scan.views[str(store_dir)] = view = fresh


__all__ = [
    "INDEX_DIR",
    "INDEX_SCHEMA",
    "KEY_COLUMNS",
    "META_CACHE_RUNS",
    "PARTS_DIR",
    "Entry",
    "Scan",
    "IndexView",
    "compacted_metadata",
    "entry_metadata",
    "compacted_problem",
    "entry_for",
    "reader_entry",
    "entry_problem",
    "index_dir",
    "index_files",
    "index_view",
    "load_index",
    "parse_entry",
    "parts_dir",
    "read_entry_bytes",
]
