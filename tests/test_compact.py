"""Compaction of per-run traces into parts: same reads, same verdicts, crash-safe.

A campaign compacts its traces after the simulate stage; every reader (read_trace,
read_columns, load_traces, status, verify, resume) gives what it gave on the per-run
files; a kill -9 at any step of the compaction loses nothing and a rerun finishes it.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import duckdb
import numpy as np
import pandas as pd
import pytest
from _campaign_common import N_RUNS, runs_frame, uncompacted_campaign, write_scenario

from fddflight.campaign.runner import run_campaign
from fddflight.evidence.traces import load_traces
from fddflight.execution.fake import FakePlant
from fddflight.store import (
    Store,
    StoreError,
    TraceCorrupt,
    find_record,
    read_columns,
    read_trace,
)
from fddflight.store.compact import (
    ENABLE_ENV,
    KILL_ENV,
    compact,
    load_index,
    parts_dir,
)


def _ids(root):
    return Store.open(root).expected_run_ids()


def _tables(root):
    return {rid: read_trace(root, rid) for rid in _ids(root)}


def _per_run_files(root):
    return sorted(p.name for p in (root / "traces").glob("*.parquet"))


def _parts(root):
    d = parts_dir(root)
    return sorted(p.name for p in d.glob("part-*.parquet")) if d.is_dir() else []


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory):
    return write_scenario(tmp_path_factory.mktemp("scenario"))


@pytest.fixture(scope="module")
def uncompacted(tmp_path_factory, scenario_file):
    """The campaign with compaction off: the per-run files every test compares with."""
    out = uncompacted_campaign(scenario_file, tmp_path_factory.mktemp("plain") / "store")
    assert len(_per_run_files(out)) == N_RUNS
    return out


@pytest.fixture
def compacting(monkeypatch):
    monkeypatch.setenv(ENABLE_ENV, "1")


def _copy(src, tmp_path):
    dst = tmp_path / "store"
    shutil.copytree(src, dst)
    return dst


def test_campaign_compacts_and_every_reader_gives_the_same(
    tmp_path, scenario_file, uncompacted, compacting
):
    out = tmp_path / "store"
    summary = run_campaign(scenario_file, out, jobs=2, quiet=True, simulate=FakePlant())
    assert summary.all_ok
    assert _per_run_files(out) == []
    assert _parts(out) == ["part-00001-0001.parquet"]  # 10 runs: one part
    want = _tables(uncompacted)
    for rid, table in _tables(out).items():
        assert table.equals(want[rid]), rid
        assert table.schema.metadata == want[rid].schema.metadata
    ids = _ids(out)
    got = read_columns(out, ids, ["t_s", "u_deg", "altitude_ft"])
    ref = read_columns(uncompacted, ids, ["t_s", "u_deg", "altitude_ft"])
    for a, b in zip(got, ref, strict=True):
        assert isinstance(a, dict) and a.keys() == b.keys()
        for c in a:
            np.testing.assert_array_equal(a[c], b[c])
    la, lb = load_traces(out), load_traces(uncompacted)
    assert la.run_ids == lb.run_ids and not la.excluded
    np.testing.assert_array_equal(la.trace_set.y, lb.trace_set.y)
    status = Store.open(out).status()
    assert status.complete and status.counts["ok"] == N_RUNS and not status.bad
    pd.testing.assert_frame_equal(runs_frame(out), runs_frame(uncompacted))
    # resume: nothing to simulate, nothing to compact again
    again = run_campaign(scenario_file, out, jobs=2, quiet=True, simulate=FakePlant())
    assert again.skipped == N_RUNS and _parts(out) == ["part-00001-0001.parquet"]


def test_the_dataset_filters_by_fault_maneuver_disturbance_without_a_join(
    tmp_path, uncompacted, compacting
):
    out = _copy(uncompacted, tmp_path)
    compact(out)
    pdir = parts_dir(out)
    rows = duckdb.sql(
        f"SELECT run_id, fault_id, maneuver_id, disturbance_id, count(*) AS n "
        f"FROM read_parquet('{pdir}/*.parquet') WHERE fault_id = 'jam' "
        "GROUP BY ALL ORDER BY run_id"
    ).fetchall()
    runs = pd.read_parquet(out / "runs.parquet")
    jams = runs[runs.fault_id == "jam"].sort_values("run_id")
    assert [r[0] for r in rows] == list(jams.run_id)
    assert {(r[2], r[3]) for r in rows} == {("turn_left_30", "calm")}
    assert [r[4] for r in rows] == list(jams.n_rows)
    df = pd.read_parquet(pdir, filters=[("maneuver_id", "==", "level")])
    assert set(df.run_id) == set(runs.run_id[(runs.maneuver_id == "level")])


def _compact_in_subprocess(root, kill_at, max_runs=3):
    code = (
        "import sys; from fddflight.store.compact import compact; "
        f"compact(sys.argv[1], max_runs={max_runs})"
    )
    env = {**os.environ, KILL_ENV: kill_at}
    return subprocess.run([sys.executable, "-c", code, str(root)], env=env, capture_output=True)


@pytest.mark.parametrize("kill_at", ["part:1", "part:3", "index:1", "unlink:1", "unlink:7"])
def test_kill_9_during_compaction_loses_nothing_and_a_rerun_finishes(
    tmp_path, uncompacted, kill_at
):
    out = _copy(uncompacted, tmp_path)
    res = _compact_in_subprocess(out, kill_at)
    assert res.returncode == -9, res.stderr.decode()
    want = _tables(uncompacted)
    # intact right after the kill: every run verifies and reads as before
    ver = Store.open(out).verify()
    assert not ver.bad and len(ver.records) == N_RUNS
    assert {rid: t for rid, t in _tables(out).items() if not t.equals(want[rid])} == {}
    step = kill_at.split(":")[0]
    if step == "part":  # killed before the index: nothing is compacted yet
        assert len(_per_run_files(out)) == N_RUNS and load_index(out) == {}
    else:  # the index is written: the parts hold every run
        assert sorted(load_index(out)) == sorted(want)
    # the rerun rolls back or finishes, then compacts what is left
    assert _compact_in_subprocess(out, "").returncode == 0
    assert _per_run_files(out) == []
    assert len(_parts(out)) == 4  # 10 runs, 3 per part (in this test)
    named = {e.part for es in load_index(out).values() for e in es}
    assert named == set(_parts(out))  # no orphan part left
    for rid, table in _tables(out).items():
        assert table.equals(want[rid]), rid
    assert not list(out.rglob(".*.tmp"))


def test_a_damaged_part_is_named_and_the_campaign_flies_the_run_again(
    tmp_path, scenario_file, uncompacted, compacting
):
    out = _copy(uncompacted, tmp_path)
    compact(out)
    rid = _ids(out)[3]
    (entry,) = load_index(out)[rid]
    part = parts_dir(out) / entry.part
    data = bytearray(part.read_bytes())
    mid = entry.range_offset + entry.range_length // 2
    data[mid : mid + 16] = bytes(16)  # 16 zero bytes in that run's row group, size kept
    part.write_bytes(bytes(data))
    with pytest.raises(TraceCorrupt, match=rf"{rid}.*row group {entry.row_group}"):
        read_trace(out, rid)
    status = Store.open(out).status()
    assert [b.run_id for b in status.bad] == [rid] and not status.complete
    summary = run_campaign(scenario_file, out, jobs=1, quiet=True, simulate=FakePlant())
    assert summary.all_ok and summary.execution.done == 1  # only the damaged run
    assert len(_parts(out)) == 2 and _per_run_files(out) == []  # a new part was added
    assert read_trace(out, rid).equals(read_trace(uncompacted, rid))
    assert Store.open(out).status().complete


def test_regression_a_scan_read_a_parts_footer_once_per_run(
    tmp_path, uncompacted, compacting, monkeypatch
):
    # a scan checks each part's footer once (it was read and hashed again for every run
    # of the part: 1 ms a run), and a damaged footer still fails every run of the part
    from fddflight.store import parts

    out = _copy(uncompacted, tmp_path)
    compact(out)
    ids = _ids(out)
    (part,) = _parts(out)
    reads = []
    real = parts.digest

    def counting(data):
        reads.append(len(data))
        return real(data)

    monkeypatch.setattr(parts, "digest", counting)
    entries = [e for rid in ids for e in load_index(out)[rid]]
    footer = entries[0].footer_length
    assert Store.open(out).status().complete
    assert reads.count(footer) == 1 and len(reads) == len(ids) + 1  # + each row group
    path = parts_dir(out) / part
    data = bytearray(path.read_bytes())
    at = entries[0].footer_offset + entries[0].footer_length // 2
    data[at : at + 8] = bytes(8)  # 8 zero bytes in the footer, size kept
    path.write_bytes(bytes(data))
    status = Store.open(out).status()
    assert sorted(b.run_id for b in status.bad) == sorted(ids)
    assert all("footer does not match its checksum" in b.reason for b in status.bad)


def test_new_runs_after_compaction_go_to_a_new_part(
    tmp_path, scenario_file, uncompacted, compacting
):
    out = _copy(uncompacted, tmp_path)
    gone = _ids(out)[:4]
    for rid in gone:  # as if the campaign had stopped before these
        (out / "runs" / f"{rid}.json").unlink()
        (out / "traces" / f"{rid}.parquet").unlink()
    compact(out)
    first = _parts(out)
    summary = run_campaign(scenario_file, out, jobs=2, quiet=True, simulate=FakePlant())
    assert summary.all_ok and summary.execution.done == 4
    assert _parts(out)[: len(first)] == first and len(_parts(out)) == 2
    assert sorted(load_index(out)) == sorted(_ids(out))
    want = _tables(uncompacted)
    assert all(t.equals(want[r]) for r, t in _tables(out).items())


def test_a_store_of_a_newer_format_is_refused_in_one_line(tmp_path, uncompacted):
    out = _copy(uncompacted, tmp_path)
    manifest = json.loads((out / "manifest.json").read_text())
    manifest["format_version"] = 99
    (out / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(StoreError, match="format_version 99") as err:
        Store.open(out)
    assert "\n" not in str(err.value)
    res = subprocess.run(
        [sys.executable, "-m", "fddflight", "campaign", "status", str(out)],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1
    assert "format_version 99" in res.stderr


def test_compaction_is_off_under_the_switch(tmp_path, uncompacted, monkeypatch):
    from fddflight.store.compact import compaction_enabled

    monkeypatch.setenv(ENABLE_ENV, "0")
    assert not compaction_enabled()
    monkeypatch.setenv(ENABLE_ENV, "1")
    assert compaction_enabled()


def test_plot_and_a_cut_record_work_on_a_compacted_store(tmp_path, uncompacted, capsys):
    from fddflight.cli import main
    from fddflight.report.data import all_etas, load_results
    from fddflight.report.runplot import find_run, run_plot_data

    out = _copy(uncompacted, tmp_path)
    compact(out)
    rid = _ids(out)[0]
    data = {}
    for root in (uncompacted, out):
        res = load_results(root)
        choice = all_etas(res)[0]
        data[root] = run_plot_data(res, find_run(res, rid), choice, 0.05)
    a, b = data[uncompacted], data[out]
    np.testing.assert_array_equal(a.t_s, b.t_s)
    assert a.signals.keys() == b.signals.keys()
    for c in a.signals:
        np.testing.assert_array_equal(a.signals[c], b.signals[c])
    assert main(["plot", str(out), rid, "--out", str(tmp_path / "p.png")]) == 0
    assert (tmp_path / "p.png").stat().st_size > 0
    # a record cut short: status names the run by its flight condition (index metadata)
    rec = out / "runs" / f"{rid}.json"  # compacted: a per-run file again wins over its part
    rec.write_bytes(find_record(out, rid).read_bytes()[:20])
    (bad,) = Store.open(out).status().bad
    assert bad.run_id == rid and "ft" in bad.describe() and "unknown" not in bad.describe()


@pytest.mark.parametrize("kill_at", ["part:1", "unlink:4"])
def test_campaign_killed_in_its_compaction_resumes_to_the_same_store(
    tmp_path, scenario_file, uncompacted, kill_at
):
    out = tmp_path / "store"
    cmd = [sys.executable, "-m", "fddflight", "campaign", "run", str(scenario_file)]
    cmd += ["--out", str(out), "--jobs", "2", "--quiet"]
    env = {**os.environ, "FDDFLIGHT_FAKE_PLANT": "{}", ENABLE_ENV: "1"}
    killed = subprocess.run(cmd, env={**env, KILL_ENV: kill_at}, capture_output=True)
    assert killed.returncode == -9
    again = subprocess.run(cmd, env=env, capture_output=True, text=True)
    assert again.returncode == 0, again.stderr
    assert (
        f"all {N_RUNS} runs already finished"
        in Store.open(out).manifest["last_campaign"]["stages"]["simulate"]
    )
    assert _per_run_files(out) == [] and len(_parts(out)) == 1
    want = _tables(uncompacted)
    assert all(t.equals(want[r]) for r, t in _tables(out).items())
    pd.testing.assert_frame_equal(runs_frame(out), runs_frame(uncompacted))


def test_search_stores_are_compacted_and_still_resume(tmp_path):
    """worstcase/, clf/, montecarlo/: run_batch stores, compacted after their stage."""
    from _campaign_common import SCENARIO

    from fddflight.campaign.runner import SEARCH_STORES
    from fddflight.execution.batch import BatchStats, finished_records, run_batch
    from fddflight.execution.expand import iter_runs
    from fddflight.scenario import parse_scenario
    from fddflight.store.compact import compact_stores

    scenario = parse_scenario(SCENARIO)
    runs = list(iter_runs(scenario))
    wc = tmp_path / "worstcase"
    run_batch(runs, scenario.fdd, wc, jobs=1, simulate=FakePlant())
    ids = [r.run_id for r in runs]
    before = load_traces(wc, scenario, run_ids=ids)
    cols = read_columns(wc, ids, ["t_s", "x_deg", "altitude_ft"])
    done = compact_stores(tmp_path, SEARCH_STORES)
    assert (done.parts, done.runs, done.removed) == (1, len(runs), len(runs))
    assert _per_run_files(wc) == [] and len(_parts(wc)) == 1
    after = load_traces(wc, scenario, run_ids=ids)
    assert after.run_ids == before.run_ids and not after.excluded
    np.testing.assert_array_equal(after.trace_set.y, before.trace_set.y)
    for a, b in zip(read_columns(wc, ids, ["t_s", "x_deg", "altitude_ft"]), cols, strict=True):
        assert isinstance(a, dict) and all(np.array_equal(a[c], b[c]) for c in b)
    # a resumed search finds every run finished and simulates none
    assert set(finished_records(wc, ids)) == set(ids)
    stats = BatchStats()
    run_batch(runs, scenario.fdd, wc, jobs=1, simulate=FakePlant(), stats=stats)
    assert stats.simulated == 0 and stats.reused == len(runs)


def test_a_full_disk_during_compaction_keeps_every_run_and_a_rerun_finishes(
    tmp_path, uncompacted, monkeypatch
):
    import errno

    import fddflight.store.compact as mod
    from fddflight.store import DiskFull

    out = _copy(uncompacted, tmp_path)
    real = mod.atomic_write_with
    calls = []

    def second_part_fails(path, write, **kw):
        calls.append(path.name)
        if len(calls) < 2:
            return real(path, write, **kw)

        def half_then_enospc(tmp):  # the disk fills up while the part is written
            tmp.write_bytes(b"PAR1" + bytes(1000))
            raise OSError(errno.ENOSPC, "No space left on device", str(tmp))

        return real(path, half_then_enospc, **kw)

    monkeypatch.setattr(mod, "atomic_write_with", second_part_fails)
    with pytest.raises(DiskFull, match="no space left on device"):
        mod.compact(out, max_runs=3)
    monkeypatch.setattr(mod, "atomic_write_with", real)
    want = _tables(uncompacted)
    assert not Store.open(out).verify().bad
    assert len(_per_run_files(out)) == N_RUNS and load_index(out) == {}  # nothing moved
    assert all(t.equals(want[r]) for r, t in _tables(out).items())
    assert not list(out.rglob(".*.tmp"))
    mod.compact(out, max_runs=3)  # space again: the rerun rolls back part 1, compacts all
    assert _per_run_files(out) == [] and len(_parts(out)) == 4
    assert all(t.equals(want[r]) for r, t in _tables(out).items())


def test_parts_written_by_several_threads_are_the_bytes_one_writer_writes(
    tmp_path, uncompacted, monkeypatch
):
    import fddflight.store.compact as compact_mod

    def compacted_bytes(threads):
        monkeypatch.setattr(compact_mod, "COMPACT_THREADS", threads)
        out = _copy(uncompacted, tmp_path / f"t{threads}")
        assert compact(out, max_runs=3).parts == 4
        files = sorted(parts_dir(out).rglob("*.parquet"))
        return {str(p.relative_to(out)): p.read_bytes() for p in files}

    one, four = compacted_bytes(1), compacted_bytes(4)
    assert len(one) == 5 and one == four  # 4 parts and the index, byte for byte


def test_regression_a_failed_part_writer_left_its_read_ahead_running(
    tmp_path, uncompacted, monkeypatch
):
    """The part's read-ahead (``_prefetch.prefetched``) outlived a writer that raised: its thread
    and decoded runs stayed alive as long as the exception (a background compaction keeps
    it). Closed on the way out, nothing of it is left, and every per-run file is kept."""
    import threading

    import fddflight.store.compact as compact_mod

    root = _copy(uncompacted, tmp_path)
    before = set(threading.enumerate())

    def copy_one_then_fail(sink, layout, sources):
        next(iter(sources))
        raise OSError(28, "No space left on device (injected)")

    monkeypatch.setattr(compact_mod, "write_part", copy_one_then_fail)
    with pytest.raises(OSError) as caught:
        compact(root)
    assert caught.value is not None  # the exception, and its traceback, still alive
    assert set(threading.enumerate()) <= before
    assert len(_per_run_files(root)) == N_RUNS and _parts(root) == []


def test_every_run_of_a_new_store_is_copied_into_its_part_byte_for_byte(
    tmp_path, uncompacted, monkeypatch
):
    """A per-run file is in the part's layout: its row group is copied, never decoded."""
    import fddflight.store.compact as compact_mod

    def no_decode(data):
        raise AssertionError("a run was decoded and re-encoded")

    monkeypatch.setattr(compact_mod, "_stored_table", no_decode)
    out = _copy(uncompacted, tmp_path)
    sources = {p.stem: p.read_bytes() for p in (out / "traces").glob("*.parquet")}
    assert compact(out).runs == N_RUNS
    part = (parts_dir(out) / _parts(out)[0]).read_bytes()
    for rid, entries in load_index(out).items():
        (e,) = entries
        data = sources[rid]
        footer = len(data) - 8 - int.from_bytes(data[-8:-4], "little")
        assert part[e.range_offset : e.range_offset + e.range_length] == data[4:footer], rid
    want = _tables(uncompacted)
    assert all(t.equals(want[r]) for r, t in _tables(out).items())


