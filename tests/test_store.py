"""The results folder: atomic files, traces readable by pyarrow/pandas/DuckDB, records,
manifest guard against a changed scenario, consolidation, crash leftovers."""

from __future__ import annotations

import json
import os

import duckdb
import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.dataset as ds
import pyarrow.parquet as pq
import pytest

from fddflight.store import (
    ScenarioMismatch,
    Store,
    StoreError,
    atomic_write_bytes,
    consolidate,
    flatten,
    parse_record,
    read_trace,
    trace_metadata,
    write_record,
    write_trace,
)
from fddflight.store._atomic import _HOST, clean_temp_files, temp_path


def _columns(n: int, offset: float = 0.0) -> dict[str, np.ndarray]:
    t = np.arange(n) * (1 / 120)  # the plant's t_s: n * dt, as the store derives it
    return {
        "t_s": t,
        "u_deg": np.sin(t) + offset,
        "x_deg": np.cos(t),
        "alarm": t > t[n // 2],
        "pos_limited": np.zeros(n, dtype=bool),
    }


def _store(tmp_path, h="h1", **kw):
    return Store.open_for(
        tmp_path / "res", name="demo", scenario={"name": "demo", "x": 1}, scenario_hash=h, **kw
    )


def _record(run_id, status="ok", **extra):
    return {"run_id": run_id, "status": status, "reason": "", **extra}


# --------------------------------------------------------------------------- atomic writes


def test_atomic_write_replaces_and_leaves_no_temp(tmp_path):
    path = tmp_path / "f.bin"
    atomic_write_bytes(path, b"one")
    atomic_write_bytes(path, b"two")
    assert path.read_bytes() == b"two"
    assert [p.name for p in tmp_path.iterdir()] == ["f.bin"]


def test_failed_write_keeps_the_old_file(tmp_path):
    from fddflight.store import atomic_write_with

    path = tmp_path / "f.bin"
    atomic_write_bytes(path, b"old")

    def boom(tmp):
        tmp.write_bytes(b"half")
        raise RuntimeError("killed half way")

    with pytest.raises(RuntimeError):
        atomic_write_with(path, boom)
    assert path.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["f.bin"]


def test_clean_temp_files_removes_dead_writers_only(tmp_path):
    dead = tmp_path / f".a.parquet.{_HOST}.999999999.abcd1234.tmp"  # no such pid
    dead.write_bytes(b"x")
    alive = temp_path(tmp_path / "b.parquet")  # this process: still writing
    alive.write_bytes(b"x")
    other = tmp_path / ".c.parquet.otherhost.123.abcd1234.tmp"  # recent, another host
    other.write_bytes(b"x")
    assert clean_temp_files(tmp_path) == 1
    assert not dead.exists() and alive.exists() and other.exists()
    os.utime(other, (0, 0))  # stale
    assert clean_temp_files(tmp_path) == 1
    assert not other.exists()


# --------------------------------------------------------------------------- traces


def test_trace_round_trip_and_metadata(tmp_path):
    cols = _columns(50)
    path, rows, nbytes, _ = write_trace(tmp_path, "r1", cols, {"run": {"seed": 3, "x": [1, 2]}})
    assert path == tmp_path / "traces" / "r1.parquet"
    assert rows == 50 and nbytes == path.stat().st_size
    assert pq.ParquetFile(path).metadata.row_group(0).column(1).compression == "ZSTD"
    table = read_trace(tmp_path, "r1")
    assert table.column_names == ["run_id", *cols]
    assert pa.types.is_dictionary(table.schema.field("run_id").type)
    assert set(table.column("run_id").to_pylist()) == {"r1"}
    np.testing.assert_array_equal(table.column("u_deg").to_numpy(), cols["u_deg"])
    assert table.column("alarm").type == pa.bool_()
    assert trace_metadata(path) == {"run": {"seed": 3, "x": [1, 2]}}
    # the same inputs give the same bytes
    first = path.read_bytes()
    write_trace(tmp_path, "r1", cols, {"run": {"x": [1, 2], "seed": 3}})
    assert path.read_bytes() == first


def test_trace_rejects_ragged_columns(tmp_path):
    from fddflight.store import TraceError

    with pytest.raises(TraceError, match="rows"):
        write_trace(tmp_path, "r", {"a": np.zeros(3), "b": np.zeros(4)})
    assert not (tmp_path / "traces" / "r.parquet").exists()


def test_traces_read_as_one_dataset_with_pyarrow_pandas_duckdb(tmp_path):
    for i, rid in enumerate(["ff-a-1", "ff-b-2", "f-c-3"]):
        write_trace(tmp_path, rid, _columns(10 + i, offset=i), {"run": {"i": i}})
    # a leftover temporary file must not be picked up by any reader
    (tmp_path / "traces" / f".x.parquet.{_HOST}.1.abcd.tmp").write_bytes(b"garbage")
    tdir = tmp_path / "traces"

    table = ds.dataset(tdir, format="parquet").to_table().unify_dictionaries()
    assert table.num_rows == 10 + 11 + 12
    assert "t_s" not in table.column_names  # derived by the store's reader, not stored
    counts = table.group_by("run_id").aggregate([("u_deg", "count")]).to_pydict()
    assert dict(zip(counts["run_id"], counts["u_deg_count"], strict=True)) == {
        "ff-a-1": 10,
        "ff-b-2": 11,
        "f-c-3": 12,
    }

    df = pd.read_parquet(tdir)
    assert len(df) == 33
    assert df.groupby("run_id", observed=True).size().to_dict() == {
        "f-c-3": 12,
        "ff-a-1": 10,
        "ff-b-2": 11,
    }
    assert df.loc[df.run_id == "f-c-3", "u_deg"].iloc[0] == pytest.approx(2.0)

    rows = duckdb.sql(
        f"SELECT run_id, count(*), max(u_deg) FROM read_parquet('{tdir}/*.parquet') "
        "GROUP BY run_id ORDER BY run_id"
    ).fetchall()
    assert [r[:2] for r in rows] == [("f-c-3", 12), ("ff-a-1", 10), ("ff-b-2", 11)]
    described = duckdb.sql(f"DESCRIBE SELECT * FROM read_parquet('{tdir}/*.parquet')").fetchall()
    types = {row[0]: row[1] for row in described}
    assert types["run_id"] == "VARCHAR" and types["alarm"] == "BOOLEAN"


# --------------------------------------------------------------------------- records


def test_flatten():
    assert flatten({"a": {"b": 1, "c": {"d": None}}, "e": [1, 2.5], "f": {}}) == {
        "a.b": 1,
        "a.c.d": None,
        "e": "[1, 2.5]",
        "f": None,
    }


def test_record_round_trip_strict_json(tmp_path):
    path = write_record(tmp_path, _record("r1", max_theta=float("nan"), x=float("inf"), n=3))
    raw = path.read_text()
    assert "NaN" not in raw and "Infinity" not in raw
    rec = parse_record(path)
    assert rec == {
        "run_id": "r1",
        "status": "ok",
        "reason": "",
        "max_theta": None,
        "x": None,
        "n": 3,
    }


@pytest.mark.parametrize(
    "content",
    [
        b"",
        b'{"run_id": "r1", "stat',
        b"[1, 2]",
        b'{"run_id": "other", "status": "ok"}',
        b'{"run_id": "r1", "status": "weird"}',
    ],
)
def test_bad_records_are_ignored(tmp_path, content):
    (tmp_path / "runs").mkdir()
    path = tmp_path / "runs" / "r1.json"
    path.write_bytes(content)
    assert parse_record(path) is None


def test_record_needs_known_status(tmp_path):
    from fddflight.store.records import RecordError

    with pytest.raises(RecordError):
        write_record(tmp_path, {"run_id": "r1", "status": "bogus"})


def test_consolidate_types_order_and_prefix_drop(tmp_path):
    write_record(tmp_path, _record("b", fault=None, amp=1, flag=True, label="x", wall_time_s=1.0))
    write_record(
        tmp_path,
        _record("a", "diverged", **{"fault.kind": "jam"}, amp=2.5, flag=False, label=3),
    )
    write_record(tmp_path, _record("c", "error", reason="boom"))
    path, rows = consolidate(tmp_path, types={"metric": pa.float64()}, batch_size=2)
    table = pq.read_table(path)
    assert rows == 3 and table.num_rows == 3
    assert table.column("run_id").to_pylist() == ["a", "b", "c"]
    names = table.column_names
    assert names[:3] == ["run_id", "status", "reason"]
    assert names[-7:] == [
        "wall_time_s",
        "worker",
        "finished_at",
        "trace_file",
        "trace_rows",
        "trace_bytes",
        "trace_checksum",
    ]
    assert "fault" not in names and "fault.kind" in names  # null prefix column dropped
    schema = table.schema
    assert schema.field("amp").type == pa.float64()
    assert schema.field("flag").type == pa.bool_()
    assert schema.field("label").type == pa.string()
    assert table.column("label").to_pylist() == ["3", "x", None]
    # a subset of ids
    _, rows = consolidate(tmp_path, run_ids=["a", "c", "zz"])
    assert rows == 2
    assert duckdb.sql(f"SELECT count(*) FROM '{path}'").fetchall() == [(2,)]


# --------------------------------------------------------------------------- the store


def test_manifest_created_with_versions_and_scenario(tmp_path):
    store = _store(tmp_path, extra={"expand_version": 1})
    manifest = json.loads((store.root / "manifest.json").read_text())
    assert manifest["name"] == "demo" and manifest["scenario_hash"] == "h1"
    assert manifest["scenario"] == {"name": "demo", "x": 1}
    assert manifest["expand_version"] == 1
    assert {"fddflight", "jsbsim", "python"} <= set(manifest["versions"])
    assert manifest["created"] and manifest["updated"]
    assert (store.root / "traces").is_dir() and (store.root / "runs").is_dir()


def test_reopen_same_scenario_keeps_results(tmp_path):
    store = _store(tmp_path)
    write_record(store.root, _record("r1"))
    store2 = _store(tmp_path)
    assert store2.finished() == {"r1": "ok"}
    assert store2.manifest["created"] == store.manifest["created"]


def test_changed_scenario_is_refused_in_one_line(tmp_path):
    store = _store(tmp_path)
    write_record(store.root, _record("r1"))
    with pytest.raises(ScenarioMismatch) as info:
        _store(tmp_path, h="h2")
    assert "--restart" in str(info.value) and "\n" not in str(info.value)
    assert Store.open(store.root).scenario_hash == "h1"  # untouched


def test_changed_expansion_version_is_refused(tmp_path):
    def open_(version):
        return Store.open_for(
            tmp_path / "res",
            name="d",
            scenario={},
            scenario_hash="h1",
            extra={"expand_version": version},
        )

    open_(1)
    open_(1)
    with pytest.raises(ScenarioMismatch, match="expand_version"):
        open_(2)


def test_restart_moves_the_old_folder_aside(tmp_path):
    store = _store(tmp_path)
    write_record(store.root, _record("r1"))
    fresh = _store(tmp_path, h="h2", restart=True)
    assert fresh.moved_aside is not None and fresh.moved_aside.name.startswith("res.old-")
    assert (fresh.moved_aside / "runs" / "r1.json").exists()  # nothing deleted
    assert fresh.finished() == {} and fresh.scenario_hash == "h2"
    assert fresh.manifest["previous"] == str(fresh.moved_aside)


def test_a_foreign_folder_is_never_used(tmp_path):
    (tmp_path / "res").mkdir()
    (tmp_path / "res" / "thesis.tex").write_text("precious")
    for restart in (False, True):
        with pytest.raises(StoreError, match="not a fddflight results folder"):
            _store(tmp_path, restart=restart)
    assert (tmp_path / "res" / "thesis.tex").read_text() == "precious"
    with pytest.raises(StoreError, match="not a fddflight results folder"):
        Store.open(tmp_path / "res")


def test_lock_refuses_a_second_writer(tmp_path):
    store = _store(tmp_path)
    with store.locked():
        with pytest.raises(StoreError, match="in use"):
            with _store(tmp_path).locked():
                pass
        with pytest.raises(StoreError, match="not moving it aside"):
            _store(tmp_path, h="h2", restart=True)
    with store.locked():  # released
        pass


def test_finished_ignores_broken_leftovers_and_retries_errors(tmp_path):
    store = _store(tmp_path)
    for rid in ("ok1", "trunc", "gone", "bad"):
        _, rows, nbytes, _ = write_trace(store.root, rid, _columns(20))
        write_record(
            store.root,
            _record(rid, trace_file=f"traces/{rid}.parquet", trace_rows=rows, trace_bytes=nbytes),
        )
    write_record(store.root, _record("err", "error", reason="boom"))
    write_record(store.root, _record("div", "diverged"))
    # what kill -9 and disk trouble leave behind
    trunc = store.trace_path("trunc")
    trunc.write_bytes(trunc.read_bytes()[:100])
    store.trace_path("gone").unlink()
    store.record_path("bad").write_bytes(b'{"run_id": "bad", "sta')
    leftover = store.traces_dir / f".x.parquet.{_HOST}.999999999.0000.tmp"
    leftover.write_bytes(b"half a trace")
    assert store.finished() == {"ok1": "ok", "div": "diverged"}
    assert store.finished(retry=()) == {"ok1": "ok", "div": "diverged", "err": "error"}
    assert store.clean_temp() == 1 and not leftover.exists()
    store.write_run_ids(["ok1", "trunc", "gone", "bad", "err", "div", "never"])
    st = store.status()
    assert st.expected == 7 and st.invalid == 3
    assert st.counts == {"ok": 1, "diverged": 1, "trim_failed": 0, "error": 1}
    assert st.missing == 4 and not st.complete


def test_local_traces_are_read_one_at_a_time_and_remote_ones_at_once(tmp_path, monkeypatch):
    # a local read is CPU under the GIL (threads only add contention); an object
    # store's waits on the network
    from fddflight.store import traces

    assert traces.read_threads(tmp_path) == 1
    assert traces.read_threads("s3://bucket/prefix") == traces.REMOTE_READ_THREADS > 1
    pools = []
    real = traces.ThreadPoolExecutor
    monkeypatch.setattr(traces, "ThreadPoolExecutor", lambda **kw: pools.append(kw) or real(**kw))
    for rid in ("a", "b"):
        traces.write_trace(tmp_path, rid, {"t_s": np.arange(3.0), "y_deg": np.ones(3)})
    got = traces.read_columns(tmp_path, ["a", "b"], ["y_deg"])
    assert [g["y_deg"].tolist() for g in got] == [[1.0] * 3] * 2 and pools == []
    traces.read_columns(tmp_path, ["a", "b"], ["y_deg"], threads=2)
    assert pools == [{"max_workers": 2}]
