"""The results folder of one scenario: manifest, per-run records and traces.

Layout (``docs/store.md`` documents every file and column)::

    results/<name>/
        manifest.json        the scenario as run, its hash, versions, times
        run_ids.txt          the campaign's expected run ids, one per line
        runs/<run_id>.json   one record per finished run (the source of truth)
        runs.parquet         the records consolidated, one row per run
        traces/<run_id>.parquet
        trace_parts/, record_parts/   the traces and records once compacted
        .lock                held by the campaign writing the store

Every file is written to a temporary name, fsync'd and renamed. Opening a store with
a scenario whose hash differs from the manifest's is refused (:class:`ScenarioMismatch`)
unless ``restart=True``, which moves the old folder aside (``<name>.old-<time>``).
"""

from __future__ import annotations

import contextlib
import json
import os
from collections import Counter
from collections.abc import Iterable, Iterator, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fddflight.store import lock as _lock
from fddflight.store._atomic import clean_temp_files, sync_filesystem, watched
from fddflight.store._collector import collector_paused
from fddflight.store._fs import (
    Location,
    ObjectPath,
    aside_name,
    listdir,
    location,
    write_bytes_atomic,
)
from fddflight.store._versions import software_versions, utc_now
from fddflight.store.compact import compact
from fddflight.store.errors import CorruptStore, ScenarioMismatch, StoreError
from fddflight.store.integrity import (
    CHECKSUM_KEY,
    BadRun,
    Verification,
    check_out_dir,
    disk_errors,
    refuse_newer,
    remove_created,
    trace_problem,
)
from fddflight.store.parts import Scan, compacted_problem
from fddflight.store.records import (
    RUNS_DIR,
    RUNS_PARQUET,
    SCAN_CHUNK,
    STATUSES,
    consolidate,
    parse_record,
    record_files,
    record_path,
    record_problem,
)
from fddflight.store.traces import TRACES_DIR, canonical_json, trace_path

MANIFEST = "manifest.json"
RUN_IDS = "run_ids.txt"
LOCK = _lock.LOCK
StoreInUse = _lock.StoreInUse
FORMAT = "fddflight-store"
#: 3: compacted records (record_parts/); 2: float32/derived trace columns and compacted
#: trace parts; 1 and 2 (before) are read as well
FORMAT_VERSION = 3
#: statuses a resumed campaign runs again (a software error may be fixed by now)
RETRY_STATUSES = frozenset({"error"})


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
    #: runs whose record does not parse or whose trace does not match it (redone on resume)
    bad: list[BadRun] = field(default_factory=list)

    @property
    def done(self) -> int:
        return sum(self.counts.values())

    @property
    def complete(self) -> bool:
        return self.missing == 0 and self.counts.get("error", 0) == 0 and not self.bad


