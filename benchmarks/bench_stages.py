"""Each stage against its floor, every baseline measured in this same run.

Ratios (1.0 = at the floor; interleaved over ``--repeat`` rounds, median of the
rounds' ratios, each round's ratio taken against the floor measured in that round):

- ``simulate``: the simulate stage's simulated steps/s (``run_campaign`` of
  ``scenarios/turn.yaml``'s own simulate stage, its 624 runs of 60 s, the stage issue
  13 measured; ``--points N``: an LHS of N points instead, 39 runs each; ``--jobs``
  workers; wall time of the whole stage call: expansion, workers, trace writing,
  records, consolidation) against ``jobs x`` bare
  ``fdm.run()`` of the same patched model (trimmed at the scenario's reference point,
  in turbulence: ``bench_plant.bare_rate``): ``jobs`` bare loops run at once on the
  workers, their wall-clock steps/s summed, measured just before and just after the
  stage and averaged (wall clock on both sides, so that both see the same share of
  the cores when other work runs);
- ``simulate_small``: the same for a campaign of 78 runs (an LHS of 2 points, what
  this ratio measured before it took the campaign's stage): the stage's fixed start
  and tail (each worker's first run, the compaction of traces and records,
  ``runs.parquet``: about 0.6 s) weigh a seventh of its 4-5 s there, a fiftieth of the
  campaign's stage;
- ``worstcase``: new search runs (random points of the continuous envelope, random
  maneuver/fault and disturbance, as the worst-case search flies them) through
  ``run_batch`` on a warm ``campaign_pool`` (what the worst-case backend does), in
  simulated steps/s (the records' ``trace_rows``: a search run that stops early
  counts only the steps it flew), against the same floor;
- ``clf``: one C_LF bisection level (``clf_runs``: turn.yaml's first amplitude fault at
  a new amplitude on every grid point x its disturbances, 48 runs) through the tuning's
  ``CampaignRunBatch``, in simulated steps/s, against the same floor;
- ``criteria``: the tuning's criteria (J_f, J_d, C_RB, C_DT: ``evaluate_eta``) for one
  new eta on the campaign's stored traces (``load_traces``; ``|r|`` cached, as in the
  optimiser's loop), against one pass of ``scipy.signal.lfilter`` (the Narendra
  recursion's first-order filter) over the same samples: ``t_lfilter / t_criteria``
  (above 1 since the criteria filter with the compiled :func:`fddflight.fdd.iir.lfilter`);
  ``criteria_compiled``: the same against one pass of that compiled filter.

    python benchmarks/bench_stages.py [--points N] [--jobs 2] [--repeat 3]
        [--json FILE] [--min-ratio simulate=0.3 --min-ratio criteria=0.05 ...]

``--min-ratio NAME=R`` exits 1 when the ratio NAME is below R (CI: a generous
bound that catches a regression, not noise). The machine's other load changes
every figure: the ratios share their round's load, the absolute rates do not.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.signal import lfilter

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_campaign import TURN, warm_up, write_scenario  # noqa: E402
from bench_plant import bare_rate  # noqa: E402

from fddflight.campaign.runner import run_campaign  # noqa: E402
from fddflight.evidence.metrics import evaluate_eta  # noqa: E402
from fddflight.evidence.traces import load_traces  # noqa: E402
from fddflight.execution.batch import campaign_pool, finished_records, run_batch  # noqa: E402
from fddflight.execution.executor import default_on_lost  # noqa: E402
from fddflight.execution.expand import expand, make_run  # noqa: E402
from fddflight.execution.worker import execute_task  # noqa: E402
from fddflight.fdd.iir import lfilter as compiled_lfilter  # noqa: E402
from fddflight.fdd.traceset import Eta  # noqa: E402
from fddflight.scenario import EnvelopePoint, load_scenario  # noqa: E402
from fddflight.tune.batch import CampaignRunBatch  # noqa: E402
from fddflight.tune.clf import clf_runs  # noqa: E402

RATIOS = ("simulate", "simulate_small", "worstcase", "clf", "criteria")


def _bare_task(payload: tuple) -> dict:
    """In a worker: wall-clock steps/s of bare ``fdm.run()`` (stepping loop alone)."""
    key, aircraft, point, steps, dt = payload
    rate = bare_rate(aircraft, EnvelopePoint(**point), steps, dt, clock=time.perf_counter)[0]
    return {"run_id": key, "status": "ok", "rate": rate}


def floor(scenario, jobs: int, pool, steps: int = 24_000) -> float:
    """``jobs x`` bare ``fdm.run()``: ``jobs`` bare loops at once, steps/s summed."""
    point = scenario.reference.as_dict()
    rates: list[float] = []
    tasks = [
        (f"bare{i}", (f"bare{i}", scenario.aircraft, point, steps, scenario.sim.dt_s))
        for i in range(jobs)
    ]
    pool.fn = _bare_task
    try:
        pool.run(tasks, lambda rec: rates.append(rec["rate"]), default_on_lost)
    finally:
        pool.fn = execute_task
    assert len(rates) == jobs, rates
    return sum(rates)


def search_runs(scenario, n: int, seed: int) -> list:
    """``n`` runs at random points of the continuous envelope, as the worst case flies."""
    rng = np.random.default_rng(seed)
    env = scenario.envelope
    kinds = [(m, None) for m in scenario.maneuvers] + [
        (scenario.maneuver(f.maneuver), f) for f in scenario.faults
    ]
    runs = []
    for _ in range(n):
        point = EnvelopePoint(
            **{
                name: float(rng.uniform(*getattr(env, name)))
                for name in ("altitude_ft", "cas_kt", "mass_t", "cg_mac")
            }
        )
        maneuver, fault = kinds[rng.integers(len(kinds))]
        dists = scenario.fault_disturbances(fault) if fault else scenario.disturbances
        runs.append(make_run(scenario, point, maneuver, dists[rng.integers(len(dists))], fault))
    return runs


def steps_of(records) -> int:
    return sum(int(r.get("trace_rows") or 0) for r in records)


def simulate_stage(scenario_path: Path, store: Path, jobs: int, pool) -> tuple[float, float]:
    """The simulate stage of ``scenario_path`` into ``store``: (steps/s, its floor)."""
    scenario = load_scenario(scenario_path)
    before = floor(scenario, jobs, pool)
    t0 = time.perf_counter()
    summary = run_campaign(scenario_path, store, jobs=jobs, quiet=True)
    wall = time.perf_counter() - t0
    ids = [r.run_id for r in expand(scenario)]
    steps = steps_of(finished_records(store, ids).values())
    assert summary.execution.done == len(ids), (summary.execution.done, len(ids))
    # the floor before and after each stage: the other sessions' load drifts
    return steps / wall, (before + floor(scenario, jobs, pool)) / 2


def one_round(
    work: Path, scenario_path: Path, small_path: Path, args, k: int, pool, clf_batch
) -> dict[str, float]:
    scenario = load_scenario(scenario_path)
    out: dict[str, float] = {}
    rate, base = simulate_stage(small_path, work / f"small{k}", args.jobs, pool)
    out["simulate_small_steps_per_s"] = rate
    out["simulate_small_floor_steps_per_s"] = base
    out["simulate_small"] = rate / base
    shutil.rmtree(work / f"small{k}")
    store = work / f"sim{k}"
    rate, base = simulate_stage(scenario_path, store, args.jobs, pool)
    out["simulate_steps_per_s"] = rate
    out["floor_steps_per_s"] = out["simulate_floor_steps_per_s"] = base
    out["simulate"] = rate / base
    # tuning criteria per eta on the stored traces, against one lfilter pass
    ts = load_traces(store, scenario).trace_set
    req = scenario.requirements
    evaluate_eta(ts, (0.5, 0.5, 0.1), req.t_d_s, req.eps)  # fills the |r| cache
    rng = np.random.default_rng(k)
    t_eval, t_lf, t_iir = [], [], []
    for _ in range(args.etas):
        eta = Eta.coerce((rng.uniform(0.01, 1), rng.uniform(0, 2), rng.uniform(0.001, 1)))
        nar = eta.narendra(ts.dt)
        t0 = time.process_time()
        lfilter([nar.gain], [1.0, -nar.decay], ts.y, axis=-1)
        t_lf.append(time.process_time() - t0)
        t0 = time.process_time()
        compiled_lfilter([nar.gain], [1.0, -nar.decay], ts.y, axis=-1)
        t_iir.append(time.process_time() - t0)
        t0 = time.process_time()
        evaluate_eta(ts, eta, req.t_d_s, req.eps)
        t_eval.append(time.process_time() - t0)
    out["criteria_s_per_eta"] = statistics.median(t_eval)
    out["lfilter_s"] = statistics.median(t_lf)
    out["criteria_samples"] = float(ts.y.size)
    out["criteria"] = out["lfilter_s"] / out["criteria_s_per_eta"]
    out["compiled_lfilter_s"] = statistics.median(t_iir)
    out["criteria_compiled"] = out["compiled_lfilter_s"] / out["criteria_s_per_eta"]
    shutil.rmtree(store)
    # worst case: new search runs on a warm pool
    before = floor(scenario, args.jobs, pool)
    runs = search_runs(scenario, args.search_runs, seed=1000 + k)
    t0 = time.perf_counter()
    recs = run_batch(
        runs,
        scenario.fdd,
        work / f"wc{k}",
        args.jobs,
        t_d_s=float(req.t_d_s),
        desc="worstcase",
        pool=pool,
    )
    wall = time.perf_counter() - t0
    out["worstcase_steps_per_s"] = steps_of(recs) / wall
    out["worstcase_floor_steps_per_s"] = base = (before + floor(scenario, args.jobs, pool)) / 2
    out["worstcase"] = out["worstcase_steps_per_s"] / base
    # C_LF: one bisection level of the first amplitude fault class
    grid = load_scenario(TURN)  # C_LF bisects on the campaign's grid: 16 points
    fault = next(f for f in grid.faults if f.amplitude_field is not None)
    amp = float(getattr(fault, fault.amplitude_field)) * (0.3 + 0.1 * k)
    before = floor(scenario, args.jobs, pool)
    runs = clf_runs(grid, fault.id, amp, f"bench{k}")
    t0 = time.perf_counter()
    recs = clf_batch(runs, work / f"clf{k}")
    wall = time.perf_counter() - t0
    out["clf_steps_per_s"] = steps_of(recs) / wall
    out["clf_floor_steps_per_s"] = base = (before + floor(scenario, args.jobs, pool)) / 2
    out["clf"] = out["clf_steps_per_s"] / base
    return out


def parse_bounds(items: list[str]) -> dict[str, float]:
    bounds = {}
    for item in items:
        name, _, value = item.partition("=")
        if name not in RATIOS or not value:
            raise SystemExit(f"--min-ratio: expected NAME=R with NAME in {RATIOS}, got {item!r}")
        bounds[name] = float(value)
    return bounds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--points", type=int, default=0, help="LHS points, 39 runs each (0: turn.yaml's grid)"
    )
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--repeat", type=int, default=3, help="interleaved rounds")
    parser.add_argument("--search-runs", type=int, default=24, help="worst-case runs a round")
    parser.add_argument("--etas", type=int, default=7, help="etas timed a round")
    parser.add_argument("--json", type=Path, help="also write the figures as JSON")
    parser.add_argument("--min-ratio", action="append", default=[], metavar="NAME=R")
    parser.add_argument("--work", type=Path, help="scratch folder (default: a temp dir)")
    args = parser.parse_args()
    bounds = parse_bounds(args.min_ratio)
    work = args.work or Path(tempfile.mkdtemp(prefix="bench_stages_"))
    work.mkdir(parents=True, exist_ok=True)
    load = os.getloadavg()[0]
    try:
        lhs = {"sampling": {"plan": "lhs", "n": args.points}} if args.points else {}
        scenario_path = write_scenario(work, "bench_stages", **lhs)
        small_path = write_scenario(work, "bench_small", sampling={"plan": "lhs", "n": 2})
        warm_up(args.jobs)
        sc = load_scenario(scenario_path)
        n_runs = len(expand(sc))
        warm = search_runs(sc, 2 * args.jobs, 0)  # pools started, each worker's model loaded
        t_d = float(sc.requirements.t_d_s)
        with (
            campaign_pool(args.jobs) as pool,
            CampaignRunBatch(jobs=args.jobs, quiet=True, t_d_s=t_d) as clf_batch,
        ):
            run_batch(warm, sc.fdd, work / "wc_warm", pool=pool)
            clf_batch(warm, work / "clf_warm")
            rounds = [
                one_round(work, scenario_path, small_path, args, k, pool, clf_batch)
                for k in range(args.repeat)
            ]
    finally:
        if args.work is None:
            shutil.rmtree(work, ignore_errors=True)
    med = {key: statistics.median(r[key] for r in rounds) for key in rounds[0]}
    size = f"{args.points} LHS points, {n_runs}" if args.points else f"turn.yaml's grid, {n_runs}"
    print(
        f"bench_stages: {size} runs of 60 s, {args.jobs} jobs, "
        f"{args.repeat} rounds, load {load:.1f} -> {os.getloadavg()[0]:.1f} (other sessions "
        "make the absolute rates noisy; each ratio is against its own round's floor)"
    )
    print(f"floor: {args.jobs} x bare fdm.run() at once, measured around each stage")
    print(f"{'stage':14s} {'measured':>20s} {'floor':>22s} {'ratio':>6s}")
    for name in ("simulate", "simulate_small", "worstcase", "clf"):
        print(
            f"{name:14s} {med[name + '_steps_per_s']:12.0f} steps/s "
            f"{med[name + '_floor_steps_per_s']:14.0f} steps/s {med[name]:6.3f}"
        )
    print(
        f"{'criteria':10s} {med['criteria_s_per_eta'] * 1e3:13.1f} ms per eta "
        f"{med['lfilter_s'] * 1e3:10.1f} ms lfilter {med['criteria']:6.3f}"
        f"   ({med['criteria_samples']:.3g} samples)"
    )
    print(
        f"{'':10s} {'':26s} {med['compiled_lfilter_s'] * 1e3:10.1f} ms compiled "
        f"{med['criteria_compiled']:6.3f}   (fdd.iir.lfilter, the same bits)"
    )
    if args.json:
        args.json.write_text(json.dumps({"median": med, "rounds": rounds}, indent=1) + "\n")
    failed = [f"{n} {med[n]:.3f} < {b}" for n, b in bounds.items() if med[n] < b]
    if failed:
        print("FAIL: " + "; ".join(failed), file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()
