"""Compaction of the per-run records into record parts: same records, crash-safe.

After a stage the finished runs' ``runs/<id>.json`` move into ``record_parts/`` (after
their traces moved into ``trace_parts/``); every reader (record_files/parse_record,
iter_records, find_record, verify, status, resume, runs.parquet) gives the same record
dicts; a kill -9 or a full disk at any step loses no record; a damaged record part is
named and only its runs are flown again.
"""

from __future__ import annotations

import errno
import os
import shutil
import subprocess
import sys

import pandas as pd
import pytest
from _campaign_common import N_RUNS, runs_frame, uncompacted_campaign, write_scenario

import fddflight.store.compact_records as crmod
from fddflight.campaign.runner import run_campaign
from fddflight.campaign.uptodate import runs_digest
from fddflight.execution.fake import FakePlant
from fddflight.store import (
    NONDETERMINISTIC_COLUMNS,
    CorruptStore,
    DiskFull,
    Store,
    find_record,
    iter_records,
    parse_record,
    read_trace,
    write_record,
)
from fddflight.store.compact import ENABLE_ENV, KILL_ENV, compact, compact_stores
from fddflight.store.record_parts import (
    CompactedRecord,
    load_record_index,
    record_index_files,
    record_parts_dir,
)
from fddflight.store.records import record_files
from fddflight.store.store import FORMAT_VERSION


def _ids(root):
    return Store.open(root).expected_run_ids()


def _records(root):
    """Every record a reader sees, by run id (through the one loader)."""
    return {p.stem: parse_record(p) for p in record_files(root)}


def _per_run_records(root):
    return sorted(p.name for p in (root / "runs").glob("*.json"))


def _record_parts(root):
    d = record_parts_dir(root)
    return sorted(p.name for p in d.glob("part-*.parquet")) if d.is_dir() else []


def _files(root):
    return sorted(p for p in root.rglob("*") if p.is_file())


def _stable(record):
    return {k: v for k, v in record.items() if k not in NONDETERMINISTIC_COLUMNS}


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory):
    return write_scenario(tmp_path_factory.mktemp("scenario"))


@pytest.fixture(scope="module")
def uncompacted(tmp_path_factory, scenario_file):
    """The campaign with compaction off: the per-run records every test compares with."""
    out = uncompacted_campaign(scenario_file, tmp_path_factory.mktemp("plain") / "store")
    assert len(_per_run_records(out)) == N_RUNS and not record_parts_dir(out).exists()
    return out


@pytest.fixture
def compacting(monkeypatch):
    monkeypatch.setenv(ENABLE_ENV, "1")


def _copy(src, tmp_path):
    dst = tmp_path / "store"
    shutil.copytree(src, dst)
    return dst


def test_compacted_records_are_the_same_dicts_for_every_reader(tmp_path, uncompacted):
    out = _copy(uncompacted, tmp_path)
    want = _records(uncompacted)
    assert len(want) == N_RUNS and all(want.values())
    done = compact(out).records
    assert (done.parts, done.runs, done.removed) == (1, N_RUNS, N_RUNS)
    assert _per_run_records(out) == [] and _record_parts(out) == ["part-00001-0001.parquet"]
    assert all(isinstance(p, CompactedRecord) for p in record_files(out))
    assert _records(out) == want  # byte-identical files: identical dicts, trace checksums
    assert list(iter_records(out)) == list(iter_records(uncompacted))
    assert {r: parse_record(find_record(out, r)) for r in _ids(out)} == want
    assert Store.open(out).verify().records == want
    status = Store.open(out).status()
    assert status.complete and status.counts["ok"] == N_RUNS and not status.bad
    Store.open(out).consolidate()
    pd.testing.assert_frame_equal(runs_frame(out), runs_frame(uncompacted))
    assert runs_digest(out) == runs_digest(uncompacted)  # later stages stay up to date
    assert all(read_trace(out, r).equals(read_trace(uncompacted, r)) for r in _ids(out))
    again = compact(out).records  # nothing left to move
    assert (again.parts, again.runs, again.removed) == (0, 0, 0)
    res = subprocess.run([sys.executable, "-m", "fddflight", "campaign", "verify", str(out)])
    assert res.returncode == 0