def test_a_trace_written_before_the_key_columns_is_re_encoded_into_the_same_part(
    tmp_path, uncompacted
):
    """A store flown by an older fddflight (per-run files without the key columns) is
    compacted too: such a run is decoded and encoded in the part's layout, and reads
    back, with its metadata, as the copied runs do."""
    import pyarrow.parquet as pq

    from fddflight.store import KEY_COLUMNS
    from fddflight.store.integrity import digest
    from fddflight.store.parts import entry_metadata
    from fddflight.store.traces import trace_bytes

    old, new = _copy(uncompacted, tmp_path / "old"), _copy(uncompacted, tmp_path / "new")
    rid = sorted(_ids(old))[3]
    path = old / "traces" / f"{rid}.parquet"
    table = pq.read_table(path)
    assert set(KEY_COLUMNS) <= set(table.column_names)
    data = trace_bytes(table.drop_columns(list(KEY_COLUMNS))).to_pybytes()
    path.write_bytes(data)
    rec_path = old / "runs" / f"{rid}.json"
    rec = json.loads(rec_path.read_text())
    rec.update(trace_checksum=digest(data), trace_bytes=len(data))
    rec_path.write_text(json.dumps(rec))
    assert not set(KEY_COLUMNS) & set(pq.read_schema(path).names)
    assert compact(old).parts == compact(new).parts == 1
    want = _tables(uncompacted)
    assert all(t.equals(want[r]) for r, t in _tables(old).items())
    a, b = load_index(old)[rid][0], load_index(new)[rid][0]
    assert entry_metadata(old, a) == entry_metadata(new, b)
    keys = pq.ParquetFile(parts_dir(old) / a.part).read_row_group(a.row_group, KEY_COLUMNS)
    assert keys.column("maneuver_id")[0].as_py() == rec["maneuver_id"]


