"""Helpers of the object-store tests (``tests/test_store_s3.py``): moto's S3 server on
loopback, the bucket's objects, and comparing a store on it with a local folder."""

from __future__ import annotations

import io
import json
import re
import socket
import threading
import time
from pathlib import Path
from typing import Any

import pandas as pd
import pytest

from fddflight.store import NONDETERMINISTIC_COLUMNS

boto3 = pytest.importorskip("boto3")
s3fs = pytest.importorskip("s3fs")
moto_server = pytest.importorskip("moto.server")

BUCKET = "fdd-results"
CREDENTIALS = {"AWS_ACCESS_KEY_ID": "testing", "AWS_SECRET_ACCESS_KEY": "testing"}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_server(port: int) -> Any:
    """A moto S3 server on 127.0.0.1:``port`` (moto's buckets live in this process:
    every server of it serves the same buckets)."""
    server = moto_server.ThreadedMotoServer(ip_address="127.0.0.1", port=port, verbose=False)
    server.start()
    return server


def forget_clients() -> None:
    """Drop cached S3 clients: the next call reads the environment again."""
    s3fs.S3FileSystem.clear_instance_cache()


def s3_client() -> Any:
    return boto3.client("s3")


def bucket_objects(prefix: str) -> dict[str, bytes]:
    """Every object below ``prefix`` of the bucket, by key relative to it (as listed,
    less those gone by the time they are read)."""
    client = s3_client()
    out: dict[str, bytes] = {}
    pages = client.get_paginator("list_objects_v2").paginate(Bucket=BUCKET, Prefix=prefix + "/")
    for page in pages:
        for item in page.get("Contents", []):
            key = item["Key"]
            try:
                body = client.get_object(Bucket=BUCKET, Key=key)["Body"].read()
            except client.exceptions.NoSuchKey:
                continue  # removed since the listing (a campaign writing: its lock released)
            out[key[len(prefix) + 1 :]] = body
    return out


def files_below(path: Path) -> list[Path]:
    return [p for p in Path(path).rglob("*") if p.is_file()]


def local_files(root: Path, below: str) -> dict[str, bytes]:
    """Every file of the local store ``root`` below ``below``, by path relative to ``root``."""
    base = Path(root) / below
    return {
        p.relative_to(root).as_posix(): p.read_bytes()
        for p in sorted(base.rglob("*"))
        if p.is_file() and not p.name.startswith(".")
    }


def _is_record(key: str) -> bool:
    return re.search(r"(^|/)runs/[^/]+\.json$", key) is not None


def same_records(remote: dict[str, bytes], local: dict[str, bytes], drop: set[str]) -> int:
    """The run records (``runs/*.json``) of two stores are the same runs, equal but for
    the columns ``drop``; how many there are."""
    names = sorted(k for k in local if _is_record(k))
    assert names and names == sorted(k for k in remote if _is_record(k))
    for name in names:
        a, b = json.loads(remote[name]), json.loads(local[name])
        assert {k: v for k, v in a.items() if k not in drop} == {
            k: v for k, v in b.items() if k not in drop
        }, name
    return len(names)


#: what differs between two executions of a stage: times, hosts, where it ran
VOLATILE = {"seconds", "wall_time_s", "parent_cpu_s", "simulation_wall_time_s", "jobs"}
#: files of a stage's folder compared without their volatile fields (all others: bytes)
NOT_BYTES = {"summary.json", "manifest.json", "stage.json", "runs.parquet"}


def steady(obj: Any) -> Any:
    """``obj`` without the :data:`VOLATILE` keys, at any depth."""
    if isinstance(obj, dict):
        return {k: steady(v) for k, v in obj.items() if k not in VOLATILE}
    if isinstance(obj, list):
        return [steady(v) for v in obj]
    return obj


def same_stage_folder(remote: dict[str, bytes], local: Path, stage: str) -> int:
    """The folder ``stage/`` of the object store equals the local store's: the same
    files; traces, tables and per-eta JSON byte for byte (etas/*.json but for the
    searches' seconds), records and summaries but for times and workers. Its runs."""
    mine = local_files(local, stage)
    theirs = {k: v for k, v in remote.items() if k.startswith(f"{stage}/")}
    assert sorted(theirs) == sorted(mine)
    drop = set(NONDETERMINISTIC_COLUMNS)
    n = same_records(theirs, mine, drop)
    for key, body in mine.items():
        name = key.rsplit("/", 1)[-1]
        if f"{stage}/runs/" in key:
            continue
        if name == "runs.parquet":
            a, b = (
                pd.read_parquet(io.BytesIO(x)).drop(columns=list(drop)) for x in (theirs[key], body)
            )
            pd.testing.assert_frame_equal(a, b)
        elif name in NOT_BYTES or f"{stage}/etas/" in key:
            if name not in ("manifest.json", "stage.json"):  # times of writing
                assert steady(json.loads(theirs[key])) == steady(json.loads(body)), key
        else:
            assert theirs[key] == body, key
    return n


def stop_when_written(servers: dict[str, Any], url: str, prefix: str) -> threading.Thread:
    """A thread that stops ``servers[url]`` (an S3 server) once a key below ``prefix``
    exists (or after a minute)."""
    client = s3_client()

    def watch() -> None:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if client.list_objects_v2(Bucket=BUCKET, Prefix=prefix, MaxKeys=1).get("KeyCount"):
                break
            time.sleep(0.05)
        servers[url].stop()

    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    return thread


def without_names(text: bytes | str, *roots: Any) -> str:
    """``text`` with the store's name (folder or URL), times of writing and durations
    taken out."""
    text = text.decode() if isinstance(text, bytes) else text
    for root in roots:
        text = text.replace(str(root), "ROOT")
    text = re.sub(r'time="[0-9.]+"', 'time="T"', text)  # JUnit's seconds
    return re.sub(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d(\+00:00|[+-]\d{4})?", "TIME", text)