class Store:
    """A results folder. Construct with :meth:`open_for` (campaign) or :meth:`open` (read)."""

    def __init__(self, root: Location | str, manifest: dict[str, Any]):
        self.root = location(root)
        self.manifest = manifest
        self._lock_fd: int | None = None
        #: where a ``restart`` moved the previous folder, if it did
        self.moved_aside: Path | None = None

    # ------------------------------------------------------------------ opening
    @classmethod
    def open(cls, root: Location | str) -> Store:
        """Open an existing store for reading; :class:`StoreError` when it is not one."""
        root = location(root)
        manifest = _read_manifest(root)
        if manifest is None:
            raise StoreError(f"{root}: not a fddflight results folder (no readable {MANIFEST})")
        return cls(root, manifest)

    @classmethod
    def open_for(
        cls,
        root: Location | str,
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
        root = location(root)
        check_out_dir(root)
        aside: Path | None = None
        if _has_files(root):
            manifest = _read_manifest(root)
            if manifest is None and not _only_skeleton(root):
                # a campaign started at this same instant may have just renamed its
                # manifest into place: read it again before calling the folder foreign
                manifest = _read_manifest(root)
            if manifest is None and not _only_skeleton(root):
                raise StoreError(
                    f"{root}: exists, is not empty and is not a fddflight results folder; "
                    "choose another --out"
                )
            holder = _lock.holder(root)
            if holder is not None:
                # also a folder being created right now by a campaign started at the
                # same instant: the one message for "someone else writes here"
                aside_note = "; not moving it aside" if restart and manifest is not None else ""
                raise StoreInUse(
                    f"{root} is in use by another fddflight campaign ({holder}){aside_note}"
                )
            if manifest is not None and restart and isinstance(root, ObjectPath):
                raise StoreError(
                    f"{root}: --restart cannot move a prefix aside on an object store "
                    "(no rename there); delete the prefix or choose another --out"
                )
            if manifest is not None and restart:
                assert isinstance(root, Path)
                aside = aside_name(root)
                with disk_errors(root.parent):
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
                with disk_errors(root):
                    store._ensure_dirs()
                versions = software_versions()
                if manifest.get("versions") != versions:
                    seen = manifest.setdefault("versions_seen", [])
                    if versions not in seen:
                        seen.append(versions)
                store.manifest["updated"] = utc_now()
                store.write_manifest()
                return store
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
        store._create()
        store.moved_aside = aside
        return store

    def _create(self) -> None:
        """Make the folder, its sub-folders and the manifest, under the lock.

        Two campaigns creating the same new folder at once: the one that does not get
        the lock is refused with the in-use message. A failure (a full disk) removes
        what this call created, so nothing is left behind.
        """
        root = self.root
        if isinstance(root, ObjectPath):
            # no folders to make (or remove): the manifest, written under the lock, is all
            with self.locked():
                if _read_manifest(root) is not None:
                    raise StoreInUse(
                        f"{root} is in use by another fddflight campaign "
                        f"({_lock.holder(root) or '?'})"
                    )
                self.write_manifest()
            return
        top = root
        while not top.parent.exists() and top.parent != top:
            top = top.parent
        created: Path | None = None
        try:
            with disk_errors(top.parent):
                root.parent.mkdir(parents=True, exist_ok=True)
                try:
                    root.mkdir()
                    created = top
                except FileExistsError:
                    created = top if top != root else None
            with self.locked():
                if _read_manifest(root) is not None:
                    # the other campaign of a simultaneous start got here first
                    holder = _lock.holder(root) or "?"
                    raise StoreInUse(f"{root} is in use by another fddflight campaign ({holder})")
                with disk_errors(root):
                    self._ensure_dirs()
                self.write_manifest()
        except StoreInUse:
            raise  # the folder is the other campaign's: leave it
        except BaseException:
            remove_created(created)
            raise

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
    def traces_dir(self) -> Location:
        return self.root / TRACES_DIR

    @property
    def runs_dir(self) -> Location:
        return self.root / RUNS_DIR

    @property
    def runs_parquet(self) -> Location:
        return self.root / RUNS_PARQUET

    def trace_path(self, run_id: str) -> Location:
        return trace_path(self.root, run_id)

    def record_path(self, run_id: str) -> Location:
        return record_path(self.root, run_id)

    def _ensure_dirs(self) -> None:
        self.traces_dir.mkdir(parents=True, exist_ok=True)
        self.runs_dir.mkdir(parents=True, exist_ok=True)

    # ------------------------------------------------------------------ manifest
    def write_manifest(self) -> None:
        data = json.dumps(self.manifest, indent=2, sort_keys=False, allow_nan=False)
        write_bytes_atomic(self.root / MANIFEST, data.encode() + b"\n")

    def update_manifest(self, **fields: Any) -> None:
        self.manifest.update(fields)
        self.manifest["updated"] = utc_now()
        self.write_manifest()

    # ------------------------------------------------------------------ lock
    @contextlib.contextmanager
    def locked(self) -> Iterator[Store]:
        """Hold the store's lock: one writing campaign per store (:mod:`fddflight.store.lock`)."""
        with _lock.hold(self.root), watched(self.root):  # write-back errors from now on
            yield self

    def clean_temp(self) -> int:
        """Remove temporary files left by killed writers (see ``clean_temp_files``)."""
        return sum(clean_temp_files(d) for d in (self.root, self.traces_dir, self.runs_dir))

    def write_run_ids(self, run_ids: Iterable[str]) -> None:
        ids = sorted(run_ids)
        write_bytes_atomic(self.root / RUN_IDS, ("\n".join(ids) + "\n").encode())
        self.update_manifest(runs_expected=len(ids))

    def expected_run_ids(self) -> list[str] | None:
        try:
            text = (self.root / RUN_IDS).read_text()
        except FileNotFoundError:
            return None
        return [line for line in text.splitlines() if line]

    # ------------------------------------------------------------------ records
    def check_record(
        self, path: Location, scan: Scan | None = None, *, trace_checked: str | None = None
    ) -> tuple[dict[str, Any] | None, str | None]:
        """(record, problem) of the record file at ``path``.

        ``path`` is a per-run file or a compacted record (``record_files``).
        ``record`` is None when the file does not parse as a record. ``problem`` is
        None when the record and the trace it names are intact: the trace exists with
        the size and checksum the record noted, or is in a compacted part whose bytes
        match the index (``fddflight.store.compact``); else one line saying why.
        ``scan``: what the checks of one scan share (``parts.Scan``: a footer checked once).
        ``trace_checked``: a trace checksum whose part entry was just checked under the
        lock (``CompactResult.verified``): not read again for a record naming it.
        """
        record = parse_record(path)
        if record is None:
            return None, record_problem(path)
        name = record.get("trace_file")
        if not name:
            return record, None
        try:
            data = (self.root / name).read_bytes()
        except FileNotFoundError:
            if trace_checked is not None and trace_checked == record.get(CHECKSUM_KEY):
                return record, None
            return record, compacted_problem(self.root, path.stem, record, scan)
        except OSError as exc:
            return record, f"trace unreadable ({exc.strerror or exc})"
        return record, trace_problem(data, record)

    def checked(
        self,
        run_ids: Iterable[str] | None = None,
        *,
        threads: int = 8,
        verified: Mapping[str, str] | None = None,
    ) -> Iterator[tuple[str, dict[str, Any] | None, BadRun | None]]:
        """``(run_id, record, bad)`` of every record (of ``run_ids``, default all), its
        trace's checksum checked: ``bad`` is None for an intact run, else the
        :class:`BadRun` (``record`` None then).

        Files are read and hashed ``threads`` at a time (reading and hashing release the
        GIL), :data:`SCAN_CHUNK` at once: a caller that keeps only counts holds a chunk
        of records, never the store's (8-10 KB a record: 10 GB at 10^6 runs).
        ``verified``: run id -> a trace checksum just checked (``check_record``).
        """
        files = record_files(self.root)
        if run_ids is not None:
            wanted = set(run_ids)
            files = [p for p in files if p.stem in wanted]
        if not files:
            return
        scan = Scan()  # each part's footer checked once, the index listed once

        def check(path: Location) -> tuple[dict[str, Any] | None, str | None]:
            return self.check_record(path, scan, trace_checked=(verified or {}).get(path.stem))

        with ThreadPoolExecutor(max_workers=max(1, min(threads, len(files)))) as pool:
            for start in range(0, len(files), SCAN_CHUNK):
                chunk = files[start : start + SCAN_CHUNK]
                for path, (record, problem) in zip(chunk, pool.map(check, chunk), strict=True):
                    if record is None:
                        bad = BadRun(path.stem, self._condition_of(path.stem), str(problem))
                        yield path.stem, None, bad
                    elif problem is not None:
                        yield path.stem, None, BadRun(path.stem, record, f"trace {problem}")
                    else:
                        yield path.stem, record, None

    def verify(self, run_ids: Iterable[str] | None = None, *, threads: int = 8) -> Verification:
        """Check every record (of ``run_ids``, default all) and its trace's checksum; the
        intact records and the bad runs (:meth:`checked`, every record kept)."""
        out = Verification()
        for rid, record, bad in self.checked(run_ids, threads=threads):
            if bad is not None:
                out.bad.append(bad)
            else:
                out.records[rid] = record
        return out

    def _condition_of(self, run_id: str) -> dict[str, Any] | None:
        """The run's inputs from its trace's metadata (when its record is unreadable)."""
        from fddflight.store.parts import compacted_metadata
        from fddflight.store.traces import trace_metadata

        try:
            path = self.trace_path(run_id)
            meta = trace_metadata(path) if path.exists() else compacted_metadata(self.root, run_id)
            run = meta.get("run")
        except Exception:  # noqa: BLE001 - no or unreadable trace: condition unknown
            return None
        return run if isinstance(run, dict) else None

    def finished(
        self, *, retry: Iterable[str] = RETRY_STATUSES, run_ids: Iterable[str] | None = None
    ) -> dict[str, str]:
        """``{run_id: status}`` of runs a resumed campaign skips.

        Unparsable records, records whose trace is missing, truncated or does not
        match its checksum, and records whose status is in ``retry`` (by default
        ``error``) are left out: those runs are redone.
        """
        retry = frozenset(retry)
        return {
            rid: rec["status"]
            for rid, rec, bad in self.checked(run_ids)
            if bad is None and rec["status"] not in retry
        }

    def require_intact(self, run_ids: Iterable[str]) -> dict[str, dict[str, Any]]:
        """The records of ``run_ids``; :class:`CorruptStore` when a record or trace is bad.

        Runs without a record are left out (not run yet is not corrupt).
        """
        ver = self.verify(run_ids)
        if ver.bad:
            raise CorruptStore(self.root, ver.bad)
        return ver.records

    def consolidate(self, **kwargs: Any) -> tuple[Location, int]:
        """Rebuild ``runs.parquet`` (kept to the expected run ids when known), once the
        records it tabulates are durable (``_atomic.sync_filesystem``: they are written
        without fsync, ``docs/store.md``, "Durability")."""
        kwargs.setdefault("run_ids", self.expected_run_ids())
        sync_filesystem(self.root, RUNS_PARQUET)  # a no-op on an object store
        return consolidate(self.root, **kwargs)

    def compact(self) -> Any:
        """Compact the finished runs' traces and records (``store.compact``), holding the
        lock. The manifest says :data:`FORMAT_VERSION` first: a kill in the middle must
        not leave parts in a store an older fddflight would read without them."""
        if self.manifest.get("format_version", 1) < FORMAT_VERSION:
            self.update_manifest(format_version=FORMAT_VERSION)
        # the parsed footers are thousands of small objects a run, none in a cycle, and
        # the collections they set off walked the whole process (a third of a
        # compaction's time); a background compaction pauses its own process's
        # (store.background)
        with disk_errors(self.root), collector_paused():
            return compact(self.root, run_ids=self.expected_run_ids())

    def _consolidated(self) -> bool:
        """Whether ``runs.parquet`` is newer than every record (on an object store: than
        the newest record object; locally: than the last change of ``runs/``)."""
        if isinstance(self.root, ObjectPath):
            top = {e.name: e.mtime for e in listdir(self.root)}
            if RUNS_PARQUET not in top:
                return False
            newest = max((e.mtime or 0.0 for e in listdir(self.runs_dir)), default=0.0)
            return (top[RUNS_PARQUET] or 0.0) >= newest
        return self.runs_parquet.exists() and all(
            self.runs_parquet.stat().st_mtime >= p.stat().st_mtime
            for p in (self.runs_dir,)
            if p.exists()
        )

    def bytes_per_run(self) -> int:
        """Mean bytes a finished run takes (trace + record), for "space needed" estimates."""
        sizes = [
            int(r.get("trace_bytes") or 0) + 2048
            for r in (parse_record(p) for p in record_files(self.root))
            if r is not None
        ]
        return int(sum(sizes) / len(sizes)) if sizes else 0

    def status(
        self, *, max_failed: int = 50, verified: Mapping[str, str] | None = None
    ) -> StoreStatus:
        """Counts per status, missing and bad (unreadable or corrupt) runs, whether complete.

        ``verified`` (run id -> trace checksum): traces just checked in their part under
        this store's lock (``CompactResult.verified``), not read again; all others are.
        """
        expected = self.expected_run_ids()
        expected_set = set(expected) if expected is not None else None
        counts: Counter[str] = Counter()
        extra = 0
        failed: list[str] = []
        files = record_files(self.root)
        if expected_set is not None:
            extra = sum(1 for p in files if p.stem not in expected_set)
        bad_runs: list[BadRun] = []
        # counts only: records let go
        for rid, record, bad in self.checked(expected_set, verified=verified):
            if bad is not None:
                bad_runs.append(bad)
                continue
            counts[record["status"]] += 1
            if record["status"] != "ok" and len(failed) < max_failed:
                failed.append(f"{rid}: {record['status']}: {record.get('reason')}")
        done = sum(counts.values())
        missing = None if expected is None else len(expected) - done
        consolidated = self._consolidated()
        return StoreStatus(
            name=self.name,
            scenario_hash=self.scenario_hash,
            expected=None if expected is None else len(expected),
            counts={s: counts.get(s, 0) for s in STATUSES},
            missing=missing,
            invalid=len(bad_runs),
            extra=extra,
            consolidated=consolidated,
            failed_ids=failed,
            bad=bad_runs,
        )


#: what a folder holds between its creation and its manifest (or after a failed start)
_SKELETON = frozenset({LOCK, RUNS_DIR, TRACES_DIR})


def _only_skeleton(root: Location) -> bool:
    """True when ``root`` is empty or holds only what :meth:`Store._create` makes first."""
    if isinstance(root, ObjectPath):
        names = [e.name for e in root.entries()]
    else:
        with os.scandir(root) as entries:
            names = [e.name for e in entries]
    return all(
        n in _SKELETON or (n.startswith(f".{MANIFEST}.") and n.endswith(".tmp")) for n in names
    )


def _has_files(root: Location) -> bool:
    """A local folder that exists, or a prefix with any object below it."""
    if isinstance(root, ObjectPath):
        return bool(root.entries())
    return root.exists()


def _read_manifest(root: Location) -> dict[str, Any] | None:
    path = root / MANIFEST
    try:
        manifest = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        return None
    refuse_newer(path, manifest.get("format_version", 1), FORMAT_VERSION)
    return manifest
