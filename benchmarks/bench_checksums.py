"""What trace checksums cost the simulate stage: the same runs with and without them.

In this one process, interleaved run by run (so a neighbour's load hits both sides):

- **with**: the campaign's worker body (:func:`fddflight.execution.worker.execute_run`:
  fly, write the trace with Parquet page checksums and its XXH3-128, write the record),
  then the resume check of the whole store (:meth:`fddflight.store.Store.verify`: read
  and hash every trace);
- **without**: the same with ``write_trace(checksums=False)`` (no page checksums, no
  hash) and a resume check by trace size only (what the store did before).

The stage time is the sum over the runs plus the store check; the figure is
``with / without - 1`` in CPU seconds (process time: a loaded machine distorts wall
time more) and in wall seconds; beside it the same cost from its components (the
encoding with and without page checksums plus the hash, and the check by hash
against the check by size, per trace, over the run's time). Target: < 2 %. Runs:
the first ``--runs`` of ``scenarios/turn.yaml`` (one LHS point, 60 s runs at 120 Hz,
the real plant), or the fake plant with ``--fake``.

    python benchmarks/bench_checksums.py [--runs 12] [--repeat 3] [--fake] [--max-cost 0.02]

``--max-cost`` exits 1 when the CPU cost is above it.
"""

from __future__ import annotations

import argparse
import functools
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import fddflight.execution.worker as runner
from fddflight.execution.expand import iter_runs
from fddflight.execution.fake import FakePlant
from fddflight.scenario.loader import load_scenario
from fddflight.store import Store, read_trace, write_trace
from fddflight.store.integrity import digest
from fddflight.store.records import parse_record, record_files
from fddflight.store.traces import trace_bytes, trace_path

ROOT = Path(__file__).resolve().parents[1]
TURN = ROOT / "scenarios" / "turn.yaml"


def _scenario(work: Path):
    data = {"base": str(TURN), "name": "bench_ck", "stages": ["simulate"]}
    data["sampling"] = {"plan": "lhs", "n": 1}
    path = work / "bench_ck.yaml"
    path.write_text(json.dumps(data))
    return load_scenario(path)


def _size_check(root: Path) -> int:
    """The resume check without checksums: each record's trace exists with its size."""
    bad = 0
    for path in record_files(root):
        rec = parse_record(path)
        if rec and rec.get("trace_file"):
            if (root / rec["trace_file"]).stat().st_size != rec["trace_bytes"]:
                bad += 1
    return bad


def _components(root: Path, run_ids: list[str], loops: int = 20) -> dict[str, float]:
    """Per run, CPU s: what checksums add to writing a trace and to the resume check.

    The stored traces are re-encoded ``loops`` times with and without page checksums
    (plus the file checksum), and checked by hash and by size: a low-noise figure beside the
    whole-run comparison.
    """
    tables = [read_trace(root, rid) for rid in run_ids]
    t = {"on": 0.0, "off": 0.0, "hash": 0.0, "size": 0.0}
    for _ in range(loops):
        for table in tables:
            c0 = time.process_time()
            digest(trace_bytes(table, page_checksums=True))
            t["on"] += time.process_time() - c0
            c0 = time.process_time()
            trace_bytes(table, page_checksums=False)
            t["off"] += time.process_time() - c0
        c0 = time.process_time()
        Store(root, {}).verify()
        t["hash"] += time.process_time() - c0
        c0 = time.process_time()
        _size_check(root)
        t["size"] += time.process_time() - c0
    n = loops * len(tables)
    return {
        "trace_mb": sum(trace_path(root, r).stat().st_size for r in run_ids) / len(run_ids) / 1e6,
        "encode_with_s": t["on"] / n,
        "encode_without_s": t["off"] / n,
        "extra_write_s": (t["on"] - t["off"]) / n,
        "extra_check_s": (t["hash"] - t["size"]) / n,
    }


def measure(args: argparse.Namespace) -> dict[str, float]:
    work = Path(tempfile.mkdtemp(prefix="bench_ck_"))
    try:
        scenario = _scenario(work)
        runs = list(iter_runs(scenario))[: args.runs]
        plant = FakePlant() if args.fake else None
        plain = functools.partial(write_trace, checksums=False)
        cpu = {"with": 0.0, "without": 0.0}
        wall = {"with": 0.0, "without": 0.0}
        check = {"with": 0.0, "without": 0.0}
        component: dict[str, float] = {}
        for side in ("with", "without"):  # warm-up: the aircraft copy, imports, caches
            runner.write_trace = write_trace if side == "with" else plain
            runner.execute_run(runs[0], scenario.fdd, work / f"warm-{side}", simulate=plant)
        for rep in range(args.repeat):
            roots = {k: work / f"{k}{rep}" for k in cpu}
            for i, run in enumerate(runs):
                order = ("with", "without") if i % 2 == 0 else ("without", "with")
                for side in order:
                    runner.write_trace = write_trace if side == "with" else plain
                    c0, w0 = time.process_time(), time.perf_counter()
                    rec = runner.execute_run(run, scenario.fdd, roots[side], simulate=plant)
                    cpu[side] += time.process_time() - c0
                    wall[side] += time.perf_counter() - w0
                    assert rec["status"] in ("ok", "diverged"), rec["reason"]
                    assert (rec["trace_checksum"] is None) == (side == "without")
            runner.write_trace = write_trace
            if rep == 0:
                component.update(_components(roots["with"], [r.run_id for r in runs]))
            for side in ("with", "without"):
                c0 = time.process_time()
                if side == "with":
                    assert not Store(roots[side], {}).verify().bad
                else:
                    assert _size_check(roots[side]) == 0
                check[side] += time.process_time() - c0
                shutil.rmtree(roots[side])
        out = {
            "runs": len(runs) * args.repeat,
            "cpu_with_s": cpu["with"] + check["with"],
            "cpu_without_s": cpu["without"] + check["without"],
            "wall_with_s": wall["with"] + check["with"],
            "wall_without_s": wall["without"] + check["without"],
            "store_check_with_s": check["with"],
            "store_check_without_s": check["without"],
        }
        out["cpu_cost"] = out["cpu_with_s"] / out["cpu_without_s"] - 1
        out["wall_cost"] = out["wall_with_s"] / out["wall_without_s"] - 1
        out.update(component)
        per_run = out["cpu_without_s"] / out["runs"]
        out["run_cpu_s"] = per_run
        out["component_cost"] = (component["extra_write_s"] + component["extra_check_s"]) / per_run
        return out
    finally:
        runner.write_trace = write_trace
        shutil.rmtree(work, ignore_errors=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=12)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--fake", action="store_true", help="the fake plant (no JSBSim)")
    parser.add_argument("--max-cost", type=float, default=None)
    args = parser.parse_args()
    out = measure(args)
    print(json.dumps(out, indent=2))
    print(
        f"checksums cost {100 * out['cpu_cost']:+.2f} % CPU, {100 * out['wall_cost']:+.2f} % wall "
        f"of the simulate stage ({out['runs']} runs each side); by components "
        f"{100 * out['component_cost']:.2f} % ({1e3 * out['extra_write_s']:.2f} ms write + "
        f"{1e3 * out['extra_check_s']:.2f} ms check per {out['trace_mb']:.2f} MB trace, "
        f"{out['run_cpu_s']:.3f} s per run)"
    )
    if args.max_cost is not None and out["cpu_cost"] > args.max_cost:
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
