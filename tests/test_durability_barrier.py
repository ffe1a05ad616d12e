"""Which writes are fsync'd: a run's per-run files are not, what names them waits.

``docs/store.md`` ("Durability"): a run's trace and record are renamed into place
without fsync; parts and indexes are fsync'd, and ``runs.parquet`` and a stage's stamp
are written only after a ``syncfs`` of the store's filesystem, so that after a power
loss no durable summary names a run whose files were lost.
"""

from __future__ import annotations

import errno
import os
from pathlib import Path

import pytest
from _campaign_common import write_scenario

import fddflight.store._atomic as atomic
from fddflight.campaign import uptodate
from fddflight.cli import main
from fddflight.execution.expand import expand
from fddflight.execution.worker import execute_run
from fddflight.scenario import load_scenario
from fddflight.store import Store, WritebackFailed


@pytest.fixture
def events(monkeypatch):
    """Each fsync'd path and each filesystem sync, in order, in this process."""
    seen: list[tuple[str, str]] = []
    real_fsync, real_sync = os.fsync, atomic.sync_filesystem

    def fsync(fd):
        seen.append(("fsync", os.readlink(f"/proc/self/fd/{fd}")))
        return real_fsync(fd)

    def sync_filesystem(path, what=""):
        seen.append(("syncfs", str(path)))
        return real_sync(path, what)

    monkeypatch.setattr(atomic.os, "fsync", fsync)
    monkeypatch.setattr(atomic, "sync_filesystem", sync_filesystem)
    import fddflight.store as store_pkg
    import fddflight.store.store as store_module

    monkeypatch.setattr(store_module, "sync_filesystem", sync_filesystem)
    monkeypatch.setattr(store_pkg, "sync_filesystem", sync_filesystem)
    return seen


def test_a_runs_files_are_renamed_without_fsync_and_what_names_them_waits(tmp_path, events):
    if not Path("/proc/self/fd").is_dir():
        pytest.skip("needs /proc to name an fsync'd descriptor")
    scenario = load_scenario(write_scenario(tmp_path))
    runs = list(expand(scenario))[:3]
    store = Store.open_for(tmp_path / "s", name="mini", scenario={}, scenario_hash="h")
    store.write_run_ids([r.run_id for r in runs])
    events.clear()
    for run in runs:  # what a worker does for each run
        assert execute_run(run, scenario.fdd, store.root)["status"] == "ok"
    assert events == []  # neither the traces, the records nor their folders
    store.compact()
    store.consolidate()
    uptodate.write_stamp(store.root, "tune", {"x": "y"})
    synced = [p for kind, p in events if kind == "fsync"]
    for folder in ("trace_parts", "record_parts"):
        assert any(f"/{folder}/.part-" in p for p in synced), folder  # its temporary name
        assert any(f"/{folder}/_index/." in p for p in synced), folder
    assert not any("/traces/" in p or "/runs/" in p for p in synced)
    # runs.parquet and the stamp come each after a sync of the store's filesystem
    order = [kind if kind == "syncfs" else Path(p).name for kind, p in events]
    runs_parquet = next(i for i, n in enumerate(order) if n.startswith(".runs.parquet"))
    stamp = next(i for i, n in enumerate(order) if n.startswith(f".{uptodate.STAMP_FILE}"))
    assert "syncfs" in order[:runs_parquet] and "syncfs" in order[runs_parquet:stamp]


def test_sync_filesystem_flushes_a_folder_and_ignores_what_is_not_one(tmp_path):
    (tmp_path / "f").write_bytes(b"x")
    atomic.sync_filesystem(tmp_path)  # syncfs(2), or os.sync where there is none
    atomic.sync_filesystem(tmp_path / "missing")  # no such folder: nothing to do
    atomic.sync_filesystem("s3://bucket/prefix")  # not local: PUTs are durable
    assert (tmp_path / "f").read_bytes() == b"x"


@pytest.mark.parametrize("code", [errno.EIO, errno.ENOSPC, errno.EDQUOT, errno.ESTALE])
def test_a_failed_write_back_stops_before_the_durable_file(tmp_path, monkeypatch, code):
    # syncfs(2) reports the pages it could not write (Linux >= 5.8): the barrier raises,
    # and the file that would name those runs is not written
    monkeypatch.setattr(atomic, "_syncfs", lambda fd: code)
    with pytest.raises(WritebackFailed) as caught:
        atomic.sync_filesystem(tmp_path, "runs.parquet")
    assert caught.value.errno == code and caught.value.stop_execution
    assert str(tmp_path) in str(caught.value) and "runs.parquet" in str(caught.value)
    assert len(str(caught.value).splitlines()) == 1


