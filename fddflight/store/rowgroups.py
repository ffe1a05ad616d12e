"""Parquet row groups copied between files as they are, without decoding them.

A compacted part (``fddflight.store.compact``) is the row groups of its runs' per-run
files, one after another, and a footer that lists them. Every per-run file has one row
group in the part's layout (``run_id``, the key columns, the plant's columns;
``fddflight.store.traces``), so its column chunks are the part's bytes already: they
are copied, and only the footer is written anew, with each chunk's offsets moved to
where it now lies. Decoding and encoding each run again cost 5.5 ms a 60 s run of the
parent's CPU; a copy costs about 0.4 ms.

The footer is Parquet's Thrift ``FileMetaData``, read and written with fastparquet's
codec (``fastparquet.cencoding``: no other well-kept Python library writes one).
Fields that codec does not know (newer optional ones, such as size statistics) are
left out of the part's footer; nothing fddflight or a reader needs is among them
(tested against pyarrow, pandas and DuckDB in ``tests/test_compact.py``).

A file that does not fit (written before the key columns, with a page index or a bloom
filter, or by a writer whose schema elements differ) is re-encoded into the part's
layout by :func:`fddflight.store.traces.trace_bytes` first: the copy is then of that.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, BinaryIO

import pyarrow as pa

with warnings.catch_warnings():  # fastparquet asks pandas for an option pandas 3 deprecates
    warnings.simplefilter("ignore", DeprecationWarning)
    from fastparquet import cencoding

MAGIC = b"PAR1"
ARROW_SCHEMA_KEY = b"ARROW:schema"

__all__ = ["Layout", "RowGroupSource", "empty_file_of", "layout_of", "source_of", "write_part"]


def _footer(data: bytes | memoryview) -> tuple[Any, int]:
    """(parsed ``FileMetaData``, offset of its first byte) of a whole Parquet file."""
    if len(data) < 12 or bytes(data[:4]) != MAGIC or bytes(data[-4:]) != MAGIC:
        raise ValueError("not a Parquet file (no PAR1 magic at both ends)")
    n = int.from_bytes(data[-8:-4], "little")
    start = len(data) - 8 - n
    if start < 4:
        raise ValueError("not a Parquet file (footer length out of range)")
    return cencoding.from_buffer(bytes(data[start : len(data) - 8]), "FileMetaData"), start


def _schema_bytes(meta: Any) -> bytes:
    return b"".join(element.to_bytes() for element in meta.schema)


@dataclass(frozen=True)
class Layout:
    """What a part's footer takes from an empty file of its schema (written by
    ``trace_bytes``): the schema elements, and the Arrow schema without any run's
    metadata."""

    meta: Any
    schema: bytes
    names: list[str]


def _names(meta: Any) -> list[str]:
    return [element.name for element in meta.schema]


def layout_of(empty_file: bytes) -> Layout:
    """The :class:`Layout` of a part from an empty Parquet file of its Arrow schema."""
    meta, _ = _footer(empty_file)
    return Layout(meta, _schema_bytes(meta), _names(meta))


@dataclass(frozen=True)
class RowGroupSource:
    """One single-row-group Parquet file, ready to be copied into a part."""

    data: bytes
    meta: Any  # its FileMetaData
    body_end: int  # first byte of its footer: the row group is data[4:body_end]
    #: the file's key-value metadata but the Arrow schema (what a reader of the run sees)
    metadata: dict[str, str]


def source_of(data: bytes, layout: Layout) -> RowGroupSource | None:
    """``data`` as a :class:`RowGroupSource` in ``layout``, or None when it does not fit
    (other schema elements, several row groups, a page index, a bloom filter).

    ``data``'s columns must have the types of ``layout``'s where they have its names
    (compaction groups its runs so): then only a file from another writer has its
    schema elements compared.
    """
    meta, body_end = _footer(data)
    if len(meta.row_groups) != 1 or _names(meta) != layout.names:
        return None
    # the caller groups runs by the part's Arrow schema, so the same columns are the same
    # types: the same writer (its version is in created_by) gives them the layout's schema
    # elements; another one's are compared
    if meta.created_by != layout.meta.created_by and _schema_bytes(meta) != layout.schema:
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
    layout's with the row groups' offsets moved by where each now starts."""
    sink.write(MAGIC)
    pos = len(MAGIC)
    groups = []
    rows = 0
    for src in sources:
        (group,) = src.meta.row_groups
        shift = pos - len(MAGIC)  # the file's row group started at byte 4 too
        sink.write(memoryview(src.data)[len(MAGIC) : src.body_end])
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
        if group.ordinal is not None:
            group.ordinal = len(groups)
        groups.append(group)
        rows += group.num_rows
    meta = layout.meta
    meta.row_groups = groups
    meta.num_rows = rows
    footer = meta.to_bytes()
    sink.write(footer)
    sink.write(len(footer).to_bytes(4, "little"))
    sink.write(MAGIC)
    meta.row_groups = []
    meta.num_rows = 0
    return len(groups)


def empty_file_of(schema: pa.Schema, encode: Any) -> bytes:
    """``encode`` (the per-run writer) of no rows of ``schema`` without its metadata."""
    return encode(schema.remove_metadata().empty_table()).to_pybytes()
