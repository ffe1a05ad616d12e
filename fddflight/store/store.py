"""The results folder of one scenario: manifest, per-run records and traces.

Layout (``docs/store.md`` documents every file and column)::

    results/<name>/
        manifest.json        the scenario as run, its hash, versions, times
        run_ids.txt          the campaign's expected run ids, one per line
        runs/<run_id>.json   one record per finished run (the source of truth)
        runs.parquet         the records consolidated, one row per run
        traces/<run_id>.parquet
        .lock                held by the campaign writing the store

Every file is written to a temporary name, fsync'd and renamed. Opening a store with
a scenario whose hash differs from the manifest's is refused (:class:`ScenarioMismatch`)
unless ``restart=True``, which moves the old folder aside (``<name>.old-<time>``).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import platform
import sys
from collections import Counter
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from importlib import metadata as _md
from pathlib import Path
from typing import Any

from fddflight.store._atomic import atomic_write_bytes, clean_temp_files
from fddflight.store.records import (
    RUNS_DIR,
    RUNS_PARQUET,
    STATUSES,
    consolidate,
    parse_record,
    record_files,
    record_path,
)
from fddflight.store.traces import TRACES_DIR, canonical_json, trace_path

MANIFEST = "manifest.json"
RUN_IDS = "run_ids.txt"
LOCK = ".lock"
FORMAT = "fddflight-store"
FORMAT_VERSION = 1
#: statuses a resumed campaign runs again (a software error may be fixed by now)
RETRY_STATUSES = frozenset({"error"})


class StoreError(Exception):
    """A store that cannot be opened or used as asked; ``str()`` is one line."""


class ScenarioMismatch(StoreError):
    """The store holds results of another scenario (a different scenario hash)."""


def utc_now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def _version(dist: str) -> str | None:
    try:
        return _md.version(dist)
    except _md.PackageNotFoundError:
        return None


def software_versions() -> dict[str, str | None]:
    """fddflight, jsbsim, python and the store libraries' versions (no jsbsim import)."""
    from fddflight import __version__

    return {
        "fddflight": __version__,
        "jsbsim": _version("jsbsim"),
        "python": platform.python_version(),
        "numpy": _version("numpy"),
        "pyarrow": _version("pyarrow"),
        "platform": f"{sys.platform}-{platform.machine()}",
    }


def _aside_name(root: Path) -> Path:
    stamp = _dt.datetime.now().strftime("%Y%m%dT%H%M%S")
    candidate = root.with_name(f"{root.name}.old-{stamp}")
    i = 1
    while candidate.exists():
        candidate = root.with_name(f"{root.name}.old-{stamp}-{i}")
        i += 1
    return candidate


@dataclass
class StoreStatus:
    """What a store holds: counts per status, expected and missing runs."""

    name: str
    scenario_hash: str
    expected: int | None
    counts: dict[str, int]
    missing: int | None
    invalid: int
    extra: int
    consolidated: bool
    failed_ids: list[str] = field(default_factory=list)

    @property
    def done(self) -> int:
        return sum(self.counts.values())

    @property
    def complete(self) -> bool:
        return self.missing == 0 and self.counts.get("error", 0) == 0


