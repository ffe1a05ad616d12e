"""A batch of reads looks the compaction index up in one view (``parts.index_view``).

A read of many runs (``read_columns``, a ``Store`` scan, ``finished_records``) lists
the index folder once; a view older than the index (a compaction since) is asked again
where it finds no intact entry, so a stale view never turns a finished run into a
missing one.
"""

from __future__ import annotations

import shutil

import pytest
from _campaign_common import N_RUNS, uncompacted_campaign, write_scenario

from fddflight.execution.batch import finished_records
from fddflight.store import Store, read_columns, read_trace
from fddflight.store import parts as parts_module
from fddflight.store.compact import compact
from fddflight.store.parts import Scan, compacted_problem, index_view
from fddflight.store.traces import read_verified


@pytest.fixture(scope="module")
def uncompacted(tmp_path_factory):
    scenario = write_scenario(tmp_path_factory.mktemp("scenario"))
    out = uncompacted_campaign(scenario, tmp_path_factory.mktemp("plain") / "store")
    return out


@pytest.fixture
def store(tmp_path, uncompacted):
    out = tmp_path / "store"
    shutil.copytree(uncompacted, out)
    return out


def _ids(root):
    return Store.open(root).expected_run_ids()


def _count_listings(monkeypatch):
    calls = []
    real = parts_module.folder_stamp

    def counting(folder, suffix):
        calls.append(str(folder))
        return real(folder, suffix)

    monkeypatch.setattr(parts_module, "folder_stamp", counting)
    return calls


def test_regression_a_batch_read_listed_the_index_folder_per_run(store, monkeypatch):
    # read_columns listed the index folder twice a run (the entry, then its metadata):
    # in the reading threads each listing is several GIL hand-overs, a tenth of the
    # worst case's and the tuning's own time
    compact(store)
    ids = _ids(store)
    assert len(ids) == N_RUNS
    want = {rid: read_trace(store, rid).column("u_deg").to_numpy() for rid in ids}
    calls = _count_listings(monkeypatch)
    got = read_columns(store, ids, ["u_deg"])
    assert len(calls) == 1
    assert all((g["u_deg"] == want[rid]).all() for rid, g in zip(ids, got, strict=True))
    calls.clear()
    assert sum(1 for _ in Store.open(store).checked()) == N_RUNS
    assert len(calls) == 1  # the scan's one view
    calls.clear()
    assert len(finished_records(store, ids)) == N_RUNS
    assert len(calls) == 1


def test_a_view_taken_before_a_compaction_still_reads_every_run(store):
    # the view sees no index; the compaction then moves every run into a part and removes
    # the per-run files: each read asks for the index again instead of calling the run
    # missing
    ids = _ids(store)
    stale = index_view(store)
    assert not stale.entries
    opened = Store.open(store)
    records = {rid: opened.check_record(store / "runs" / f"{rid}.json")[0] for rid in ids}
    compact(store)
    assert not list((store / "traces").glob("*.parquet"))
    for rid in ids:
        table = read_verified(store, rid, ["u_deg"], record=records[rid], index=stale)
        assert table.num_rows > 0
    scan = Scan()
    scan.views[str(store)] = stale
    assert all(compacted_problem(store, rid, records[rid], scan) is None for rid in ids)
    assert sorted(scan.views[str(store)].entries) == sorted(ids)  # the rest of the scan


def test_a_damaged_part_is_still_named_through_a_view(store):
    # the view is fresh: asking again gives the same view, and the damage is reported
    compact(store)
    ids = _ids(store)
    (part,) = sorted((store / "trace_parts").glob("part-*.parquet"))
    data = bytearray(part.read_bytes())
    data[100:108] = bytes(8)  # inside the first run's row group, size kept
    part.write_bytes(bytes(data))
    got = read_columns(store, ids, ["u_deg"])
    bad = [g for g in got if isinstance(g, str)]
    assert bad and all("does not match its checksum" in g for g in bad), bad


def test_a_file_compacted_between_the_check_and_the_read_is_read_from_its_part(store, monkeypatch):
    # read_verified saw the per-run file, then a compaction moved it into a part before
    # the read: the run is read from the part, not reported missing
    from fddflight.store import traces

    ids = _ids(store)
    want = read_trace(store, ids[0]).column("u_deg").to_numpy()
    real = traces.verified_bytes

    def compacted_first(path, run_id, record):
        compact(store)
        return real(path, run_id, record)

    monkeypatch.setattr(traces, "verified_bytes", compacted_first)
    table = read_verified(store, ids[0], ["u_deg"])
    assert not (store / "traces" / f"{ids[0]}.parquet").exists()
    assert (table.column("u_deg").to_numpy() == want).all()


