"""Parquet row groups copied between files as they are, without decoding them.

A compacted part (``fddflight.store.compact``) is the row groups of its runs' per-run
files, one after another, and a footer that lists them. Every per-run file has one row
group in the part's layout (``run_id``, the key columns, the plant's columns;
``fddflight.store.traces``), so its column chunks are the part's bytes already: they
are copied, and only the footer is written anew, with each chunk's offsets moved to
where it now lies. On 156 real 60 s runs the whole compaction took a quarter to a fifth
of the time it took to decode and encode every run (``docs/store.md``).

The footer is Parquet's Thrift ``FileMetaData``, read and written with fastparquet's
codec (``fastparquet.cencoding``: no other well-kept Python library writes one). That
codec writes only the field ids it knows (size and geospatial statistics are left out)
and widens 8- and 16-bit fields, so :func:`layout_of` refuses a schema whose footer does
not read back, through pyarrow, as the Parquet and Arrow schemas it was made from (the
caller then writes that part with pyarrow); for the float, bool and string columns of a
trace nothing a reader needs is lost (tested against pyarrow's own metadata, pandas and
DuckDB in ``tests/test_compact.py``).

A file that does not fit (written before the key columns, by another writer, with a
page index or a bloom filter) is re-encoded into the part's layout first by the caller.
"""

from __future__ import annotations

import threading
import warnings
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from functools import cache
from typing import Any, BinaryIO

import pyarrow as pa
import pyarrow.parquet as pq

MAGIC = b"PAR1"
ARROW_SCHEMA_KEY = b"ARROW:schema"

__all__ = ["Layout", "RowGroupSource", "empty_file_of", "layout_of", "source_of", "write_part"]


_CODEC_LOCK = threading.Lock()


@cache
def _codec() -> Any:
    """fastparquet's Thrift codec, imported on first use (it imports pandas), by one
    thread at a time (parts are written by several)."""
    with _CODEC_LOCK, warnings.catch_warnings():  # it asks pandas for a deprecated option
        warnings.simplefilter("ignore", DeprecationWarning)
        from fastparquet import cencoding
    return cencoding


def _footer(data: bytes | memoryview) -> tuple[Any, int]:
    """(parsed ``FileMetaData``, offset of its first byte) of a whole Parquet file."""
    if len(data) < 12 or bytes(data[:4]) != MAGIC or bytes(data[-4:]) != MAGIC:
        raise ValueError("not a Parquet file (no PAR1 magic at both ends)")
    n = int.from_bytes(data[-8:-4], "little")
    start = len(data) - 8 - n
    if start < 4:
        raise ValueError("not a Parquet file (footer length out of range)")
    return _codec().from_buffer(bytes(data[start : len(data) - 8]), "FileMetaData"), start


@dataclass(frozen=True)
class Layout:
    """A part's footer before its row groups: what an empty file of the part's Arrow
    schema (written by the per-run writer) holds: the schema elements, the writer, and
    the Arrow schema without any run's metadata."""

    meta: Any


def layout_of(empty_file: bytes) -> Layout:
    """The :class:`Layout` of a part from an empty Parquet file of its Arrow schema.

    Raises
    ------
    ValueError
        The codec cannot write this schema's footer faithfully: it does not read back
        through pyarrow as the file's own Parquet and Arrow schemas (the codec widens
        8- and 16-bit Thrift fields, so e.g. an int8 column's footer does not parse).
    """
    meta, _ = _footer(empty_file)
    layout = Layout(meta)
    sink = pa.BufferOutputStream()
    write_part(sink, layout, ())
    want = pq.ParquetFile(pa.BufferReader(empty_file))
    try:
        got = pq.ParquetFile(pa.BufferReader(sink.getvalue()))
        same = got.schema.equals(want.schema) and got.schema_arrow.equals(
            want.schema_arrow, check_metadata=True
        )
    except (OSError, pa.ArrowException):
        same = False
    if not same:
        raise ValueError(f"the footer codec cannot write a part of {want.schema_arrow}")
    return layout


