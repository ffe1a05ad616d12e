"""Crash-safe file writes: a temporary name in the same directory, fsync, os.replace.

A reader (or a resumed campaign) therefore sees either the old file, the complete new
file or nothing, never a truncated one, whatever kills the writer. Temporary files
are dot-files named ``.<final name>.<host>.<pid>.<random>.tmp``: pyarrow, pandas and
DuckDB globs (``*.parquet``) never pick them up, and :func:`clean_temp_files` can tell
whose they are.
"""

from __future__ import annotations

import contextlib
import errno
import os
import secrets
import socket
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

from fddflight.store._killpoint import kill_point
from fddflight.store.integrity import WritebackFailed, digest, disk_errors

TEMP_SUFFIX = ".tmp"

#: a run's per-run trace and record are renamed into place without fsync (``durable``
#: False): a power loss can lose the runs finished in the last seconds before it (the
#: kernel writes dirty pages back within about 30 s), and a rerun finds each of them
#: missing or failing its record's checksum and flies it again. No result is ever
#: wrong, and the four fsyncs were about 2 ms of a 60 s run's 50-60. What summarises
#: them is written only after :func:`sync_filesystem` (``runs.parquet``, a stage's
#: stamp), and compaction fsyncs its parts before it removes a per-run file.
RUN_FILES_DURABLE = False


#: errno values of a ``syncfs`` that cannot be used here (none, or not on this file):
#: ``os.sync`` instead. Any other failure is a write-back error.
_NO_SYNCFS = frozenset({errno.ENOSYS, errno.EINVAL, errno.EBADF, errno.EOPNOTSUPP})
#: a descriptor of each watched folder, open since its store was locked (:func:`watched`)
_WATCHED: dict[str, int] = {}


@contextlib.contextmanager
def watched(path: Path | str) -> Iterator[None]:
    """Keep a descriptor of the local folder ``path`` open meanwhile, so that
    :func:`sync_filesystem` on it reports every write-back error since: Linux reports
    an error to each descriptor open when it happened, but to one opened later only if
    no other ``syncfs`` has seen it yet. Nested uses share one descriptor."""
    key = os.path.abspath(path) if isinstance(path, (str, Path)) else None
    fd = None
    if key is not None and key not in _WATCHED:
        with contextlib.suppress(OSError):
            fd = _WATCHED[key] = os.open(key, os.O_RDONLY)
    try:
        yield
    finally:
        if fd is not None:
            del _WATCHED[key]
            os.close(fd)


def sync_filesystem(path: Path | str, what: str = "") -> None:
    """Write back every dirty page of the filesystem holding ``path`` (Linux ``syncfs``;
    elsewhere ``os.sync``): the barrier between files written without fsync (a run's
    per-run files, figures) and a durable file that names them (``what``, for the
    error). No-op for a path that is not a local directory (an object store's PUTs are
    durable).

    Raises
    ------
    WritebackFailed
        The filesystem says pages were not written back since ``path`` was
        :func:`watched` (or opened here): an I/O error, no space, a lost server (Linux
        reports them through ``syncfs`` since 5.8); the durable file must not be written.
    """
    if not isinstance(path, (str, Path)):
        return
    key = os.path.abspath(path)
    fd = _WATCHED.get(key)
    own = fd is None
    if own:
        try:
            fd = os.open(key, os.O_RDONLY)
        except OSError:
            return
    try:
        failed = _syncfs(fd) if _syncfs is not None else errno.ENOSYS
    finally:
        if own:
            os.close(fd)
    if failed == 0:
        return
    if failed not in _NO_SYNCFS:
        raise WritebackFailed(str(path), failed, what)
    if hasattr(os, "sync"):
        os.sync()


def _load_syncfs() -> Callable[[int], int] | None:
    # glibc's syncfs(2), which the os module does not wrap: only the store's filesystem,
    # where os.sync() would wait for every filesystem's dirty pages. Returns 0 or errno.
    try:
        import ctypes

        syncfs = ctypes.CDLL(None, use_errno=True).syncfs
    except (OSError, AttributeError):
        return None

    def call(fd: int) -> int:
        return 0 if syncfs(fd) == 0 else ctypes.get_errno()

    return call


_syncfs = _load_syncfs()
_HOST = socket.gethostname().replace(".", "_") or "host"