def test_regression_an_older_view_read_the_index_metadata_again_per_run(store, monkeypatch):
    # the metadata cache was rebuilt whenever a view of another generation asked: threads
    # on an older view and on a newer one evicted each other, a read of every index file
    # per run; now each part's metadata is read once
    ids = _ids(store)
    half = ids[: len(ids) // 2]
    compact(store, run_ids=half)
    older = index_view(store)
    compact(store, run_ids=ids[len(half) :])
    reads = []
    real = parts_module._part_metadata

    def counting(path, part):
        reads.append((path.name, part))
        return real(path, part)

    monkeypatch.setattr(parts_module, "_part_metadata", counting)
    for rid in ids * 2:
        assert read_verified(store, rid, ["u_deg"], index=older).num_rows > 0
    assert sorted(reads) == sorted(set(reads)) and len(reads) == 2, reads  # 2 parts, once each


def test_a_read_keeps_the_metadata_of_its_own_part_only(store, monkeypatch):
    # a read of one trace held the metadata of every run of the store (3-5 KB a run:
    # 3-5 GB at 10^6); now the runs of its part, of the parts used last (META_CACHE_RUNS)
    import pyarrow.parquet as pq

    monkeypatch.setattr(parts_module, "_META_CACHE", type(parts_module._META_CACHE)())
    monkeypatch.setattr(parts_module, "META_CACHE_RUNS", 6)
    compact(store, max_runs=3)
    ids = _ids(store)
    (index_file,) = sorted((store / "trace_parts" / "_index").glob("*.parquet"))
    assert pq.ParquetFile(index_file).metadata.num_row_groups == 4  # one a part
    want = {rid: read_trace(store, rid).schema.metadata for rid in ids}
    parts_module._META_CACHE.clear()
    assert read_trace(store, ids[0]).schema.metadata == want[ids[0]]
    assert [len(v) for v in parts_module._META_CACHE.values()] == [3]
    for rid in ids:
        assert read_trace(store, rid).schema.metadata == want[rid]
    assert len(parts_module._META_CACHE) == 2


def test_an_index_of_one_row_group_is_still_read(store):
    # index files written before the ninth stop hold one row group for every part
    import pyarrow.parquet as pq

    compact(store, max_runs=3)
    ids = _ids(store)
    want = {rid: read_trace(store, rid) for rid in ids}
    (index_file,) = sorted((store / "trace_parts" / "_index").glob("*.parquet"))
    table = pq.read_table(index_file)
    pq.write_table(table, index_file)
    assert pq.ParquetFile(index_file).metadata.num_row_groups == 1
    parts_module._META_CACHE.clear()
    assert all(read_trace(store, rid).equals(want[rid]) for rid in ids)
    assert all(read_trace(store, rid).schema.metadata == want[rid].schema.metadata for rid in ids)


def test_regression_a_store_restarted_at_the_same_path_read_the_old_metadata(
    store, tmp_path, uncompacted, monkeypatch
):
    # the metadata cache was keyed by the index file's path and the part's name: a store
    # moved aside and made again at the same path (or a relative path read from another
    # folder) gave the old store's metadata
    import json

    import pyarrow as pa
    import pyarrow.parquet as pq

    compact(store)
    rid = _ids(store)[0]
    before = read_trace(store, rid).schema.metadata
    store.rename(tmp_path / "aside")
    shutil.copytree(uncompacted, store)
    compact(store)
    (index_file,) = sorted((store / "trace_parts" / "_index").glob("*.parquet"))
    table = pq.read_table(index_file)
    marked = [
        json.dumps({**json.loads(m), "fddflight.marker": '"B"'})
        for m in table["metadata"].to_pylist()
    ]
    table = table.set_column(table.schema.get_field_index("metadata"), "metadata", pa.array(marked))
    pq.write_table(table, index_file)
    after = read_trace(store, rid).schema.metadata
    assert b"fddflight.marker" not in before and after[b"fddflight.marker"] == b'"B"'
    monkeypatch.chdir(store.parent)  # the same store through a relative path
    assert read_trace("store", rid).schema.metadata == after
