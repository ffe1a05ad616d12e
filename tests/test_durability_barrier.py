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
from fddflight.store import DiskFull, Store, WritebackFailed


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


@pytest.mark.parametrize(
    ("code", "error"), [(errno.EIO, WritebackFailed), (errno.ENOSPC, DiskFull)]
)
def test_a_failed_write_back_stops_before_the_durable_file(tmp_path, monkeypatch, code, error):
    # syncfs(2) reports the pages it could not write (Linux >= 5.8): the barrier raises,
    # and the file that would name those runs is not written
    monkeypatch.setattr(atomic, "_syncfs", lambda fd: code)
    with pytest.raises(error) as caught:
        atomic.sync_filesystem(tmp_path, "runs.parquet")
    assert str(tmp_path) in str(caught.value) and "runs.parquet" in str(caught.value)
    assert len(str(caught.value).splitlines()) == 1
    monkeypatch.setattr(atomic, "_syncfs", lambda fd: errno.ENOSYS)  # no syncfs here
    atomic.sync_filesystem(tmp_path)  # falls back to os.sync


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
