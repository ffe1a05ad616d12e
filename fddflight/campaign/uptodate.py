"""Which later stages of a campaign rerun are out of date, and why.

Each later stage's output folder records the digest of what the stage read, in
``<folder>/stage.json`` (:data:`STAMP_FILE`), written by the campaign after the stage
succeeded::

    tune       tuning/stage.json      runs, the scenario but its worstcase section, version
    worstcase  worstcase/stage.json   runs, the scenario, version, every tuning's files
    report     report/stage.json      runs, the scenario, version, every tuning's and the
                                      worst case's files

"runs" is a digest of every run record of the store (a run flown again changes it);
"scenario" the canonical scenario as validated (``stages`` and ``description`` left
out: they do not change a result); "version" the fddflight version; the file digests
cover the JSON/CSV/Parquet files of ``tuning/``, ``tunings/*/`` and ``worstcase/``
(contents, not times). A stage is up to date when its stamp holds the same inputs
and its main output exists; :func:`why_out_of_date` says what changed otherwise.

A tuning folder written outside the campaign (``fddflight tune DIR``) has no stamp,
so the campaign's ``tune`` stage redoes it from the scenario's settings; keep such a
tuning with ``--name NAME`` (``tunings/NAME/``: never touched by the campaign).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

__all__ = [
    "MAIN_OUTPUT",
    "OUTPUT_DIR",
    "STAMP_FILE",
    "stage_inputs",
    "why_out_of_date",
    "write_stamp",
]

STAMP_FILE = "stage.json"
#: the folder each later stage writes (its stamp goes there)
OUTPUT_DIR = {
    "tune": "tuning",
    "worstcase": "worstcase",
    "montecarlo": "montecarlo",
    "report": "report",
}
#: the file whose absence makes a stage out of date whatever its stamp says
MAIN_OUTPUT = {
    "tune": "tuning/table1.csv",
    "worstcase": "worstcase/table2.csv",
    "montecarlo": "montecarlo/estimates.json",
    "report": "report.html",
}
_UPSTREAM = {
    "tune": (),
    "worstcase": ("tuning",),
    "montecarlo": ("tuning",),
    "report": ("tuning", "worstcase", "montecarlo"),
}
_DATA_SUFFIXES = (".json", ".csv", ".parquet", ".md")


def _sha(obj: Any) -> str:
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def runs_digest(root: Path) -> str:
    """Digest of every valid run record of the store (run-id order)."""
    from fddflight.store import iter_records

    h = hashlib.sha256()
    for rec in iter_records(root):
        h.update(_sha(rec).encode())
    return h.hexdigest()


def _files(root: Path, folders: Iterable[str]) -> list[Path]:
    out: list[Path] = []
    for name in folders:
        base = root / name
        if name == "tuning":
            bases = [base, *sorted((root / "tunings").glob("*"))]
        else:
            bases = [base]
        for b in bases:
            if b.is_dir():
                out += sorted(
                    p
                    for p in b.iterdir()
                    if p.is_file()
                    and p.suffix in _DATA_SUFFIXES
                    and not p.name.startswith(".")
                    and p.name != STAMP_FILE
                )
    return out


def files_digest(root: Path, folders: Iterable[str]) -> str:
    """Digest of the names and contents of a stage's input files."""
    h = hashlib.sha256()
    for p in _files(root, folders):
        h.update(p.relative_to(root).as_posix().encode() + b"\0")
        h.update(hashlib.sha256(p.read_bytes()).digest())
    return h.hexdigest()


def stage_inputs(root: Path, stage: str, scenario: Any) -> dict[str, str]:
    """What ``stage`` reads, as digests (see the module docstring)."""
    from fddflight import __version__
    from fddflight.scenario import canonical_json

    data = json.loads(canonical_json(scenario))
    drop = {"stages", "description"} | ({"worstcase"} if stage == "tune" else set())
    inputs = {
        "runs": runs_digest(root),
        "scenario": _sha({k: v for k, v in data.items() if k not in drop}),
        "version": str(__version__),
    }
    if _UPSTREAM[stage]:
        inputs["files"] = files_digest(root, _UPSTREAM[stage])
    return inputs


def _stamp_path(root: Path, stage: str) -> Path:
    return root / OUTPUT_DIR[stage] / STAMP_FILE


def read_stamp(root: Path, stage: str) -> dict[str, Any] | None:
    try:
        data = json.loads(_stamp_path(root, stage).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and isinstance(data.get("inputs"), dict) else None


_WHAT = {
    "runs": "the store's runs changed",
    "scenario": "the scenario changed",
    "version": "another fddflight version",
    "files": "its input files (tunings, worst case) changed",
}


def why_out_of_date(root: Path, stage: str, inputs: Mapping[str, str]) -> str | None:
    """None when ``stage`` is up to date for ``inputs``, else the reason (one line)."""
    if not (root / MAIN_OUTPUT[stage]).exists():
        return f"{MAIN_OUTPUT[stage]} missing"
    stamp = read_stamp(root, stage)
    if stamp is None:
        return f"no record of its inputs ({OUTPUT_DIR[stage]}/{STAMP_FILE})"
    old = stamp["inputs"]
    changed = [k for k in inputs if old.get(k) != inputs[k]]
    if changed:
        return "; ".join(_WHAT.get(k, k) for k in changed)
    return None


def stamp_time(root: Path, stage: str) -> str:
    stamp = read_stamp(root, stage) or {}
    return str(stamp.get("written", "?"))


def write_stamp(root: Path, stage: str, inputs: Mapping[str, str]) -> Path:
    """Record ``inputs`` as what ``stage``'s output was made from (atomically), once
    that output is durable: its runs' per-run files and its figures are written without
    fsync (``store._atomic.sync_filesystem``; ``docs/store.md``, "Durability")."""
    from fddflight.store import atomic_write_bytes, sync_filesystem

    sync_filesystem(root, f"the {stage} stage's stamp")
    path = _stamp_path(root, stage)
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {
        "stage": stage,
        "written": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "inputs": dict(inputs),
    }
    atomic_write_bytes(path, (json.dumps(doc, indent=1, sort_keys=True) + "\n").encode())
    return path