def test_campaign_compacts_records_and_resume_flies_nothing(
    tmp_path, scenario_file, uncompacted, compacting
):
    out = tmp_path / "store"
    assert run_campaign(scenario_file, out, jobs=2, quiet=True, simulate=FakePlant()).all_ok
    assert _per_run_records(out) == [] and len(_record_parts(out)) == 1
    want = _records(uncompacted)
    got = _records(out)
    assert got.keys() == want.keys()
    assert all(_stable(got[r]) == _stable(want[r]) for r in want)
    pd.testing.assert_frame_equal(runs_frame(out), runs_frame(uncompacted))
    again = run_campaign(scenario_file, out, jobs=2, quiet=True, simulate=FakePlant())
    assert again.skipped == N_RUNS and again.execution.done == 0
    assert len(_record_parts(out)) == 1 and _records(out) == got


def test_300_runs_take_at_most_one_file_per_100_runs(tmp_path, compacting):
    # 60 LHS points: 60 x 2 maneuvers x 2 disturbances + 60 jam runs = 300 runs
    scenario = write_scenario(tmp_path, sampling={"plan": "lhs", "n": 60})
    out = tmp_path / "store"
    assert run_campaign(scenario, out, jobs=2, quiet=True, simulate=FakePlant()).all_ok
    n = len(_ids(out))
    assert n == 300 and len(_records(out)) == n
    names = sorted(str(p.relative_to(out)) for p in _files(out))
    # manifest.json, run_ids.txt, runs.parquet, .lock, one trace part and its index,
    # one record part and its index: 8 files for 300 runs (and for up to 1000)
    assert names == [
        ".lock",
        "manifest.json",
        "record_parts/_index/00001.parquet",
        "record_parts/part-00001-0001.parquet",
        "run_ids.txt",
        "runs.parquet",
        "trace_parts/_index/00001.parquet",
        "trace_parts/part-00001-0001.parquet",
    ]
    assert len(names) <= n / 100 + 5


def _compact_in_subprocess(root, kill_at):
    code = (
        "import sys; from fddflight.store.compact import compact; "
        "compact(sys.argv[1], max_runs=3, record_max_runs=3)"
    )
    env = {**os.environ, KILL_ENV: kill_at}
    return subprocess.run([sys.executable, "-c", code, str(root)], env=env, capture_output=True)


@pytest.mark.parametrize(
    "kill_at",
    ["record_part:1", "record_part:3", "record_index:1", "record_unlink:1", "record_unlink:7"],
)
def test_kill_9_during_record_compaction_loses_nothing_and_a_rerun_finishes(
    tmp_path, uncompacted, kill_at
):
    out = _copy(uncompacted, tmp_path)
    res = _compact_in_subprocess(out, kill_at)
    assert res.returncode == -9, res.stderr.decode()
    want = _records(uncompacted)
    # intact right after the kill: every record reads as before, every run verifies
    assert _records(out) == want
    ver = Store.open(out).verify()
    assert not ver.bad and ver.records == want
    if kill_at.startswith("record_part"):  # before the index: nothing is moved yet
        assert len(_per_run_records(out)) == N_RUNS and load_record_index(out) == {}
    else:  # the index is written: the parts hold every record
        assert sorted(load_record_index(out)) == sorted(want)
    # the rerun rolls back or finishes, then compacts what is left
    assert _compact_in_subprocess(out, "").returncode == 0
    assert _per_run_records(out) == []
    assert len(_record_parts(out)) == 4  # 10 runs, 3 per part (in this test)
    named = {e.part for e in load_record_index(out).values()}
    assert named == set(_record_parts(out))  # no orphan part left
    assert len(record_index_files(out)) == 1
    assert _records(out) == want
    assert not list(out.rglob(".*.tmp"))