@pytest.mark.parametrize("code", [errno.ENOSYS, errno.EINVAL, errno.EBADF, errno.EOPNOTSUPP])
def test_without_a_usable_syncfs_every_filesystem_is_synced(tmp_path, monkeypatch, code):
    synced: list[int] = []
    monkeypatch.setattr(atomic, "_syncfs", lambda fd: code)
    monkeypatch.setattr(atomic.os, "sync", lambda: synced.append(1))
    atomic.sync_filesystem(tmp_path)
    assert synced == [1]


def test_the_real_syncfs_gives_its_errno():
    if atomic._syncfs is None:
        pytest.skip("no syncfs(2) here")
    assert atomic._syncfs(-1) == errno.EBADF  # the ctypes errno, read in this thread


def test_a_watched_folder_is_synced_through_the_descriptor_opened_first(tmp_path, monkeypatch):
    # Linux reports a write-back error to a descriptor opened later only if no other
    # syncfs has seen it: the store's lock holds one from the start, and every barrier
    # of the campaign uses it; the last use closes it
    fds: list[int] = []
    closed: list[int] = []
    real_close = os.close
    monkeypatch.setattr(atomic, "_syncfs", lambda fd: fds.append(fd) or 0)
    monkeypatch.setattr(atomic.os, "close", lambda fd: closed.append(fd) or real_close(fd))
    with atomic.watched(tmp_path):
        with atomic.watched(tmp_path):  # nested: the same descriptor
            atomic.sync_filesystem(tmp_path)
        atomic.sync_filesystem(str(tmp_path))
        held = atomic._WATCHED[os.path.abspath(tmp_path)]
    assert fds == [held, held] and os.path.abspath(tmp_path) not in atomic._WATCHED
    assert closed.count(held) == 1  # closed once, by the outer use
    store = Store.open_for(tmp_path / "s", name="mini", scenario={}, scenario_hash="h")
    with store.locked():
        assert os.path.abspath(store.root) in atomic._WATCHED


def test_a_campaign_whose_write_back_fails_ends_in_one_line_and_resumes(
    tmp_path, monkeypatch, capsys
):
    scenario, out = write_scenario(tmp_path), tmp_path / "out"
    monkeypatch.setattr(atomic, "_syncfs", lambda fd: errno.EIO)
    code = main(["campaign", "run", str(scenario), "--out", str(out), "--jobs", "1", "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 3 and len(err) == 1, err
    assert str(out) in err[0] and "failed to write back" in err[0] and "rerun" in err[0]
    assert not (out / "runs.parquet").exists()  # no summary names the unsynced runs
    monkeypatch.undo()
    code = main(["campaign", "run", str(scenario), "--out", str(out), "--jobs", "1", "--quiet"])
    assert code == 0 and Store.open(out).status().complete


def test_regression_a_stamps_write_back_error_became_a_full_disk_of_folder_dot(tmp_path):
    # a stage's stamp that fails its write-back with ENOSPC reached the user as
    # ``DiskFull(".")`` ("no space ... free now", no remount advice): it stays itself
    from fddflight.campaign.runner import _stop_on
    from fddflight.store.integrity import as_disk_full, disk_errors

    exc = WritebackFailed(str(tmp_path), errno.ENOSPC, "the tune stage's stamp")
    assert as_disk_full(exc) is None
    with pytest.raises(WritebackFailed), disk_errors(tmp_path):
        raise exc
    with pytest.raises(WritebackFailed) as caught:
        _stop_on(exc)
    text = str(caught.value)
    assert text.startswith(f"{tmp_path}: ") and "the tune stage's stamp was not written" in text
    assert "free space" in text and "remount" in text
    eio = str(WritebackFailed(str(tmp_path), errno.EIO, "runs.parquet"))
    assert "runs.parquet was not written" in eio and "fix the disk" in eio
    assert "the file naming them was not written" in str(WritebackFailed(str(tmp_path)))