def temp_path(path: Path) -> Path:
    """A fresh temporary name beside ``path``."""
    return path.with_name(f".{path.name}.{_HOST}.{os.getpid()}.{secrets.token_hex(4)}{TEMP_SUFFIX}")


def fsync_dir(directory: Path) -> None:
    """Make a rename in ``directory`` durable (no-op where directories cannot be opened)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:  # pragma: no cover - e.g. Windows
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover - some filesystems refuse fsync on a directory
        pass
    finally:
        os.close(fd)


def atomic_write_with(
    path: Path, write: Callable[[Path], None], *, durable: bool = True, size: int | None = None
) -> None:
    """Call ``write(tmp)`` to produce the file at a temporary name, then rename it to ``path``.

    ``write`` must create the file at the path it is given. With ``durable`` the file
    is fsync'd before the rename and the directory after it, so that a power loss
    keeps it too; without, the rename is as atomic for every reader and against any
    crash of a process, and the kernel writes the file back in its own time (a
    run's per-run files: ``docs/store.md``, "Durability"). A full disk (or
    a read-only filesystem) raises :class:`~fddflight.store.integrity.DiskFull` naming
    the folder (and ``size``, the bytes being written, as the space needed); the
    old file, if any, is kept and no temporary file is left.
    """
    path = Path(path)
    tmp = temp_path(path)
    try:
        with disk_errors(path.parent, needed=size, what=path.name):
            write(tmp)
            if durable:
                fd = os.open(tmp, os.O_RDONLY)
                try:
                    os.fsync(fd)
                finally:
                    os.close(fd)
            os.replace(tmp, path)
    except BaseException:
        try:
            tmp.unlink()
        except FileNotFoundError:
            pass
        raise
    if durable:
        fsync_dir(path.parent)


def atomic_write_bytes(path: Path, data: bytes, *, durable: bool = True) -> None:
    """Write ``data`` to ``path`` atomically."""

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            f.write(data)

    atomic_write_with(path, write, durable=durable, size=len(data))


def pid_alive(pid: int) -> bool:
    """Whether ``pid`` runs; a zombie (killed, not yet reaped) counts as dead."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # pragma: no cover - exists, owned by someone else
        return True
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            state = f.read().rsplit(b")", 1)[1].split()[0]
    except (OSError, IndexError):
        return True  # no procfs: trust kill(0)
    return state not in (b"Z", b"X")


def clean_temp_files(directory: Path, *, stale_after_s: float = 600.0) -> int:
    """Remove temporary files left by killed writers; return how many were removed.

    A temporary file is removed when its writer ran on this host and is no longer
    alive, or when it has not been touched for ``stale_after_s`` (a writer on
    another host of a cluster sharing the filesystem).
    """
    if not isinstance(directory, str | os.PathLike):
        return 0  # an object store: PUTs are atomic, no temporary objects are made
    directory = Path(directory)
    if not directory.is_dir():
        return 0
    removed = 0
    now = time.time()
    with os.scandir(directory) as entries:
        for entry in entries:
            name = entry.name
            if not (name.startswith(".") and name.endswith(TEMP_SUFFIX)):
                continue
            parts = name[: -len(TEMP_SUFFIX)].rsplit(".", 3)
            dead = False
            if len(parts) == 4 and parts[1] == _HOST and parts[2].isdigit():
                dead = not pid_alive(int(parts[2]))
            try:
                stale = now - entry.stat().st_mtime > stale_after_s
            except FileNotFoundError:
                continue
            if dead or stale:
                try:
                    os.unlink(entry.path)
                    removed += 1
                except FileNotFoundError:
                    pass
    return removed


def remove_unchanged(folder: Path, files: Iterable[tuple[Path, str]], step: str) -> int:
    """Remove each file of ``folder`` whose bytes still have the checksum given with it
    (a file written again since holds a newer result and stays), then make the removals
    durable; the number removed. ``step`` names one removal for the kill tests
    (:func:`~fddflight.store._killpoint.kill_point`)."""
    removed = 0
    for path, checksum in files:
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            continue
        if digest(data) != checksum:
            continue
        path.unlink()
        removed += 1
        kill_point(step)
    if removed:
        fsync_dir(folder)
    return removed