class Store:
    """A results folder. Construct with :meth:`open_for` (campaign) or :meth:`open` (read)."""

    def __init__(self, root: Path, manifest: dict[str, Any]):
        self.root = Path(root)
        self.manifest = manifest
        self._lock_fd: int | None = None
        #: where a ``restart`` moved the previous folder, if it did
        self.moved_aside: Path | None = None

    # ------------------------------------------------------------------ opening
    @classmethod
    def open(cls, root: Path | str) -> Store:
        """Open an existing store for reading; :class:`StoreError` when it is not one."""
        root = Path(root)
        manifest = _read_manifest(root)
        if manifest is None:
            raise StoreError(f"{root}: not a fddflight results folder (no readable {MANIFEST})")
        return cls(root, manifest)

    @classmethod
    def open_for(
        cls,
        root: Path | str,
        *,
        name: str,
        scenario: Mapping[str, Any],
        scenario_hash: str,
        restart: bool = False,
        extra: Mapping[str, Any] | None = None,
    ) -> Store:
        """Create the store for a scenario, or reopen it to resume.

        An existing store of another scenario hash is refused with
        :class:`ScenarioMismatch`, unless ``restart``: then the old folder is moved
        aside to ``<root>.old-<time>`` (never deleted) and a fresh store is made.
        A folder that exists, is not empty and is no store is refused either way.
        ``extra`` goes into the manifest (e.g. the expansion version).
        """
        root = Path(root)
        aside: Path | None = None
        if root.exists():
            if not root.is_dir():
                raise StoreError(f"{root}: exists and is not a directory")
            manifest = _read_manifest(root)
            if manifest is None and any(root.iterdir()):
                raise StoreError(
                    f"{root}: exists, is not empty and is not a fddflight results folder; "
                    "choose another --out"
                )
            if manifest is not None and restart:
                holder = _lock_holder(root)
                if holder is not None:
                    raise StoreError(
                        f"{root} is in use by another fddflight campaign (pid {holder}); "
                        "not moving it aside"
                    )
                aside = _aside_name(root)
                os.replace(root, aside)
            elif manifest is not None:
                old = manifest.get("scenario_hash")
                if old != scenario_hash:
                    raise ScenarioMismatch(
                        f"{root} holds results of another version of scenario "
                        f"{manifest.get('name')!r} or of the plant (store key {str(old)[:12]}, now "
                        f"{scenario_hash[:12]}); rerun with --restart to move them aside, "
                        "or choose another --out"
                    )
                for key, value in (extra or {}).items():
                    if key in manifest and manifest[key] != value:
                        raise ScenarioMismatch(
                            f"{root} was written with {key}={manifest[key]!r}, this "
                            f"fddflight uses {value!r}; rerun with --restart"
                        )
                # Same simulations: keep the scenario as now given (its post-simulation
                # sections -- tuning, worst case, stages -- may have changed).
                manifest["scenario"] = json.loads(canonical_json(scenario))
                store = cls(root, manifest)
                store._ensure_dirs()
                versions = software_versions()
                if manifest.get("versions") != versions:
                    seen = manifest.setdefault("versions_seen", [])
                    if versions not in seen:
                        seen.append(versions)
                store.manifest["updated"] = utc_now()
                store.write_manifest()
                return store
        root.mkdir(parents=True, exist_ok=True)
        now = utc_now()
        manifest = {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "name": name,
            "scenario_hash": scenario_hash,
            "versions": software_versions(),
            "created": now,
            "updated": now,
            **dict(extra or {}),
            "scenario": json.loads(canonical_json(scenario)),
        }
        if aside is not None:
            manifest["previous"] = str(aside)
        store = cls(root, manifest)
        store._ensure_dirs()
        store.write_manifest()
        store.moved_aside = aside
        return store

    def scenario(self) -> Any:
        """The validated :class:`~fddflight.scenario.Scenario` of the manifest.

        Raises
        ------
        StoreError
            One line naming ``manifest.json`` when it holds no valid scenario.
        """
        from fddflight.scenario import parse_scenario

        data = self.manifest.get("scenario")
        source = self.root / "manifest.json"
        if not isinstance(data, Mapping):
            raise StoreError(f"{source}: holds no scenario")
        try:
            return parse_scenario(data, source=str(source))
        except ValueError as exc:
            raise StoreError(str(exc).splitlines()[0]) from None

    # ------------------------------------------------------------------ paths
    @property
    def name(self) -> str:
        return str(self.manifest.get("name"))

    @property
    def scenario_hash(self) -> str:
        return str(self.manifest.get("scenario_hash"))

    @property
    def traces_dir(self) -> Path:
        return self.root / TRACES_DIR

    @property
    def runs_dir(self) -> Path:
        return self.root / RUNS_DIR

    @property
    def runs_parquet(self) -> Path:
        return self.root / RUNS_PARQUET

    def trace_path(self, run_id: str) -> Path:
        return trace_path(self.root, run_id)

    def record_path(self, run_id: str) -> Path:
        return record_path(self.root, run_id)

    def _ensure_dirs(self) -> None:
        self.traces_dir.mkdir(parents=True, exist_ok=True)
        self.runs_dir.mkdir(parents=True, exist_ok=True)

    # ------------------------------------------------------------------ manifest
    def write_manifest(self) -> None:
        data = json.dumps(self.manifest, indent=2, sort_keys=False, allow_nan=False)
        atomic_write_bytes(self.root / MANIFEST, data.encode() + b"\n")

    def update_manifest(self, **fields: Any) -> None:
        self.manifest.update(fields)
        self.manifest["updated"] = utc_now()
        self.write_manifest()

    # ------------------------------------------------------------------ lock
    @contextlib.contextmanager
    def locked(self) -> Iterator[Store]:
        """Hold the store's lock (one writing campaign per store on this machine)."""
        import fcntl

        path = self.root / LOCK
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise StoreError(
                f"{self.root} is in use by another fddflight campaign (pid {holder})"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._lock_fd = fd
        try:
            yield self
        finally:
            self._lock_fd = None
            os.ftruncate(fd, 0)
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)

    def clean_temp(self) -> int:
        """Remove temporary files left by killed writers (see ``clean_temp_files``)."""
        return sum(clean_temp_files(d) for d in (self.root, self.traces_dir, self.runs_dir))

    # ------------------------------------------------------------------ run ids
    def write_run_ids(self, run_ids: Iterable[str]) -> None:
        ids = sorted(run_ids)
        atomic_write_bytes(self.root / RUN_IDS, ("\n".join(ids) + "\n").encode())
        self.update_manifest(runs_expected=len(ids))

    def expected_run_ids(self) -> list[str] | None:
        path = self.root / RUN_IDS
        if not path.exists():
            return None
        return [line for line in path.read_text().splitlines() if line]

    # ------------------------------------------------------------------ records
    def valid_record(self, path: Path, *, verify_trace: bool = False) -> dict[str, Any] | None:
        """The record at ``path`` when it and the trace it names are intact, else None.

        The trace must exist with the size the record noted (``trace_bytes``); with
        ``verify_trace`` its Parquet footer must parse too.
        """
        record = parse_record(path)
        if record is None:
            return None
        name = record.get("trace_file")
        if name:
            trace = self.root / name
            try:
                size = trace.stat().st_size
            except OSError:
                return None
            if record.get("trace_bytes") not in (None, size):
                return None
            if verify_trace:
                from fddflight.store.traces import trace_is_readable

                if not trace_is_readable(trace):
                    return None
        return record

    def finished(
        self, *, retry: Iterable[str] = RETRY_STATUSES, verify_trace: bool = False
    ) -> dict[str, str]:
        """``{run_id: status}`` of runs a resumed campaign skips.

        Unparsable records, records whose trace is missing or truncated, and records
        whose status is in ``retry`` (by default ``error``) are left out: those runs
        are redone.
        """
        retry = frozenset(retry)
        out: dict[str, str] = {}
        for path in record_files(self.root):
            record = self.valid_record(path, verify_trace=verify_trace)
            if record is not None and record["status"] not in retry:
                out[record["run_id"]] = record["status"]
        return out

    def consolidate(self, **kwargs: Any) -> tuple[Path, int]:
        """Rebuild ``runs.parquet`` (kept to the expected run ids when known)."""
        kwargs.setdefault("run_ids", self.expected_run_ids())
        return consolidate(self.root, **kwargs)

    def status(self, *, max_failed: int = 50) -> StoreStatus:
        """Counts per status, missing and invalid records, whether complete."""
        expected = self.expected_run_ids()
        expected_set = set(expected) if expected is not None else None
        counts: Counter[str] = Counter()
        invalid = extra = 0
        failed: list[str] = []
        for path in record_files(self.root):
            if expected_set is not None and path.stem not in expected_set:
                extra += 1
                continue
            record = self.valid_record(path)
            if record is None:
                invalid += 1
                continue
            counts[record["status"]] += 1
            if record["status"] != "ok" and len(failed) < max_failed:
                failed.append(f"{record['run_id']}: {record['status']}: {record.get('reason')}")
        done = sum(counts.values())
        missing = None if expected is None else len(expected) - done
        consolidated = self.runs_parquet.exists() and all(
            self.runs_parquet.stat().st_mtime >= p.stat().st_mtime
            for p in (self.runs_dir,)
            if p.exists()
        )
        return StoreStatus(
            name=self.name,
            scenario_hash=self.scenario_hash,
            expected=None if expected is None else len(expected),
            counts={s: counts.get(s, 0) for s in STATUSES},
            missing=missing,
            invalid=invalid,
            extra=extra,
            consolidated=consolidated,
            failed_ids=failed,
        )


def _lock_holder(root: Path) -> str | None:
    """The pid noted in ``root/.lock`` when another process holds the lock, else None."""
    import fcntl

    path = root / LOCK
    if not path.exists():
        return None
    fd = os.open(path, os.O_RDWR)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return os.pread(fd, 64, 0).decode(errors="replace").strip() or "?"
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


def _read_manifest(root: Path) -> dict[str, Any] | None:
    path = root / MANIFEST
    try:
        manifest = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        return None
    return manifest
