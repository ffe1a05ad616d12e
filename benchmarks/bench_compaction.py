"""Compaction of a store: files and bytes before and after, and the time it takes.

A campaign of about ``--runs`` runs (``scenarios/turn.yaml``'s 39 run kinds per LHS
point, ``--duration`` s each, the fake plant, ``--jobs`` workers) is flown into a fresh
store with compaction off (``FDDFLIGHT_COMPACT=0``); the store is counted (files,
apparent bytes, bytes on disk by allocated blocks), then ``fddflight.store.compact`` is
timed on it (the traces' and the records' share apart) and the store counted again.
The records every reader sees are checked to be the same dicts before and after, and
``Store.verify`` (what resume and ``campaign status`` do) is timed on both.

    python benchmarks/bench_compaction.py                  # ~1000 runs of 60 s
    python benchmarks/bench_compaction.py --runs 300 --duration 20
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

import fddflight.store.compact as compact_mod
from fddflight.campaign.runner import run_campaign
from fddflight.execution.fake import FakePlant
from fddflight.store import Store, iter_records

ROOT = Path(__file__).resolve().parents[1]
TURN = ROOT / "scenarios" / "turn.yaml"
RUN_KINDS = 39  # turn.yaml: run kinds per envelope point


def count(root: Path) -> dict[str, Any]:
    """Files, apparent bytes and allocated bytes of a store, and files per top folder."""
    files = [p for p in root.rglob("*") if p.is_file()]
    stats = [p.stat() for p in files]
    tops = [p.relative_to(root).parts[0] if len(p.relative_to(root).parts) > 1 else "."
            for p in files]  # fmt: skip
    nbytes: Counter[str] = Counter()
    for top, st in zip(tops, stats, strict=True):
        nbytes[top] += st.st_size
    return {
        "files": len(files),
        "bytes": sum(s.st_size for s in stats),
        "disk_bytes": sum(s.st_blocks * 512 for s in stats),
        "files_by_folder": dict(sorted(Counter(tops).items())),
        "bytes_by_folder": dict(sorted(nbytes.items())),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--work", type=Path, default=None, help="folder for the store (a temp dir)")
    args = ap.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="bench_compaction."))
    work.mkdir(parents=True, exist_ok=True)
    points = max(1, math.ceil(args.runs / RUN_KINDS))
    scenario = work / "bench.yaml"
    scenario.write_text(
        json.dumps(
            {
                "base": str(TURN),
                "name": "bench_compaction",
                "stages": ["simulate"],
                "sampling": {"plan": "lhs", "n": points},
                "sim": {"duration_s": args.duration},
            }
        )
    )
    store = work / "store"
    shutil.rmtree(store, ignore_errors=True)
    os.environ[compact_mod.ENABLE_ENV] = "0"
    t0 = time.perf_counter()
    summary = run_campaign(scenario, store, jobs=args.jobs, quiet=True, simulate=FakePlant())
    fly_s = time.perf_counter() - t0
    os.environ.pop(compact_mod.ENABLE_ENV)
    n = len(Store.open(store).expected_run_ids() or [])
    before = count(store)
    records_before = list(iter_records(store))
    t0 = time.perf_counter()
    ver_before = Store.open(store).verify()
    verify_before_s = time.perf_counter() - t0

    timings: dict[str, float] = {}
    real = compact_mod.compact_records

    def timed_records(*a: Any, **kw: Any) -> Any:
        t = time.perf_counter()
        try:
            return real(*a, **kw)
        finally:
            timings["records_s"] = time.perf_counter() - t

    compact_mod.compact_records = timed_records
    t0, c0 = time.perf_counter(), time.process_time()
    result = Store.open(store).compact()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    compact_mod.compact_records = real
    after = count(store)
    same = list(iter_records(store)) == records_before
    t0 = time.perf_counter()
    ver_after = Store.open(store).verify()
    verify_after_s = time.perf_counter() - t0
    out = {
        "runs": n,
        "ok": summary.all_ok,
        "duration_s": args.duration,
        "fly_s": round(fly_s, 1),
        "before": before,
        "after": after,
        "compact_wall_s": round(wall, 3),
        "compact_cpu_s": round(cpu, 3),
        "traces_s": round(wall - timings["records_s"], 3),
        "records_s": round(timings["records_s"], 3),
        "trace_parts": result.parts,
        "record_parts": result.records.parts,
        "records_identical": same,
        "verify_before_s": round(verify_before_s, 3),
        "verify_after_s": round(verify_after_s, 3),
        "verify_same": ver_before.records == ver_after.records and not ver_after.bad,
    }
    out["load_average"] = [round(x, 1) for x in os.getloadavg()]
    print(json.dumps(out, indent=1))
    if args.work is None:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