@pytest.mark.parametrize("kill_at", ["record_part:1", "record_index:1", "record_unlink:4"])
def test_campaign_killed_in_its_record_compaction_resumes_flying_nothing(
    tmp_path, scenario_file, uncompacted, kill_at
):
    out = tmp_path / "store"
    cmd = [sys.executable, "-m", "fddflight", "campaign", "run", str(scenario_file)]
    cmd += ["--out", str(out), "--jobs", "2", "--quiet"]
    env = {**os.environ, "FDDFLIGHT_FAKE_PLANT": "{}", ENABLE_ENV: "1"}
    killed = subprocess.run(cmd, env={**env, KILL_ENV: kill_at}, capture_output=True)
    assert killed.returncode == -9
    assert Store.open(out).manifest["format_version"] == FORMAT_VERSION  # said before
    before = _records(out)
    assert len(before) == N_RUNS and all(before.values())
    again = subprocess.run(cmd, env=env, capture_output=True, text=True)
    assert again.returncode == 0, again.stderr
    assert (
        f"all {N_RUNS} runs already finished"
        in Store.open(out).manifest["last_campaign"]["stages"]["simulate"]
    )
    assert _per_run_records(out) == [] and len(_record_parts(out)) == 1
    assert _records(out) == before  # nothing flown again: the very same records
    pd.testing.assert_frame_equal(runs_frame(out), runs_frame(uncompacted))


@pytest.mark.parametrize("fail_at", ["part", "index"])
def test_a_full_disk_during_record_compaction_keeps_every_record(
    tmp_path, uncompacted, monkeypatch, fail_at
):
    out = _copy(uncompacted, tmp_path)
    want = _records(uncompacted)

    real = crmod.atomic_write_with
    calls = []

    def second_part_fails(path, write, **kw):
        calls.append(path.name)
        if len(calls) < 2:
            return real(path, write, **kw)

        def half_then_enospc(tmp):  # the disk fills up while the part is written
            tmp.write_bytes(b"PAR1" + bytes(100))
            raise OSError(errno.ENOSPC, "No space left on device", str(tmp))

        return real(path, half_then_enospc, **kw)

    def index_fails(path, data, **kw):  # every part written, then the index fails
        def cut_then_enospc(tmp):
            tmp.write_bytes(data[:10])
            raise OSError(errno.ENOSPC, "No space left on device", str(tmp))

        return real(path, cut_then_enospc, **kw)

    if fail_at == "part":
        monkeypatch.setattr(crmod, "atomic_write_with", second_part_fails)
    else:
        monkeypatch.setattr(crmod, "atomic_write_bytes", index_fails)
    with pytest.raises(DiskFull, match="no space left on device"):
        compact(out, max_runs=3, record_max_runs=3)
    monkeypatch.undo()
    assert _records(out) == want and not Store.open(out).verify().bad
    assert len(_per_run_records(out)) == N_RUNS and load_record_index(out) == {}
    assert not list(out.rglob(".*.tmp"))
    compact(out, max_runs=3, record_max_runs=3)  # space again: rolls back, compacts all
    assert _per_run_records(out) == [] and len(_record_parts(out)) == 4
    assert _records(out) == want


