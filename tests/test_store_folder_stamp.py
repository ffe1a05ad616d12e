"""The key of the compaction indexes' per-process caches (``store._fs.folder_stamp``).

A trace or record lookup checks it every time, so it must change with any change a
writer makes to an index folder, and cost one listing (tests/test_compact.py covers the
readers on real stores).
"""

from __future__ import annotations

import os
from dataclasses import asdict

import pyarrow as pa
import pyarrow.parquet as pq

from fddflight.store._atomic import atomic_write_bytes
from fddflight.store._fs import folder_stamp, generation_order
from fddflight.store.parts import Entry, index_dir, index_files, reader_entry
from fddflight.store.record_parts import (
    RecordEntry,
    load_record_index,
    record_index_dir,
    record_index_files,
)


def test_a_missing_folder_has_no_stamp_and_an_empty_one_an_empty_stamp(tmp_path):
    assert folder_stamp(tmp_path / "nope", ".parquet") is None
    assert folder_stamp(tmp_path, ".parquet") == ()
    (tmp_path / "x.txt").write_bytes(b"")  # a file where the folder should be
    assert folder_stamp(tmp_path / "x.txt", ".parquet") is None


def test_the_stamp_names_the_suffix_files_by_name_without_dot_names(tmp_path):
    for name in ("00002.parquet", "00001.parquet", ".tmp.00003.parquet", "notes.txt"):
        (tmp_path / name).write_bytes(b"x")
    assert [f[0] for f in folder_stamp(tmp_path, ".parquet")] == ["00001.parquet", "00002.parquet"]


def test_a_file_replaced_by_one_of_the_same_size_and_mtime_changes_the_stamp(tmp_path):
    # an atomic rewrite (a new inode renamed over the old) of equal size within one tick
    # of the file-system clock: the inode tells it apart
    path = tmp_path / "00001.parquet"
    atomic_write_bytes(path, b"a" * 64)
    before = folder_stamp(tmp_path, ".parquet")
    st = path.stat()
    atomic_write_bytes(path, b"b" * 64)
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
    after = folder_stamp(tmp_path, ".parquet")
    assert after[0][2:] == before[0][2:]  # same size and mtime
    assert after != before


def test_a_new_generation_or_a_removed_one_changes_the_stamp(tmp_path):
    atomic_write_bytes(tmp_path / "00001.parquet", b"a")
    one = folder_stamp(tmp_path, ".parquet")
    atomic_write_bytes(tmp_path / "00002.parquet", b"a")
    two = folder_stamp(tmp_path, ".parquet")
    (tmp_path / "00001.parquet").unlink()
    assert len({one, two, folder_stamp(tmp_path, ".parquet")}) == 3


# ---------------------------------------------------------------- generation order


def _entry(part: str, checksum: str = "xxh3_128:aa") -> Entry:
    return Entry("run", checksum, part, 1, "c", 0, 1, 0, 1, "c", 0, 1, "c", None)


def test_regression_generation_100000_sorted_before_99999_as_text(tmp_path):
    # the names are zero-padded to 5 digits: as text "100000" < "99999", and the index
    # of an older generation would have won over a newer one's
    names = ["00002.parquet", "100000.parquet", "99999.parquet", "00010.parquet"]
    for name in names:
        (tmp_path / name).write_bytes(b"x")
    order = ["00002.parquet", "00010.parquet", "99999.parquet", "100000.parquet"]
    assert [f[0] for f in folder_stamp(tmp_path, ".parquet")] == order
    assert sorted(names, key=generation_order) == order
    parts = ["part-99999-0002.parquet", "part-100000-0001.parquet", "part-99999-0010.parquet"]
    assert max(parts, key=generation_order) == "part-100000-0001.parquet"
    assert reader_entry([_entry(p) for p in parts], "xxh3_128:aa").part == parts[1]
    assert reader_entry([_entry(p) for p in parts], "xxh3_128:bb") is None


def test_regression_the_record_index_of_generation_100000_wins_over_99999(tmp_path):
    # a run compacted again in generation 100000 (its older part damaged): readers and
    # index_files must take the newer entry, as they do below that generation
    d = record_index_dir(tmp_path)
    d.mkdir(parents=True)
    for gen in (99999, 100000):
        row = RecordEntry("run", f"xxh3_128:{gen}", f"part-{gen:05d}-0001.parquet", 1, "c", 0)
        pq.write_table(pa.Table.from_pylist([asdict(row)]), d / f"{gen:05d}.parquet")
    assert [p.name for p in record_index_files(tmp_path)] == ["99999.parquet", "100000.parquet"]
    assert load_record_index(tmp_path)["run"].part == "part-100000-0001.parquet"
    tdir = index_dir(tmp_path)
    tdir.mkdir(parents=True)
    for name in ("99999.parquet", "100000.parquet"):
        (tdir / name).write_bytes(b"x")
    assert [p.name for p in index_files(tmp_path)] == ["99999.parquet", "100000.parquet"]
