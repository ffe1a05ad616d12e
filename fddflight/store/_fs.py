"""Where a store's bytes live: a local folder or a prefix on an object store.

Every store module does its I/O through the operations here, on a *location*: a
:class:`pathlib.Path` (a local folder) or an :class:`ObjectPath` (an fsspec URL such as
``s3://bucket/prefix``). :func:`location` makes one from what the user gave.

- **Local paths** keep the store's guarantees of :mod:`fddflight.store._atomic`
  exactly: a temporary dot-file in the same directory, fsync, ``os.replace``, the
  directory fsync'd.
- **Object stores** have no rename and no partial objects: a PUT is atomic (a reader
  sees the old object, the new one or none), so files are written directly, from
  memory. Listings are by prefix and carry each object's size; there are no
  directories (:meth:`ObjectPath.mkdir` does nothing) and no temporary files.

The operations: :func:`write_bytes_atomic`, :func:`write_with` (a writer such as
``pyarrow.parquet.write_table`` called on a temporary local path, or on an in-memory
sink for an object store), :func:`read_bytes`, :func:`listdir` (names and sizes),
:func:`size`, :func:`exists`, :func:`remove`.

Credentials and endpoint come from the standard environment, read by fsspec and the
object store's client (for S3: ``AWS_ACCESS_KEY_ID``, ``AWS_SECRET_ACCESS_KEY``,
``AWS_SESSION_TOKEN``, ``AWS_PROFILE``, ``AWS_ENDPOINT_URL`` or fsspec's
``FSSPEC_S3_ENDPOINT_URL``, or an fsspec config file); nothing of them is stored.
Listing caches are off: workers in other processes write into the same prefix.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import fnmatch
import os
import posixpath
import re
import types
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

from fddflight.store._atomic import atomic_write_bytes as _local_write_bytes
from fddflight.store._atomic import atomic_write_with as _local_write_with
from fddflight.store.errors import ObjectStoreError

__all__ = [
    "Entry",
    "Location",
    "ObjectPath",
    "aside_name",
    "check_object_store",
    "exists",
    "filesystem",
    "folder_stamp",
    "generation_order",
    "is_remote",
    "is_url",
    "listdir",
    "location",
    "mirror_dir",
    "read_bytes",
    "remote_errors",
    "remove",
    "size",
    "write_bytes_atomic",
    "write_with",
]

#: URL schemes that name a local folder (kept on the local, rename-based path)
_LOCAL_SCHEMES = ("file", "local")


def is_url(where: Any) -> bool:
    """True for a string ``scheme://...`` naming something other than a local file."""
    if isinstance(where, ObjectPath):
        return True
    if not isinstance(where, str) or "://" not in where:
        return False
    scheme = where.split("://", 1)[0].lower()
    return scheme.isidentifier() and scheme not in _LOCAL_SCHEMES


def location(where: str | os.PathLike[str] | ObjectPath) -> Location:
    """A :class:`Path` for a local folder, an :class:`ObjectPath` for an fsspec URL.

    ``file://`` URLs are local paths. An :class:`ObjectPath` is returned as it is.
    """
    if isinstance(where, ObjectPath | Path):
        return where
    if is_url(where):
        assert isinstance(where, str)
        protocol, _, rest = where.partition("://")
        return ObjectPath(protocol.lower(), rest.strip("/"))
    if isinstance(where, str) and where.startswith("file://"):
        return Path(where[len("file://") :])
    return Path(where)


def is_remote(where: Any) -> bool:
    """True when ``where`` (a location or what :func:`location` takes) is on an object store."""
    return is_url(where)


def filesystem(protocol: str, **options: Any) -> Any:
    """The fsspec filesystem of ``protocol``, listing caches off, configured from the
    environment (fsspec applies ``FSSPEC_<PROTOCOL>_<KEY>`` and its config files; the
    S3 client reads ``AWS_*``). fsspec keeps one instance per options and process."""
    try:
        import fsspec
    except ImportError:  # pragma: no cover - fsspec is a dependency
        raise ObjectStoreError(f"{protocol}://", "fsspec is not installed") from None
    try:
        fs = fsspec.filesystem(protocol, use_listings_cache=False, **options)
    except (ImportError, ValueError) as exc:
        raise ObjectStoreError(f"{protocol}://", _why(exc)) from None
    loop = getattr(fs, "loop", None)  # fsspec's event loop of an async filesystem
    if loop is not None and loop.get_exception_handler() is None:
        loop.set_exception_handler(_quiet_orphans)
    return fs