@dataclass(frozen=True)
class RowGroupSource:
    """One single-row-group Parquet file, ready to be copied into a part."""

    data: bytes
    meta: Any  # its FileMetaData
    body_end: int  # first byte of its footer: the row group is data[4:body_end]
    #: the file's key-value metadata but the Arrow schema (what a reader of the run sees)
    metadata: dict[str, str]

    @property
    def body(self) -> memoryview:
        """The row group's bytes (every column chunk), as they go into the part."""
        return memoryview(self.data)[len(MAGIC) : self.body_end]

    def constant(self, column: str) -> tuple[bool, bytes | None]:
        """Whether ``column`` holds one value on every row, by its statistics, and that
        value (None: null on every row); ``(False, None)`` when the statistics do not say.
        """
        (group,) = self.meta.row_groups
        for chunk in group.columns:
            md = chunk.meta_data
            if md.path_in_schema != [column]:
                continue
            stats = md.statistics
            if stats is None or stats.null_count is None:
                return False, None
            if stats.null_count == group.num_rows:
                return True, None
            if stats.null_count == 0 and stats.min_value is not None:
                return stats.min_value == stats.max_value, stats.min_value
        return False, None


def source_of(data: bytes, layout: Layout) -> RowGroupSource | None:
    """``data`` as a :class:`RowGroupSource` in ``layout``, or None when it does not fit:
    another writer (``created_by``), other schema elements, several row groups, a page
    index, a bloom filter."""
    meta, body_end = _footer(data)
    if (
        len(meta.row_groups) != 1
        or meta.created_by != layout.meta.created_by
        or meta.schema != layout.meta.schema
    ):
        return None
    for chunk in meta.row_groups[0].columns:
        md = chunk.meta_data
        if (
            chunk.file_path is not None
            or chunk.column_index_offset is not None
            or chunk.offset_index_offset is not None
            or md.bloom_filter_offset is not None
            or md.index_page_offset is not None
        ):
            return None
    kv = {
        item.key.decode(): item.value.decode()
        for item in meta.key_value_metadata or ()
        if item.key != ARROW_SCHEMA_KEY
    }
    return RowGroupSource(data, meta, body_end, kv)


def write_part(sink: BinaryIO, layout: Layout, sources: Iterable[RowGroupSource]) -> int:
    """Write a Parquet file of the sources' row groups, in order, to ``sink``; return
    the row groups written. Each source's column chunks are copied byte for byte (page
    headers, CRC-32 page checksums and statistics with them); the footer is the
    layout's with the row groups' offsets moved by where each now starts. The sources'
    parsed footers are changed in place (each is used once)."""
    sink.write(MAGIC)
    pos = len(MAGIC)
    groups = []
    rows = 0
    for src in sources:
        (group,) = src.meta.row_groups
        shift = pos - len(MAGIC)  # the file's row group started at byte 4 too
        sink.write(src.body)
        pos += src.body_end - len(MAGIC)
        for chunk in group.columns:
            md = chunk.meta_data
            md.data_page_offset += shift
            if md.dictionary_page_offset is not None:
                md.dictionary_page_offset += shift
            if chunk.file_offset:
                chunk.file_offset += shift
        if group.file_offset is not None:
            group.file_offset += shift
        group.ordinal = None  # only for encrypted files; the codec would widen its i16
        groups.append(group)
        rows += group.num_rows
    meta = layout.meta
    try:
        meta.row_groups, meta.num_rows = groups, rows
        footer = meta.to_bytes()
    finally:
        meta.row_groups, meta.num_rows = [], 0
    sink.write(footer)
    sink.write(len(footer).to_bytes(4, "little"))
    sink.write(MAGIC)
    return len(groups)


def empty_file_of(schema: pa.Schema, encode: Callable[[pa.Table], pa.Buffer]) -> bytes:
    """``encode`` (the per-run writer) of no rows of ``schema``, without its metadata."""
    return encode(schema.remove_metadata().empty_table()).to_pybytes()
