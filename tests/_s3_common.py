"""Helpers of the object-store tests (``tests/test_store_s3.py``): moto's S3 server on
loopback, the bucket's objects, the environment of the S3 clients."""

from __future__ import annotations

import json
import re
import socket
from pathlib import Path
from typing import Any

import pytest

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
    """Every object below ``prefix`` of the bucket, by key relative to it."""
    client = s3_client()
    out: dict[str, bytes] = {}
    pages = client.get_paginator("list_objects_v2").paginate(Bucket=BUCKET, Prefix=prefix + "/")
    for page in pages:
        for item in page.get("Contents", []):
            key = item["Key"]
            body = client.get_object(Bucket=BUCKET, Key=key)["Body"].read()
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
