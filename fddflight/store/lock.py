"""One writing campaign per store: the ``.lock`` of a results folder or prefix.

- **Local folder.** ``flock`` on ``<root>/.lock`` (the holder's pid written in it). The
  kernel drops the lock when the holder dies, however it dies; ``flock`` is per
  machine (on a cluster, start the campaign from one place).
- **Object store.** An object ``<prefix>/.lock`` holding JSON: ``owner``, ``host``,
  ``pid``, ``acquired`` (UTC time) and a random ``token``. It is created with a
  conditional PUT (``If-None-Match: *``, fsspec's ``mode="create"``), which AWS S3,
  MinIO and moto perform atomically: of two campaigns starting at the same instant
  exactly one gets it. An object store has no lease a dead process gives back: the lock
  of a killed campaign stays. A campaign on the same host removes it when that pid is
  no longer alive; from another host it is refused with the holder, its host and age,
  and the user deletes the object when that campaign is gone. The lock does not fence
  a worker of a campaign still running (nothing on an object store can).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import secrets
import socket
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from fddflight.store._atomic import pid_alive
from fddflight.store._fs import Location, ObjectPath, remote_errors
from fddflight.store.errors import StoreError
from fddflight.store.integrity import disk_errors

LOCK = ".lock"
#: times a refused local flock is asked again, 10 ms apart (see _local_hold)
_PROBE_RETRIES = 3
_HOST = socket.gethostname() or "host"


class StoreInUse(StoreError):
    """Another fddflight campaign holds the store's lock (or is creating the folder)."""


def _in_use(root: Location, holder: str) -> StoreInUse:
    return StoreInUse(f"{root} is in use by another fddflight campaign ({holder})")


# --------------------------------------------------------------------------- local


def _local_holder(root: Path) -> str | None:
    import fcntl

    path = root / LOCK
    if not path.exists():
        return None
    fd = os.open(path, os.O_RDWR)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            pid = os.pread(fd, 64, 0).decode(errors="replace").strip() or "?"
            return f"pid {pid}"
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


@contextlib.contextmanager
def _local_hold(root: Path) -> Iterator[None]:
    import fcntl

    path = root / LOCK
    with disk_errors(root, what=LOCK):
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    for attempt in range(_PROBE_RETRIES + 1):
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            break
        except BlockingIOError:
            # a holder, or another campaign's holder() probe (it keeps the lock for
            # microseconds): ask again a few times before calling the folder in use
            if attempt == _PROBE_RETRIES:
                holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "?"
                os.close(fd)
                raise _in_use(root, f"pid {holder}") from None
            time.sleep(0.01)
    try:
        with disk_errors(root, what=LOCK):
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    except BaseException:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)
        raise
    try:
        yield
    finally:
        os.ftruncate(fd, 0)
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


# --------------------------------------------------------------------------- object store


def _read_remote(path: ObjectPath) -> dict[str, Any] | None:
    try:
        doc = json.loads(path.read_bytes())
    except FileNotFoundError:
        return None
    except ValueError:
        return {"owner": "?", "host": "?", "pid": "?", "acquired": "?"}
    return doc if isinstance(doc, dict) else {}


def _describe(doc: dict[str, Any]) -> str:
    return (
        f"pid {doc.get('pid', '?')} on host {doc.get('host', '?')}, "
        f"since {doc.get('acquired', '?')}"
    )


def _dead_here(doc: dict[str, Any]) -> bool:
    """A lock left by a process of this host that is gone (a killed campaign)."""
    pid = doc.get("pid")
    return doc.get("host") == _HOST and isinstance(pid, int) and not pid_alive(pid)


def _remote_holder(root: ObjectPath) -> str | None:
    path = root / LOCK
    doc = _read_remote(path)
    if doc is None or _dead_here(doc):
        return None
    return f"{_describe(doc)}; if no campaign runs there any more, delete {path}"


def _create(path: ObjectPath, data: bytes) -> bool:
    """PUT ``data`` at ``path`` only if no object is there; False when one is."""
    with remote_errors(str(path)):
        try:
            path.fs.pipe_file(path.key, data, mode="create")
        except FileExistsError:
            return False
    return True


@contextlib.contextmanager
def _remote_hold(root: ObjectPath) -> Iterator[None]:
    path = root / LOCK
    token = secrets.token_hex(8)
    doc = {
        "owner": "fddflight campaign",
        "host": _HOST,
        "pid": os.getpid(),
        "acquired": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "token": token,
    }
    data = (json.dumps(doc) + "\n").encode()
    if not _create(path, data):
        held = _read_remote(path) or {}
        if not _dead_here(held):
            raise _in_use(root, _remote_holder(root) or _describe(held))
        path.unlink(missing_ok=True)  # left by a killed campaign of this host
        if not _create(path, data):
            raise _in_use(root, _describe(_read_remote(path) or {}))
    try:
        yield
    finally:
        with contextlib.suppress(Exception):  # never mask the campaign's own outcome
            mine = _read_remote(path)
            if mine is not None and mine.get("token") == token:
                path.unlink(missing_ok=True)


# --------------------------------------------------------------------------- both


@contextlib.contextmanager
def shared(root: Location) -> Iterator[None]:
    """Hold ``root``'s lock shared for the block (local folders; a no-op on an object
    store, whose stores are never compacted).

    For a stage that reads and writes a store beside other processes of its kind, such
    as the C_LF runs of ``clf/`` that any number of ``fddflight tune`` share: shared
    holders never exclude each other, but an exclusive :func:`hold` (a compaction of
    that store) is refused while one holds it, and a shared holder waits for one to
    end (a compaction takes seconds). The folder is created when it is missing.
    """
    if isinstance(root, ObjectPath):
        yield
        return
    import fcntl

    with disk_errors(root, what=LOCK):
        root.mkdir(parents=True, exist_ok=True)
        fd = os.open(root / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_SH)
        yield
    finally:
        os.close(fd)  # drops the lock


def holder(root: Location) -> str | None:
    """Who holds ``root``'s lock (``pid N`` or ``pid N on host H, since T``), else None."""
    if isinstance(root, ObjectPath):
        return _remote_holder(root)
    return _local_holder(root)


@contextlib.contextmanager
def hold(root: Location) -> Iterator[None]:
    """Hold ``root``'s lock for the block; :class:`StoreInUse` when another holds it."""
    ctx = _remote_hold(root) if isinstance(root, ObjectPath) else _local_hold(root)
    with ctx:
        yield


__all__ = ["LOCK", "StoreInUse", "hold", "holder", "shared"]
