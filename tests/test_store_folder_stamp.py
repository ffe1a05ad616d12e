"""The key of the compaction indexes' per-process caches (``store._fs.folder_stamp``).

A trace or record lookup checks it every time, so it must change with any change a
writer makes to an index folder, and cost one listing (tests/test_compact.py covers the
readers on real stores).
"""

from __future__ import annotations

import os

from fddflight.store._atomic import atomic_write_bytes
from fddflight.store._fs import folder_stamp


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
