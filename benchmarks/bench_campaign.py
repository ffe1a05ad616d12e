"""Campaign runner: throughput of 2 workers against 1, and the parent's memory over many runs.

1. Throughput: the same run set executed by ``run_campaign`` into fresh stores with
   ``--jobs 1`` and ``--jobs 2`` (forkserver started beforehand, so neither pays it),
   ``--repeat`` times interleaved; the best runs/s of each and their ratio (target
   >= 1.8 with the real plant on 2 cores; a busy machine lowers it). Run set:
   ``scenarios/turn.yaml`` with an LHS of ``--points`` points (default 8 x 39 run
   kinds = 312 runs of ``--duration`` 60 s, as in turn.yaml), or the fake plant with
   ``--fake``.
2. Memory: ``--runs`` (default 10 000) runs of 1 s (the fake plant with ``--fake``,
   else the real plant); the parent's RSS (psutil) sampled every 0.1 s with the number
   of records on disk, from before ``run_campaign`` to its end (consolidating
   runs.parquet included). Target: growth over the runs (RSS at 2 % of the runs done
   to RSS at 100 %) < 100 MB; the peak over the RSS before the campaign is printed too
   (it adds one-time costs: imports, the pool, consolidation).

    python benchmarks/bench_campaign.py --fake            # minutes: no JSBSim
    python benchmarks/bench_campaign.py                   # the real plant
    python benchmarks/bench_campaign.py --only memory --runs 2000
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path

import psutil

from fddflight.campaign.runner import run_campaign
from fddflight.execution.context import PRELOAD
from fddflight.execution.executor import execute
from fddflight.execution.fake import FakePlant

ROOT = Path(__file__).resolve().parents[1]
TURN = ROOT / "scenarios" / "turn.yaml"


def _noop(payload: int) -> dict:
    return {"run_id": str(payload), "status": "ok"}


def warm_up(jobs: int) -> None:
    """Start the forkserver (with its preloaded modules) so no timing includes it.

    A local worker runs the benchmark script again as ``__mp_main__`` (multiprocessing's
    spawn protocol), so the modules the script imported are preloaded too: a pool then
    starts as under the ``fddflight`` command, whose entry script imports next to
    nothing (10 ms to a pool's first task here, against 60 ms with a benchmark's
    imports made again in every worker of every stage's pool).
    """
    imported = sorted(m for m in sys.modules if m.startswith(("fddflight", "bench_", "scipy")))
    preload = (*PRELOAD, *(m for m in imported if m not in PRELOAD))
    execute([(str(i), i) for i in range(jobs)], _noop, jobs=jobs, quiet=True, preload=preload)


def write_scenario(directory: Path, name: str, **overrides: object) -> Path:
    data = {"base": str(TURN), "name": name, "stages": ["simulate"], **overrides}
    path = directory / f"{name}.yaml"
    path.write_text(json.dumps(data))  # JSON is YAML
    return path


def throughput(work: Path, args: argparse.Namespace) -> dict[str, float]:
    sim = {"duration_s": args.duration}
    scenario = write_scenario(work, "bench_tp", sampling={"plan": "lhs", "n": args.points}, sim=sim)
    plant = FakePlant() if args.fake else None
    warm_up(2)
    rates: dict[int, list[float]] = {1: [], 2: []}
    out: dict[str, float] = {}
    for _ in range(args.repeat):  # interleaved, so a neighbour's load hits both
        for jobs in (1, 2):
            store = work / f"tp{jobs}"
            s = run_campaign(scenario, store, jobs=jobs, quiet=True, simulate=plant)
            ex = s.execution
            assert ex.done == s.expected, (ex.done, s.expected)
            out["runs"] = ex.done
            out["not_ok"] = s.failed
            rates[jobs].append(ex.runs_per_s)
            shutil.rmtree(store)
    for jobs in (1, 2):
        out[f"jobs{jobs}_runs_per_s"] = max(rates[jobs])
        out[f"jobs{jobs}_all"] = rates[jobs]  # type: ignore[assignment]
    out["ratio"] = out["jobs2_runs_per_s"] / out["jobs1_runs_per_s"]
    return out


class RssSampler(threading.Thread):
    """(time, parent RSS, records on disk) every ``period_s``."""

    def __init__(self, runs_dir: Path, period_s: float = 0.1):
        super().__init__(daemon=True)
        self.proc = psutil.Process()
        self.runs_dir = runs_dir
        self.period_s = period_s
        self.samples: list[tuple[float, int, int]] = []
        self.stop = threading.Event()

    def _records(self) -> int:
        try:
            with os.scandir(self.runs_dir) as it:
                return sum(1 for _ in it)
        except FileNotFoundError:
            return 0

    def run(self) -> None:
        t0 = time.perf_counter()
        while not self.stop.is_set():
            rss = self.proc.memory_info().rss
            self.samples.append((time.perf_counter() - t0, rss, self._records()))
            time.sleep(self.period_s)


def memory(work: Path, args: argparse.Namespace) -> dict[str, float]:
    # runs: LHS points x 2 maneuvers x 2 disturbances, no faults
    points = max(1, args.runs // 4)
    scenario = write_scenario(
        work,
        "bench_mem",
        sampling={"plan": "lhs", "n": points},
        sim={"duration_s": 1.0},
        maneuvers=[
            {"id": "level", "kind": "level"},
            {
                "id": "turn_left_30",
                "kind": "turn",
                "bank_deg": 30,
                "direction": "left",
                "start_s": 0.5,
            },
        ],
        disturbances=[{"id": "calm"}, {"id": "noisy", "sensor_noise_deg": 0.02}],
        faults=[],
        tuning=None,
    )
    plant = FakePlant() if args.fake else None
    warm_up(args.jobs)
    store = work / "mem"
    sampler = RssSampler(store / "runs")
    base = psutil.Process().memory_info().rss
    sampler.start()
    t0 = time.perf_counter()
    s = run_campaign(scenario, store, jobs=args.jobs, quiet=True, simulate=plant)
    wall = time.perf_counter() - t0
    sampler.stop.set()
    sampler.join()
    end = psutil.Process().memory_info().rss
    n = s.execution.done

    def rss_at(fraction: float) -> int:
        """RSS at the first sample with at least ``fraction`` of the runs on disk."""
        for _, rss, done in sampler.samples:
            if done >= fraction * n:
                return rss
        return end

    mb = 1024 * 1024
    peak = max([r for _, r, _ in sampler.samples] + [end])
    first, last = rss_at(0.02), rss_at(1.0)
    result = {
        "runs": n,
        "wall_s": wall,
        "runs_per_s": s.execution.runs_per_s,
        "rss_before_MB": base / mb,
        "rss_2pct_MB": first / mb,
        "rss_50pct_MB": rss_at(0.5) / mb,
        "rss_all_runs_MB": last / mb,
        "rss_peak_MB": peak / mb,
        "rss_end_MB": end / mb,
        "growth_over_runs_MB": (last - first) / mb,
        "growth_total_MB": (peak - base) / mb,
    }
    shutil.rmtree(store)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fake", action="store_true", help="use the fake plant (no JSBSim)")
    parser.add_argument("--only", choices=("throughput", "memory"))
    parser.add_argument("--points", type=int, default=8, help="LHS points (throughput)")
    parser.add_argument("--duration", type=float, default=60.0, help="run length [s]")
    parser.add_argument("--repeat", type=int, default=2, help="interleaved repeats")
    parser.add_argument("--runs", type=int, default=10_000, help="runs (memory)")
    parser.add_argument("--jobs", type=int, default=2, help="workers (memory)")
    parser.add_argument("--work", type=Path, help="scratch folder (default: a temp dir)")
    args = parser.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="bench_campaign_"))
    work.mkdir(parents=True, exist_ok=True)
    plant = "fake plant" if args.fake else "real plant (JSBSim)"
    print(f"bench_campaign: {plant}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}")
    try:
        if args.only in (None, "throughput"):
            tp = throughput(work, args)
            fmt = ", ".join
            print(
                f"throughput: {tp['runs']:.0f} runs of {args.duration:g} s, best of "
                f"{args.repeat}: 1 worker {tp['jobs1_runs_per_s']:.2f} runs/s, 2 workers "
                f"{tp['jobs2_runs_per_s']:.2f} runs/s: ratio {tp['ratio']:.2f} (target >= 1.8)"
            )
            print(
                f"  all: 1 worker {fmt(f'{r:.2f}' for r in tp['jobs1_all'])}; "
                f"2 workers {fmt(f'{r:.2f}' for r in tp['jobs2_all'])} runs/s"
            )
            if tp["not_ok"]:
                print(f"  note: {tp['not_ok']:.0f} runs not ok")
        if args.only in (None, "memory"):
            m = memory(work, args)
            print(
                f"memory: {m['runs']:.0f} runs of 1 s in {m['wall_s']:.1f} s "
                f"({m['runs_per_s']:.1f} runs/s, {args.jobs} workers); parent RSS: "
                f"{m['rss_before_MB']:.1f} MB before, {m['rss_2pct_MB']:.1f} MB at 2 % of the "
                f"runs, {m['rss_50pct_MB']:.1f} MB at 50 %, {m['rss_all_runs_MB']:.1f} MB at "
                f"100 %, {m['rss_end_MB']:.1f} MB after consolidating runs.parquet "
                f"(peak {m['rss_peak_MB']:.1f} MB)"
            )
            print(
                f"  growth over the runs (2 % -> 100 %): {m['growth_over_runs_MB']:.1f} MB "
                f"(target < 100); peak - before: {m['growth_total_MB']:.1f} MB (includes "
                "one-time imports: pyarrow pulls in pandas on first use, ~50 MB)"
            )
    finally:
        if args.work is None:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
