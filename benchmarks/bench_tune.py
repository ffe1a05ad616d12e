"""A full tuning of problem (18) on a campaign's stored traces vs simulating them.

    python benchmarks/bench_tune.py [DIR] [--workers 1] [--resimulate 12]

DIR (default ``results/turn``) is a finished campaign of ``fddflight campaign run``.
Tuning: load the traces (u, y only), build the exact fast evaluator, solve ``min_cdt``
(eq. 18) with the scenario's DE settings (``tuning.popsize``, ``maxiter``, ``tol``,
``polish``, seed = scenario seed), in one process by default.

Simulation time, two figures:

- **recorded**: the store's own numbers, ``runs.parquet`` ``wall_time_s`` summed over
  the campaign's runs (the time one process spends flying them, trace writing
  included), and the campaign's wall time on its workers (first start to last
  finish, from ``finished_at`` and ``wall_time_s``);
- **re-simulated now**: ``--resimulate N`` runs picked evenly from the store are flown
  again in this process (``fddflight.plant.sim.simulate`` with the campaign's online
  detector, no trace writing) right after the tuning, and the mean scaled to the
  campaign's run count: the same machine state for both sides of the ratio.

The ratio printed on the last line is the tuning wall time over the one-process
simulation time (recorded and re-simulated); below 1 means tuning on stored traces
is cheaper than simulating the campaign once.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import pandas as pd


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dir", nargs="?", default="results/turn")
    parser.add_argument("--workers", type=int, default=1, help="objective processes")
    parser.add_argument("--resimulate", type=int, default=12, metavar="N")
    parser.add_argument("--maxiter", type=int, default=None)
    parser.add_argument("--popsize", type=int, default=None)
    args = parser.parse_args(argv)

    from fddflight.evidence import load_traces, scenario_of_results
    from fddflight.tune.fast import GridEvaluator
    from fddflight.tune.optimize import EvalPool, solve
    from fddflight.tune.problems import ParameterSpace

    root = Path(args.dir)
    sc = scenario_of_results(root)
    tuning = sc.tuning
    t0 = time.perf_counter()
    loaded = load_traces(root, sc)
    t_load = time.perf_counter() - t0
    ts = loaded.trace_set
    space = ParameterSpace.from_scenario(sc)
    t1 = time.perf_counter()
    grid = GridEvaluator(
        ts, sc.requirements.t_d_s, sc.requirements.eps, gamma_range=space.gamma_range()
    )
    t_setup = time.perf_counter() - t1
    t2 = time.perf_counter()
    with EvalPool(grid, args.workers) as pool:
        sol = solve(
            "min_cdt",
            space,
            pool,
            seed=sc.seed,
            popsize=args.popsize or tuning.popsize,
            maxiter=args.maxiter or tuning.maxiter,
            tol=tuning.tol,
            polish=tuning.polish,
        )
    t_solve = time.perf_counter() - t2
    t_tune = time.perf_counter() - t0
    nfev = sol.optimizer["nfev"]
    samples = ts.n_runs * ts.n_samples

    cols = ["run_id", "status", "wall_time_s", "finished_at", "worker"]
    runs = pd.read_parquet(root / "runs.parquet", columns=cols)
    used = runs[runs.run_id.isin(set(ts.run_ids))]
    sim_recorded = float(used.wall_time_s.sum())
    # the campaign that flew them: from the first run's start to the last run's end
    end = pd.to_datetime(used.finished_at, utc=True)
    start = end - pd.to_timedelta(used.wall_time_s, unit="s")
    sim_span = float((end.max() - start.min()).total_seconds())
    n_workers = int(used.worker.nunique())

    sim_now = math.nan
    if args.resimulate > 0:
        from fddflight.evidence.detector import build_detector
        from fddflight.execution.expand import iter_runs
        from fddflight.plant.sim import simulate

        specs = {r.run_id: r for r in iter_runs(sc)}
        ids = [rid for rid in ts.run_ids if rid in specs]
        step = max(1, len(ids) // args.resimulate)
        pick = ids[::step][: args.resimulate]
        simulate(specs[pick[0]], monitor=build_detector(sc.fdd, sc.sim.dt_s))  # warm-up
        t3 = time.perf_counter()
        for rid in pick:
            simulate(specs[rid], monitor=build_detector(sc.fdd, sc.sim.dt_s))
        sim_now = (time.perf_counter() - t3) / len(pick) * ts.n_runs

    print(f"store {root}: {loaded.describe()}, {samples / 1e6:.1f} M samples per eta")
    print(
        f"tuning min_cdt (eq. 18): load {t_load:.2f} s + evaluator setup {t_setup:.2f} s + "
        f"DE {t_solve:.2f} s = {t_tune:.2f} s; {nfev} evaluations "
        f"({t_solve / nfev * 1e3:.2f} ms each, {nfev * samples / t_solve / 1e9:.2f} G "
        f"samples/s equivalent), {sol.optimizer['nit']} generations, workers {args.workers}"
    )
    print(
        f"  answer: eta ({sol.eta.alpha:.4g}, {sol.eta.beta:.4g}, {sol.eta.gamma:.4g}), "
        f"C_RB {sol.metrics.C_RB:.4g}, C_DT {sol.metrics.C_DT:.4g} s, feasible {sol.feasible}"
    )
    print(
        f"simulation, recorded: {sim_recorded:.1f} s summed over {len(used)} runs "
        f"(runs.parquet wall_time_s); {sim_span:.1f} s from the first start to the last "
        f"finish on {n_workers} worker processes"
    )
    if args.resimulate > 0:
        print(
            f"simulation, re-simulated now: {args.resimulate} runs in this process, scaled to "
            f"{ts.n_runs} runs: {sim_now:.1f} s"
        )
    ratio_rec = t_tune / sim_recorded
    text = f"ratio tuning/simulation: {ratio_rec:.3f} (recorded)"
    if not math.isnan(sim_now):
        text += f", {t_tune / sim_now:.3f} (re-simulated now)"
    text += f"; vs the campaign's {n_workers}-worker wall time {t_tune / sim_span:.3f}"
    print(text)


if __name__ == "__main__":
    main()
