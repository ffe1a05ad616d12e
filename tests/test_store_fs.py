"""The store's filesystem layer: which locations are local, how an ``ObjectPath`` is named,
and the generic operations on an fsspec filesystem (fsspec's in-memory one; the S3
server test is tests/test_store_s3.py)."""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from fddflight.store import ObjectPath, Store, is_remote, location
from fddflight.store._fs import (
    exists,
    listdir,
    read_bytes,
    remove,
    size,
    write_bytes_atomic,
    write_with,
)


def test_locations_local_and_remote(tmp_path):
    assert location(str(tmp_path)) == tmp_path and location(tmp_path) == tmp_path
    assert location(f"file://{tmp_path}") == tmp_path
    assert location("results/x") == Path("results/x")
    p = location("s3://bucket/pre/fix/")
    assert isinstance(p, ObjectPath) and str(p) == "s3://bucket/pre/fix" and is_remote(p)
    assert not is_remote("results/x") and not is_remote(f"file://{tmp_path}")
    t = p / "traces" / "run-1.parquet"
    assert (t.name, t.stem, t.suffix, str(t.parent)) == (
        "run-1.parquet",
        "run-1",
        ".parquet",
        "s3://bucket/pre/fix/traces",
    )
    assert t.relative_to(p).as_posix() == "traces/run-1.parquet" and p.bucket == "bucket"
    assert str(t.with_suffix(".json")) == "s3://bucket/pre/fix/traces/run-1.json"
    with pytest.raises(ValueError):
        p.relative_to(t)
    with pytest.raises(TypeError):
        Path(p)  # never a local folder named "s3:"


def test_operations_on_an_fsspec_filesystem():
    root = location("memory://fddflight-test/store")
    assert listdir(root) == [] and not exists(root / "a.json") and size(root / "a.json") is None
    write_bytes_atomic(root / "runs" / "a.json", b"{}\n")
    write_bytes_atomic(root / "runs" / ".b.json.tmp", b"x")
    assert [e.name for e in listdir(root / "runs", suffix=".json")] == ["a.json"]
    assert size(root / "runs" / "a.json") == 3 and read_bytes(root / "runs" / "a.json") == b"{}\n"
    table = pa.table({"x": [1.0, 2.0]})
    write_with(root / "t.parquet", lambda sink: pq.write_table(table, sink))
    assert pq.read_table(pa.BufferReader(read_bytes(root / "t.parquet"))).equals(table)
    assert [p.name for p in root.glob("*.parquet")] == ["t.parquet"]
    remove(root / "t.parquet")
    remove(root / "t.parquet")  # nothing there: no error
    assert not exists(root / "t.parquet")
    with pytest.raises(FileNotFoundError):
        read_bytes(root / "t.parquet")


def test_a_store_on_an_fsspec_filesystem_is_created_and_reopened():
    url = "memory://fddflight-test/created"
    store = Store.open_for(url, name="x", scenario={"name": "x"}, scenario_hash="h" * 64)
    assert isinstance(store.root, ObjectPath)
    assert Store.open(url).manifest["scenario_hash"] == "h" * 64
    with store.locked():
        assert exists(location(url) / ".lock")
    assert not exists(location(url) / ".lock")
    assert store.status().expected is None and store.consolidate()[1] == 0


def test_regression_a_refused_connection_on_port_33403_was_access_denied():
    """explain() matched "403" inside the endpoint's port number (CI: a dead endpoint on
    127.0.0.1:33403 was reported as refused credentials); 403 counts only on its own."""
    from fddflight.store._fs import explain

    refused = ConnectionError(
        'Could not connect to the endpoint URL: "http://127.0.0.1:33403/b/manifest.json"'
    )
    assert explain(refused).startswith("cannot reach the object store's endpoint")
    forbidden = PermissionError("An error occurred (403) when calling the HeadObject operation")
    assert explain(forbidden).startswith("access denied: check the credentials")
    assert explain(OSError("something else")) == "OSError: something else"


def test_records_of_an_object_store_are_read_in_threads_in_run_id_order(monkeypatch):
    import threading

    import fddflight.store.records as records_mod
    from fddflight.store import iter_records, write_record

    root = location("memory://fddflight-test/records")
    ids = [f"run-{i:04d}" for i in range(300)]
    for i, rid in enumerate(reversed(ids)):  # written out of order
        write_record(root, {"run_id": rid, "status": "ok", "max_theta": float(i)})
    write_bytes_atomic(root / "runs" / "run-0100x.json", b'{"run_id": "other", "status": "ok"}')
    write_bytes_atomic(root / "runs" / "run-0200x.json", b"{not json")
    serial = list(records_mod.parsed_records(records_mod.record_files(root), threads=1))
    readers: set[int] = set()
    parse = records_mod.parse_record

    def parse_noting_thread(path):
        readers.add(threading.get_ident())
        threading.Event().wait(0.002)  # a request's latency: the pool's threads overlap
        return parse(path)

    monkeypatch.setattr(records_mod, "parse_record", parse_noting_thread)
    monkeypatch.setattr(records_mod, "SCAN_CHUNK", 64)  # several chunks
    threaded = list(iter_records(root))
    assert [r["run_id"] for r in threaded] == ids  # sorted; the two invalid left out
    assert threaded == serial
    assert len(readers) > 1 and threading.get_ident() not in readers