def test_a_damaged_record_part_is_named_and_only_its_runs_fly_again(
    tmp_path, scenario_file, uncompacted, compacting
):
    out = _copy(uncompacted, tmp_path)
    compact(out, record_max_runs=3)
    index = load_record_index(out)
    damaged = "part-00001-0002.parquet"
    in_it = sorted(r for r, e in index.items() if e.part == damaged)
    assert len(in_it) == 3
    part = record_parts_dir(out) / damaged
    data = bytearray(part.read_bytes())
    data[len(data) // 2 : len(data) // 2 + 8] = bytes(8)  # 8 zero bytes, size kept
    part.write_bytes(bytes(data))
    status = Store.open(out).status()
    assert sorted(b.run_id for b in status.bad) == in_it and not status.complete
    reason = f"record part record_parts/{damaged} does not match its checksum"
    assert all(b.reason.startswith(reason) for b in status.bad)
    with pytest.raises(CorruptStore, match=f"record_parts/{damaged}") as err:
        Store.open(out).require_intact(_ids(out))
    assert "\n" not in str(err.value)
    res = subprocess.run(
        [sys.executable, "-m", "fddflight", "campaign", "verify", str(out)],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 1 and f"record_parts/{damaged}" in res.stdout + res.stderr
    summary = run_campaign(scenario_file, out, jobs=1, quiet=True, simulate=FakePlant())
    assert summary.all_ok and summary.execution.done == 3  # only the damaged part's runs
    assert Store.open(out).status().complete and _per_run_records(out) == []
    assert len(record_index_files(out)) == 2  # the re-flown runs are a new generation
    assert {load_record_index(out)[r].part for r in in_it} == {"part-00002-0001.parquet"}
    want, got = _records(uncompacted), _records(out)
    assert all(got[r] == want[r] for r in want if r not in in_it)  # untouched
    assert all(_stable(got[r]) == _stable(want[r]) for r in in_it)


def test_a_record_written_after_compaction_wins_until_compacted_again(tmp_path, uncompacted):
    out = _copy(uncompacted, tmp_path)
    compact(out)
    rid = _ids(out)[2]
    old = _records(out)[rid]
    new = {**old, "wall_time_s": 123.0, "worker": "again:1"}  # the run flown again
    write_record(out, new)
    listed = [p for p in record_files(out) if p.stem == rid]
    assert len(listed) == 1 and not isinstance(listed[0], CompactedRecord)
    assert _records(out)[rid] == new and parse_record(find_record(out, rid)) == new
    assert Store.open(out).verify().records[rid] == new
    compact(out)  # the newer generation holds it now, and wins over the first
    assert _per_run_records(out) == [] and len(record_index_files(out)) == 2
    assert _records(out)[rid] == new and load_record_index(out)[rid].part.startswith("part-00002")
    others = {r: v for r, v in _records(out).items() if r != rid}
    assert others == {r: v for r, v in _records(uncompacted).items() if r != rid}


def test_only_final_records_with_compacted_traces_are_moved(tmp_path, uncompacted):
    out = _copy(uncompacted, tmp_path)
    ids = _ids(out)
    err = {**_records(out)[ids[0]], "status": "error", "reason": "boom"}
    write_record(out, err)  # an error run: redone on resume, its record stays a file
    (out / "traces" / f"{ids[1]}.parquet").write_bytes(b"damaged")  # trace stays per-run
    compact(out)
    assert _per_run_records(out) == [f"{ids[0]}.json", f"{ids[1]}.json"]
    assert sorted(load_record_index(out)) == sorted(ids[2:])


def test_search_stores_compact_their_records_and_still_resume(tmp_path):
    from _campaign_common import SCENARIO

    from fddflight.campaign.runner import SEARCH_STORES
    from fddflight.execution.batch import BatchStats, finished_records, run_batch
    from fddflight.execution.expand import iter_runs
    from fddflight.scenario import parse_scenario

    scenario = parse_scenario(SCENARIO)
    runs = list(iter_runs(scenario))
    wc = tmp_path / "worstcase"
    run_batch(runs, scenario.fdd, wc, jobs=1, simulate=FakePlant())
    ids = [r.run_id for r in runs]
    want = _records(wc)
    done = compact_stores(tmp_path, SEARCH_STORES)
    assert (done.records.parts, done.records.runs) == (1, len(runs))
    assert _per_run_records(wc) == [] and _records(wc) == want
    assert finished_records(wc, ids) == want
    stats = BatchStats()
    run_batch(runs, scenario.fdd, wc, jobs=1, simulate=FakePlant(), stats=stats)
    assert stats.simulated == 0 and stats.reused == len(runs)


def test_compaction_off_keeps_the_per_run_records(tmp_path, scenario_file, monkeypatch):
    monkeypatch.setenv(ENABLE_ENV, "0")
    out = tmp_path / "store"
    assert run_campaign(scenario_file, out, jobs=1, quiet=True, simulate=FakePlant()).all_ok
    assert len(_per_run_records(out)) == N_RUNS and not record_parts_dir(out).exists()
