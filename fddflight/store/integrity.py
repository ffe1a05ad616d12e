"""What keeps a store honest: trace checksums, a full disk, and paths checked up front.

- **Checksums.** :func:`write_trace <fddflight.store.traces.write_trace>` hashes the
  bytes it writes (XXH3-128, :data:`CHECKSUM_KEY` in the run's record) and turns
  Parquet page checksums on. Every reader goes through :func:`verified_bytes`, which
  reads the file once, checks its size and hash against the record and raises
  :class:`TraceCorrupt` (naming the run and its flight condition) on a mismatch; the
  Parquet reader then checks the page checksums.
- **A full disk.** :func:`disk_errors` turns an ``OSError`` with errno ENOSPC, EDQUOT
  or EROFS into :class:`DiskFull`, whose ``str()`` is one line naming the folder and
  the free space needed. It carries ``stop_execution = True``: the executor stops the
  whole execution at once instead of recording the run as failed. A write-back the
  filesystem reports failed (``store._atomic.sync_filesystem``) is
  :class:`WritebackFailed`, with the same flag.
- **Paths.** :func:`check_out_dir` refuses a results folder that cannot be created
  (an existing file, a path below a file, an unwritable parent) before anything is
  written.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import os
import shutil
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import xxhash

from fddflight.scenario.naming import run_name

#: the record key holding ``<algorithm>:<hex digest>`` of the trace file's bytes
CHECKSUM_KEY = "trace_checksum"
#: the algorithm new traces get: XXH3-128 (about 35 GB/s here, against 1.5 GB/s for
#: SHA-256 with SHA-NI; corruption, not tampering, is what it guards against)
ALGORITHM = "xxh3_128"
#: every algorithm a record may name (``sha256`` for whoever wants a cryptographic one)
ALGORITHMS: dict[str, Callable[[bytes | memoryview], str]] = {
    "xxh3_128": lambda data: xxhash.xxh3_128(data).hexdigest(),
    "sha256": lambda data: hashlib.sha256(data).hexdigest(),
}
#: errno values that mean "this folder cannot take more data"
DISK_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS})
#: record keys that say which flight a run is (in this order)

__all__ = [
    "CHECKSUM_KEY",
    "DISK_ERRNOS",
    "DiskFull",
    "TraceCorrupt",
    "WritebackFailed",
    "as_disk_full",
    "check_out_dir",
    "checksum_matches",
    "digest",
    "disk_errors",
    "flight_condition",
    "run_label",
    "trace_problem",
    "verified_bytes",
]


# --------------------------------------------------------------------------- checksums


def digest(data: bytes | memoryview, algorithm: str = ALGORITHM) -> str:
    """``<algorithm>:<hex digest>`` of ``data``, as a record stores it."""
    return f"{algorithm}:{ALGORITHMS[algorithm](data)}"


def checksum_matches(data: bytes | memoryview, expected: str) -> bool:
    """Whether ``data`` has the checksum ``expected`` (``<algorithm>:<hex>``)."""
    algorithm, _, _ = expected.partition(":")
    if algorithm not in ALGORITHMS:
        raise ValueError(f"unknown checksum algorithm {algorithm!r}")
    return digest(data, algorithm) == expected


def flight_condition(record: Mapping[str, Any] | None) -> str:
    """The run as people name it (:func:`fddflight.scenario.naming.run_name`:
    fault or maneuver, disturbance, flight condition)."""
    if not record:
        return "flight condition unknown"
    return run_name({k: v for k, v in record.items() if k != "run_id"}) or "unknown"


def run_label(run_id: str, record: Mapping[str, Any] | None) -> str:
    """``run <id> (<flight condition>)``: how every message names a run."""
    return f"run {run_id} ({flight_condition(record)})"


class TraceCorrupt(ValueError):
    """A trace whose bytes are not those its record noted; ``str()`` is one line."""

    def __init__(self, run_id: str, record: Mapping[str, Any] | None, reason: str):
        self.run_id = run_id
        self.record = dict(record or {})
        self.reason = reason
        super().__init__(f"trace of {run_label(run_id, record)} {reason}")

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (self.run_id, self.record, self.reason))


def trace_problem(data: bytes | None, record: Mapping[str, Any] | None) -> str | None:
    """Why the trace bytes ``data`` do not match ``record`` (None: they do).

    Checks what the record noted: the size (``trace_bytes``) and the checksum
    (:data:`CHECKSUM_KEY`); a record of an older store without a checksum is checked
    by size only (and by the Parquet page checksums when the file is parsed).
    """
    if data is None:
        return "is missing"
    if not record:
        return None
    size = record.get("trace_bytes")
    if size is not None and int(size) != len(data):
        return f"has {len(data)} bytes, its record says {int(size)} (truncated or replaced)"
    expected = record.get(CHECKSUM_KEY)
    try:
        if expected and not checksum_matches(data, str(expected)):
            return "does not match its checksum (corrupted on disk)"
    except ValueError as exc:
        return f"cannot be checked: {exc}"
    return None


def verified_bytes(path: Path | str, run_id: str, record: Mapping[str, Any] | None) -> bytes:
    """The bytes of the trace at ``path``, checked against ``record``.

    Raises
    ------
    TraceCorrupt
        The file is missing, has another size or another checksum than the record's.
    """
    from fddflight.store._fs import read_bytes

    try:
        data = read_bytes(path)
    except FileNotFoundError:
        data = None
    problem = trace_problem(data, record)
    if problem is not None:
        raise TraceCorrupt(run_id, record, problem)
    assert data is not None
    return data


# --------------------------------------------------------------------------- full disk


def _mb(nbytes: float) -> str:
    return f"{nbytes / 1e6:.1f} MB"


def free_bytes(folder: Path | str) -> int | None:
    """Bytes free for this user in ``folder`` (or its first existing ancestor)."""
    p = Path(folder)
    while not p.exists() and p != p.parent:
        p = p.parent
    try:
        st = os.statvfs(p)
    except OSError:
        return None
    return st.f_bavail * st.f_frsize


class DiskFull(OSError):
    """A write refused for want of space (ENOSPC, EDQUOT) or a read-only filesystem.

    ``str()`` is one line: the folder, what failed, the free space needed and what to
    do. ``stop_execution`` tells the executor to stop every run at once.
    """

    stop_execution = True

    def __init__(
        self,
        folder: str,
        code: int = errno.ENOSPC,
        needed: int | None = None,
        free: int | None = None,
        what: str = "",
    ):
        super().__init__(code, os.strerror(code))
        self.folder = str(folder)
        self.needed = needed
        self.free = free
        self.what = what

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (self.folder, self.errno, self.needed, self.free, self.what))

    def needing(self, needed: int | None, folder: str | os.PathLike[str] | None = None) -> DiskFull:
        """The same error with a better estimate of the space needed (or another folder)."""
        return DiskFull(
            str(folder or self.folder),
            self.errno,
            max(needed or 0, self.needed or 0) or None,
            self.free,
            self.what,
        )

    def __str__(self) -> str:
        if self.errno == errno.EROFS:
            return (
                f"{self.folder}: read-only filesystem{self.what}; finished work is kept: "
                "make it writable (or choose another folder) and rerun to resume"
            )
        need = f"needs about {_mb(self.needed)} free" if self.needed else "needs more free space"
        # measured when the message is made: after the failed write's temporary is gone
        free = free_bytes(self.folder) if self.free is None else self.free
        have = "" if free is None else f", {_mb(free)} free now"
        kind = "disk quota exceeded" if self.errno == errno.EDQUOT else "no space left on device"
        return (
            f"{self.folder}: {kind}{self.what} ({need}{have}); finished work is kept: "
            "free space and rerun the same command to resume"
        )


class WritebackFailed(OSError):
    """The filesystem reported that files written without fsync were not written back
    (``syncfs`` failed: EIO, ENOSPC, a lost server...): before a durable file names
    them, the command stops.

    ``str()`` is one line: the folder, what failed and what to do. ``stop_execution``
    as :class:`DiskFull` (the CLI's exit code for a disk that refuses writes).
    """

    stop_execution = True

    def __init__(self, folder: str, code: int = errno.EIO, what: str = ""):
        super().__init__(code, os.strerror(code))
        self.folder = str(folder)
        self.what = what

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (self.folder, self.errno, self.what))

    def __str__(self) -> str:
        fix = (
            "free space (or raise the quota)"
            if self.errno in (errno.ENOSPC, errno.EDQUOT)
            else "fix the disk"
        )
        return (
            f"{self.folder}: its filesystem failed to write back files ({self.strerror}), "
            f"so {self.what or 'the file naming them'} was not written and the latest runs "
            "may be lost: "
            f"{fix}, remount it (the page cache still holds what was not written) and rerun "
            "to resume (every run is checked, a lost one flown again)"
        )


def as_disk_full(
    exc: BaseException, folder: Path | str | None = None, needed: int | None = None
) -> DiskFull | None:
    """``exc`` as a :class:`DiskFull` when it is one (by errno), else None (a
    :class:`WritebackFailed` of any errno stays what it is)."""
    if isinstance(exc, DiskFull):
        return exc if needed is None and folder is None else exc.needing(needed, folder)
    if not isinstance(exc, OSError) or isinstance(exc, WritebackFailed):
        return None
    if exc.errno not in DISK_ERRNOS:
        return None
    name = getattr(exc, "filename", None)
    where = Path(folder) if folder is not None else Path(name).parent if name else Path(".")
    what = f" writing {Path(name).name}" if name else ""
    return DiskFull(str(where), exc.errno, needed, None, what)


@contextlib.contextmanager
def disk_errors(folder: Path | str, needed: int | None = None, what: str = "") -> Iterator[None]:
    """Turn a full-disk ``OSError`` raised inside into :class:`DiskFull` for ``folder``."""
    try:
        yield
    except (DiskFull, WritebackFailed):
        raise
    except OSError as exc:
        if exc.errno not in DISK_ERRNOS:
            raise
        raise DiskFull(
            str(folder), exc.errno, needed, None, f" writing {what}" if what else ""
        ) from None


# --------------------------------------------------------------------------- paths


def check_out_dir(root: Any) -> None:
    """Refuse a results folder that cannot be created or written; write nothing.

    On an object store (an fsspec URL), the endpoint, bucket and credentials are
    checked instead (:func:`fddflight.store._fs.check_object_store`, raising
    :class:`~fddflight.store.errors.ObjectStoreError`).

    Raises
    ------
    fddflight.store.StoreError
        One line: ``root`` exists and is a file; an ancestor is a file; the folder
        (or the ancestor it would be created in) is not writable.
    """
    from fddflight.store._fs import ObjectPath, check_object_store, location
    from fddflight.store.store import StoreError

    where = location(root)
    if isinstance(where, ObjectPath):
        check_object_store(where)
        return
    root = where
    if root.exists() and not root.is_dir():
        raise StoreError(f"{root}: exists and is not a directory; choose another --out")
    probe = root
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe != root and not probe.is_dir():
        raise StoreError(f"{root}: cannot create it: {probe} is a file, not a directory")
    if not os.access(probe, os.W_OK | os.X_OK):
        ro = _read_only(probe)
        why = "is on a read-only filesystem" if ro else "is not writable"
        target = root if probe == root else f"cannot create {root}: {probe}"
        raise StoreError(f"{target} {why}; choose another --out")


def refuse_newer(path: Path | str, version: Any, supported: int) -> None:
    """Refuse a store whose ``format_version`` is not an int up to ``supported``: one line."""
    from fddflight.store.store import StoreError

    if not isinstance(version, int) or isinstance(version, bool) or version > supported:
        raise StoreError(
            f"{path}: format_version {version!r} is not one this fddflight reads (up to "
            f"{supported}); upgrade fddflight to use this store"
        )


def _read_only(path: Path) -> bool:
    try:
        return bool(os.statvfs(path).f_flag & os.ST_RDONLY)
    except OSError:  # pragma: no cover
        return False


def remove_created(top: Path | None) -> None:
    """Remove ``top`` (a folder this process just created) after a failed creation."""
    if top is not None:
        shutil.rmtree(top, ignore_errors=True)


@dataclass(frozen=True)
class BadRun:
    """A run whose record does not parse or whose trace does not match it."""

    run_id: str
    record: Mapping[str, Any] | None
    reason: str

    def describe(self) -> str:
        """``run <id> (<flight condition>): <reason>``."""
        return f"{run_label(self.run_id, self.record)}: {self.reason}"


@dataclass
class Verification:
    """What :meth:`Store.verify` found: intact records by run id, and the bad runs."""

    records: dict[str, dict[str, Any]] = field(default_factory=dict)
    bad: list[BadRun] = field(default_factory=list)