def test_key_columns_that_are_not_the_records_are_taken_from_the_record(tmp_path, uncompacted):
    """A per-run file written without keys (``write_trace`` called without them) holds
    null key columns: its part gets the record's, as when every run was re-encoded."""
    import pyarrow.parquet as pq

    from fddflight.store import KEY_COLUMNS, write_trace
    from fddflight.store.integrity import digest

    out = _copy(uncompacted, tmp_path)
    rid = sorted(_ids(out))[-1]
    table = read_trace(out, rid)
    cols = {c: table.column(c).to_numpy() for c in table.column_names if c != "run_id"}
    write_trace(out, rid, cols)  # no keys: null key columns
    rec_path = out / "runs" / f"{rid}.json"
    rec = json.loads(rec_path.read_text())
    data = (out / "traces" / f"{rid}.parquet").read_bytes()
    rec.update(trace_checksum=digest(data), trace_bytes=len(data))
    rec_path.write_text(json.dumps(rec))
    assert rec["maneuver_id"] and pq.read_table(out / "traces" / f"{rid}.parquet").column(
        "maneuver_id"
    ).null_count == len(cols["t_s"])
    compact(out)
    (e,) = load_index(out)[rid]
    got = pq.ParquetFile(parts_dir(out) / e.part).read_row_group(e.row_group, KEY_COLUMNS)
    assert got.column("maneuver_id")[0].as_py() == rec["maneuver_id"]
    assert got.column("disturbance_id")[0].as_py() == rec["disturbance_id"]


