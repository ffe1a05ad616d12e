"""Early stop of search runs: C_LF bisection and worst case, full-length against stopped.

On one simulated campaign store (``benchmarks/ci_search.yaml``: the CI batch plus a
bias for C_LF and a small worst-case search; or ``--store`` an existing finished store
with its tuning), two copies are tuned (``run_tuning`` with C_LF) and searched
(``run_worstcase``) the same way, one with every new run flown to its end
(``early_stop=False``: the behaviour before), one with the early stop (the default).
Printed per stage: new runs, simulated seconds, wall time, runs/s and their ratios;
then whether Table 1, Table 2 and the worst-case points (window max, pre-onset max,
detection time) are identical. Runs measured in the same process, one after the
other, so a busy machine slows both.

    python benchmarks/bench_early_stop.py --jobs 2
    python benchmarks/bench_early_stop.py --store results/turn --only worstcase
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import pandas as pd

from fddflight.campaign.runner import run_campaign
from fddflight.store import iter_records
from fddflight.tune.batch import CampaignRunBatch
from fddflight.tune.run import run_tuning
from fddflight.worstcase import run_worstcase

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "benchmarks" / "ci_search.yaml"
#: points.parquet columns the criteria and maps read (max_theta of a stopped fault run
#: is the max over the rows flown, which no criterion reads)
POINT_COLUMNS = ["run_id", "eta", "status", "mach", "window_max", "max_theta_pre", "t_det"]


def simulated_seconds(store: Path) -> tuple[int, float, int]:
    """(runs, simulated seconds, stopped runs) of a search store's records."""
    n, secs, stopped = 0, 0.0, 0
    for rec in iter_records(store):  # per-run files and compacted records alike
        n += 1
        secs += float(rec.get("trace_rows") or 0) * float(rec["sim_dt_s"])
        stopped += rec.get("stopped_at_s") is not None
    return n, secs, stopped


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--store", type=Path, help="a finished campaign store to copy")
    ap.add_argument("--only", choices=("clf", "worstcase"), help="one stage only")
    ap.add_argument("--keep", type=Path, help="keep the stores here")
    args = ap.parse_args()
    work = Path(args.keep or tempfile.mkdtemp(prefix="fdd-early-"))
    work.mkdir(parents=True, exist_ok=True)
    base = args.store
    if base is None:
        base = work / "base"
        t0 = time.perf_counter()
        summary = run_campaign(
            SCENARIO, out_dir=base, jobs=args.jobs, quiet=True, only=["simulate"], stages={}
        )
        print(f"grid: {summary.format().splitlines()[0]} ({time.perf_counter() - t0:.1f} s)")
    rows = {}
    for early in (False, True):
        root = work / ("stopped" if early else "full")
        if root.exists():
            shutil.rmtree(root)
        ignore = shutil.ignore_patterns("worstcase") if args.only != "worstcase" else None
        shutil.copytree(base, root, ignore=ignore)
        if args.only != "worstcase":
            shutil.rmtree(root / "clf", ignore_errors=True)
            t0 = time.perf_counter()
            with CampaignRunBatch(
                jobs=args.jobs,
                quiet=True,
                t_d_s=_t_d(root),
                early_stop=early,
            ) as batch:
                run_tuning(root, run_batch=batch, log=lambda _m: None)
            wall = time.perf_counter() - t0
            n, secs, stopped = simulated_seconds(root / "clf")
            rows[("clf", early)] = (n, secs, stopped, batch.stats.wall_time_s, wall)
        if args.only != "clf":
            shutil.rmtree(root / "worstcase", ignore_errors=True)
            t0 = time.perf_counter()
            res = run_worstcase(root, jobs=args.jobs, quiet=True, early_stop=early)
            wall = time.perf_counter() - t0
            n, secs, stopped = simulated_seconds(root / "worstcase")
            rows[("worstcase", early)] = (n, secs, stopped, res.stats.wall_time_s, wall)
    print("stage      mode     runs  stopped  sim. s   sim. wall s  stage wall s  runs/s")
    for (stage, early), (n, secs, stopped, sim_wall, wall) in rows.items():
        mode = "stopped" if early else "full"
        rate = n / sim_wall if sim_wall else float("nan")
        print(
            f"{stage:10s} {mode:7s} {n:5d} {stopped:8d} {secs:9.0f} {sim_wall:12.1f} "
            f"{wall:13.1f} {rate:7.1f}"
        )
    for stage in ("clf", "worstcase"):
        if (stage, True) in rows:
            f, s = rows[(stage, False)], rows[(stage, True)]
            print(
                f"{stage}: simulated seconds x{s[1] / f[1]:.3f} ({f[1] - s[1]:.0f} s saved), "
                f"runs/s x{(s[0] / s[3]) / (f[0] / f[3]):.2f}, stage wall x{s[4] / f[4]:.3f}"
            )
    full, stopped = work / "full", work / "stopped"
    if args.only != "worstcase":
        for name in ("table1.csv", "per_run.csv", "pareto.csv"):  # table1.md holds times
            same = _bytes(full / "tuning" / name) == _bytes(stopped / "tuning" / name)
            print(f"tuning/{name} identical: {same}")
    if args.only != "clf":
        for name in ("table2.md", "table2.csv"):
            same = _bytes(full / "worstcase" / name) == _bytes(stopped / "worstcase" / name)
            print(f"worstcase/{name} identical: {same}")
        pf = pd.read_parquet(full / "worstcase" / "points.parquet")[POINT_COLUMNS]
        ps = pd.read_parquet(stopped / "worstcase" / "points.parquet")[POINT_COLUMNS]
        print(f"worst-case points ({', '.join(POINT_COLUMNS[3:])}) identical: {pf.equals(ps)}")
    print(f"stores in {work}")


def _t_d(root: Path) -> float:
    from fddflight.evidence.traces import scenario_of_results

    return float(scenario_of_results(root).requirements.t_d_s)


def _bytes(path: Path) -> bytes | None:
    return path.read_bytes() if path.exists() else None


if __name__ == "__main__":
    main()