def _quiet_orphans(loop: Any, context: dict[str, Any]) -> None:
    """Drop the connection errors of orphaned upload tasks, report everything else.

    When the server goes away mid-upload, aiohttp leaves a task whose exception nobody
    awaits, and asyncio prints it with a traceback on stderr; the same failure reaches
    the store as :class:`ObjectStoreError` (one line) through the awaited request.
    """
    exc = context.get("exception")
    connection = isinstance(exc, OSError) or type(exc).__module__.startswith("aiohttp")
    if connection and "never retrieved" in str(context.get("message", "")):
        return
    loop.default_exception_handler(context)


def _why(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    first = text[0] if text else ""
    return f"{type(exc).__name__}: {first}" if first else type(exc).__name__


#: patterns in a client error's text -> what it means for the user. Not reaching the
#: endpoint is tested first, and the status code 403 only as a number of its own: an
#: endpoint on port 33403 that refused the connection was once "access denied" (CI).
_HINTS = (
    (
        r"could not connect|connect timeout|cannot connect|connection refused",
        "cannot reach the object store's endpoint (AWS_ENDPOINT_URL)",
    ),
    (r"nosuchbucket|bucket does not exist|specified bucket", "the bucket does not exist"),
    (
        r"invalidaccesskeyid|signaturedoesnotmatch|accessdenied|forbidden|(?<!\d)403(?!\d)",
        "access denied: check the credentials (AWS_ACCESS_KEY_ID, AWS_SECRET_ACCESS_KEY)",
    ),
    (r"unable to locate credentials|nocredentials", "no credentials found (AWS_ACCESS_KEY_ID)"),
)


def explain(exc: BaseException) -> str:
    """One line saying why an object-store call failed (for :class:`ObjectStoreError`)."""
    text = f"{type(exc).__name__} {exc}".lower()
    for pattern, hint in _HINTS:
        if re.search(pattern, text):
            return f"{hint} ({_why(exc)})"
    return _why(exc)


@contextlib.contextmanager
def remote_errors(url: str, *, missing_ok: bool = True) -> Iterator[None]:
    """Turn an object store client's failure into :class:`ObjectStoreError` naming ``url``.

    ``FileNotFoundError`` (no such object) passes through when ``missing_ok``, as it
    does for a local file; every other failure (refused credentials, an unreachable
    endpoint, a missing bucket) is one line.
    """
    try:
        yield
    except ObjectStoreError:
        raise
    except FileNotFoundError as exc:
        if missing_ok:
            raise
        raise ObjectStoreError(url, explain(exc)) from None
    except Exception as exc:  # noqa: BLE001 - the client's many error types, one line
        raise ObjectStoreError(url, explain(exc)) from None


class Entry(NamedTuple):
    """One name of a listing: its name, size in bytes (None for a folder) and mtime."""

    name: str
    size: int | None
    mtime: float | None
    is_dir: bool


def _mtime(info: dict[str, Any]) -> float | None:
    for key in ("LastModified", "mtime", "created", "last_modified"):
        value = info.get(key)
        if value is None:
            continue
        if hasattr(value, "timestamp"):
            return float(value.timestamp())
        with contextlib.suppress(TypeError, ValueError):
            return float(value)
    return None


@dataclass(frozen=True, order=True)
class ObjectPath:
    """A key (or a key prefix) on an object store, with the part of the
    :class:`pathlib.Path` API the stages use (``/``, ``name``, ``parent``, ``exists``,
    ``read_bytes``, ``glob``, ...). ``str()`` is the URL. It is no ``os.PathLike``:
    ``Path(obj)`` raises rather than writing to a local folder named ``s3:``."""

    protocol: str
    key: str

    # ---------------------------------------------------------------- naming
    def __str__(self) -> str:
        return f"{self.protocol}://{self.key}"

    def __repr__(self) -> str:
        return f"ObjectPath({str(self)!r})"

    def __truediv__(self, part: str | os.PathLike[str]) -> ObjectPath:
        part = os.fspath(part).strip("/")
        return ObjectPath(self.protocol, f"{self.key}/{part}" if part else self.key)

    def joinpath(self, *parts: str) -> ObjectPath:
        out = self
        for p in parts:
            out = out / p
        return out

    @property
    def name(self) -> str:
        return posixpath.basename(self.key)

    @property
    def stem(self) -> str:
        name = self.name
        i = name.rfind(".")
        return name[:i] if i > 0 else name

    @property
    def suffix(self) -> str:
        name = self.name
        i = name.rfind(".")
        return name[i:] if i > 0 else ""

    @property
    def parent(self) -> ObjectPath:
        head = posixpath.dirname(self.key)
        return ObjectPath(self.protocol, head or self.key)

    @property
    def parts(self) -> tuple[str, ...]:
        return (f"{self.protocol}://", *self.key.split("/"))

    def with_name(self, name: str) -> ObjectPath:
        return self.parent / name

    def with_suffix(self, suffix: str) -> ObjectPath:
        return self.with_name(self.stem + suffix)

    def relative_to(self, other: ObjectPath | str) -> Path:
        base = location(other) if isinstance(other, str) else other
        if not isinstance(base, ObjectPath) or base.protocol != self.protocol:
            raise ValueError(f"{self} is not below {other}")
        prefix = base.key.rstrip("/") + "/"
        if not self.key.startswith(prefix):
            raise ValueError(f"{self} is not below {other}")
        return Path(self.key[len(prefix) :])

    def as_posix(self) -> str:
        return str(self)

    @property
    def bucket(self) -> str:
        return self.key.split("/", 1)[0]

    # ---------------------------------------------------------------- I/O
    @property
    def fs(self) -> Any:
        return filesystem(self.protocol)

    def _info(self) -> dict[str, Any] | None:
        # not fs.exists(): it answers False for refused credentials and a dead endpoint
        with remote_errors(str(self)):
            try:
                return dict(self.fs.info(self.key))
            except FileNotFoundError:
                return None

    def exists(self) -> bool:
        return self._info() is not None

    def is_file(self) -> bool:
        info = self._info()
        return info is not None and info.get("type") != "directory"

    def is_dir(self) -> bool:
        info = self._info()
        return info is not None and info.get("type") == "directory"

    def mkdir(self, parents: bool = False, exist_ok: bool = False, mode: int = 0o777) -> None:
        """Nothing to do: an object store has prefixes, not folders."""

    def read_bytes(self) -> bytes:
        with remote_errors(str(self)):
            return bytes(self.fs.cat_file(self.key))

    def read_text(self, encoding: str = "utf-8") -> str:
        return self.read_bytes().decode(encoding)

    def write_bytes(self, data: bytes) -> int:
        """One PUT: atomic on an object store."""
        with remote_errors(str(self)):
            self.fs.pipe_file(self.key, bytes(data))
        return len(data)

    def write_text(self, text: str, encoding: str = "utf-8") -> int:
        return self.write_bytes(text.encode(encoding))

    def entries(self) -> list[Entry]:
        """The names directly below this prefix (dot-names included), with sizes."""
        with remote_errors(str(self)):
            try:
                infos = self.fs.ls(self.key, detail=True, refresh=True)
            except FileNotFoundError:
                return []
        out = []
        for info in infos:
            name = posixpath.basename(str(info.get("name", "")).rstrip("/"))
            if not name or str(info.get("name", "")).rstrip("/") == self.key:
                continue
            is_dir = info.get("type") == "directory"
            out.append(
                Entry(name, None if is_dir else int(info.get("size") or 0), _mtime(info), is_dir)
            )
        return sorted(out)

    def iterdir(self) -> Iterator[ObjectPath]:
        for e in self.entries():
            yield self / e.name

    def glob(self, pattern: str) -> Iterator[ObjectPath]:
        """Names directly below this prefix matching ``pattern`` (one level, as ``fnmatch``)."""
        if "/" in pattern:
            raise ValueError(f"ObjectPath.glob takes one level, not {pattern!r}")
        for e in self.entries():
            if fnmatch.fnmatchcase(e.name, pattern) and not (
                e.name.startswith(".") and not pattern.startswith(".")
            ):
                yield self / e.name

    def stat(self) -> types.SimpleNamespace:
        with remote_errors(str(self)):
            info = self.fs.info(self.key)
        return types.SimpleNamespace(
            st_size=int(info.get("size") or 0), st_mtime=_mtime(info) or 0.0
        )

    def unlink(self, missing_ok: bool = False) -> None:
        with remote_errors(str(self)):
            try:
                self.fs.rm_file(self.key)
            except FileNotFoundError:
                if not missing_ok:
                    raise

    def open(self, mode: str = "rb", **kwargs: Any) -> Any:
        with remote_errors(str(self)):
            return self.fs.open(self.key, mode, **kwargs)


Location = Path | ObjectPath


# --------------------------------------------------------------------------- operations


def write_bytes_atomic(path: Location | str, data: bytes, *, durable: bool = True) -> None:
    """Write ``data`` so that a reader sees the old content, the new or nothing.

    Local: temporary dot-file, fsync, ``os.replace``, directory fsync
    (:func:`fddflight.store._atomic.atomic_write_bytes`). Object store: one PUT.
    """
    path = location(path)
    if isinstance(path, ObjectPath):
        path.write_bytes(data)
    else:
        _local_write_bytes(path, data, durable=durable)


def write_with(
    path: Location | str,
    write: Callable[[Any], None],
    *,
    durable: bool = True,
    size: int | None = None,
) -> None:
    """Call ``write(target)`` to produce the file, then publish it atomically.

    Local: ``target`` is a temporary path beside ``path``, renamed over it
    (:func:`fddflight.store._atomic.atomic_write_with`). Object store: ``target`` is
    an in-memory ``pyarrow.BufferOutputStream`` (pyarrow's writers take it as they
    take a path), uploaded in one PUT; nothing is written locally.
    """
    path = location(path)
    if not isinstance(path, ObjectPath):
        _local_write_with(path, write, durable=durable, size=size)
        return
    import pyarrow as pa

    sink = pa.BufferOutputStream()
    write(sink)
    path.write_bytes(sink.getvalue().to_pybytes())


def read_bytes(path: Location | str) -> bytes:
    """The bytes of ``path``; ``FileNotFoundError`` when there is no such file."""
    return location(path).read_bytes()


def listdir(directory: Location | str, *, suffix: str = "") -> list[Entry]:
    """The files directly in ``directory`` ending in ``suffix``, by name, with sizes.

    Dot-names (temporary files, the lock) are left out; a missing directory is empty.
    """
    directory = location(directory)
    if isinstance(directory, ObjectPath):
        entries = directory.entries()
    else:
        if not directory.is_dir():
            return []
        entries = []
        with os.scandir(directory) as it:
            for e in it:
                try:
                    st = e.stat()
                except FileNotFoundError:
                    continue
                is_dir = e.is_dir()
                entries.append(Entry(e.name, None if is_dir else st.st_size, st.st_mtime, is_dir))
        entries.sort()
    return [e for e in entries if not e.name.startswith(".") and e.name.endswith(suffix)]


def generation_order(name: str) -> tuple[tuple[int, ...], str]:
    """The sort key of a compaction file name (``00012.parquet``, ``part-00012-0003.parquet``):
    its numbers as integers, then the name. Zero-padding ends at 99999 generations; as
    text, ``100000`` would sort before ``99999`` and an older generation would win."""
    return tuple(int(n) for n in re.findall(r"\d+", name)), name


def folder_stamp(folder: Path, suffix: str) -> tuple[tuple[str, int, int, int], ...] | None:
    """``(name, inode, size, mtime_ns)`` of the ``suffix`` files in a local ``folder``, in
    :func:`generation_order` (dot-names left out), or None when there is no such folder.

    The key of a per-process cache of what those files hold (the compaction indexes): one
    ``scandir`` and a ``stat`` a file, no ``pathlib``, as it is checked on every lookup
    of a run (a ``resolve`` and two ``stat`` calls a file were a quarter of the worst-case
    stage's reading).
    """
    try:
        with os.scandir(folder) as it:
            files = []
            for e in it:
                if e.name.endswith(suffix) and not e.name.startswith("."):
                    try:
                        st = e.stat()
                    except FileNotFoundError:  # removed since the listing
                        continue
                    files.append((e.name, st.st_ino, st.st_size, st.st_mtime_ns))
    except (FileNotFoundError, NotADirectoryError):
        return None
    return tuple(sorted(files, key=lambda f: generation_order(f[0])))


def aside_name(root: Path) -> Path:
    """A free name beside ``root`` for the folder a restart moves aside:
    ``<name>.old-<local time>`` (``-<k>`` added while taken)."""
    stamp = _dt.datetime.now().strftime("%Y%m%dT%H%M%S")
    candidate = root.with_name(f"{root.name}.old-{stamp}")
    i = 1
    while candidate.exists():
        candidate = root.with_name(f"{root.name}.old-{stamp}-{i}")
        i += 1
    return candidate


def size(path: Location | str) -> int | None:
    """The size of the file at ``path`` in bytes, None when there is none."""
    path = location(path)
    try:
        return int(path.stat().st_size)
    except FileNotFoundError:
        return None


def exists(path: Location | str) -> bool:
    return location(path).exists()


def remove(path: Location | str) -> None:
    """Remove the file at ``path`` (nothing when there is none)."""
    location(path).unlink(missing_ok=True)


def check_object_store(root: ObjectPath, *, timeout_s: float = 5.0) -> None:
    """Refuse a store URL whose endpoint, bucket or credentials do not work; write nothing.

    Asks for the bucket and lists the prefix with a client of short time-outs and no
    retries, so an unreachable endpoint is refused in seconds, not after the client's
    minute of retries.

    Raises
    ------
    ObjectStoreError
        One line naming the URL: the endpoint cannot be reached, the bucket does not
        exist, the credentials are missing or refused.
    """
    url = str(root)
    if not root.key:
        raise ObjectStoreError(url, "no bucket in the URL; give PROTOCOL://BUCKET/PREFIX")
    options: dict[str, Any] = {"skip_instance_cache": True}
    if root.protocol in ("s3", "s3a"):
        options["config_kwargs"] = {
            "connect_timeout": timeout_s,
            "read_timeout": timeout_s,
            "retries": {"max_attempts": 1},
        }
    fs = filesystem(root.protocol, **options)
    with remote_errors(url, missing_ok=False):
        try:
            fs.info(root.bucket)
        except FileNotFoundError:
            raise ObjectStoreError(
                url, f"the bucket {root.bucket!r} does not exist (create it first)"
            ) from None
        try:
            fs.ls(root.key, refresh=True)
        except FileNotFoundError:
            pass  # an empty prefix: a new store


def mirror_dir(src: Path, dest: ObjectPath) -> list[str]:
    """Make the prefix ``dest`` hold exactly the files of the local folder ``src``.

    Each file is one PUT (atomic by itself); objects below ``dest`` that ``src`` lacks
    are removed after. An object store cannot swap a folder whole: a reader during the
    copy may see some new files beside old ones (never a torn file). Returns the
    relative names written.
    """
    names = sorted(p.relative_to(src).as_posix() for p in Path(src).rglob("*") if p.is_file())
    for name in names:
        (dest / name).write_bytes((Path(src) / name).read_bytes())
    keep = set(names)
    with remote_errors(str(dest)):
        try:
            old = dest.fs.find(dest.key)
        except FileNotFoundError:
            old = []
    for key in old:
        rel = key[len(dest.key) :].lstrip("/")
        if rel and rel not in keep:
            ObjectPath(dest.protocol, key).unlink(missing_ok=True)
    return names