def test_a_parts_footer_describes_each_row_group_as_its_per_run_file_did(tmp_path, uncompacted):
    """The footer written by the Thrift codec, read by pyarrow: each row group's column
    metadata is the per-run file's but for the offsets, all moved by one amount."""
    import pyarrow.parquet as pq

    out = _copy(uncompacted, tmp_path)
    files = {p.stem: pq.read_metadata(p) for p in (out / "traces").glob("*.parquet")}
    compact(out)
    part = pq.read_metadata(parts_dir(out) / _parts(out)[0])
    assert part.num_rows == sum(m.num_rows for m in files.values())
    assert part.schema.to_arrow_schema().names == files[next(iter(files))].schema.names
    offsets = ("data_page_offset", "dictionary_page_offset", "file_offset")
    for rid, entries in load_index(out).items():
        (e,) = entries
        a, b = files[rid].row_group(0).to_dict(), part.row_group(e.row_group).to_dict()
        assert a["num_rows"] == b["num_rows"] and len(a["columns"]) == len(b["columns"])
        shifts = set()
        for ca, cb in zip(a["columns"], b["columns"], strict=True):
            assert {k: v for k, v in ca.items() if k not in offsets} == {
                k: v for k, v in cb.items() if k not in offsets
            }, rid
            shifts.add(cb["data_page_offset"] - ca["data_page_offset"])
            if ca["dictionary_page_offset"] is not None:
                shifts.add(cb["dictionary_page_offset"] - ca["dictionary_page_offset"])
        assert shifts == {e.range_offset - 4}, rid


def test_regression_a_column_the_footer_codec_cannot_write_is_compacted_by_pyarrow(
    tmp_path, uncompacted
):
    """fastparquet's codec widens 8- and 16-bit Thrift fields: a part with an int8
    column did not parse, and every compaction of the store failed. Such a part is
    written by pyarrow's writer now, each run decoded and encoded."""
    import numpy as np

    from fddflight.store import write_trace
    from fddflight.store.integrity import digest

    out = _copy(uncompacted, tmp_path)
    rid = sorted(_ids(out))[0]
    table = read_trace(out, rid)
    cols = {c: table.column(c).to_numpy() for c in table.column_names if c != "run_id"}
    cols["mode"] = (np.arange(len(cols["t_s"])) % 3).astype(np.int8)
    rec_path = out / "runs" / f"{rid}.json"
    rec = json.loads(rec_path.read_text())
    write_trace(out, rid, cols, keys=rec)
    data = (out / "traces" / f"{rid}.parquet").read_bytes()
    rec.update(trace_checksum=digest(data), trace_bytes=len(data))
    rec_path.write_text(json.dumps(rec))
    done = compact(out)
    assert (done.parts, done.runs) == (2, N_RUNS) and _per_run_files(out) == []
    got = read_trace(out, rid)
    np.testing.assert_array_equal(got.column("mode").to_numpy(), cols["mode"])
    want = _tables(uncompacted)
    assert all(t.equals(want[r]) for r, t in _tables(out).items() if r != rid)
