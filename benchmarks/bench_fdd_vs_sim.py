"""Criteria on stored traces against the simulation that made them (issue 3).

In one process: simulate ``--sample`` real closed-loop runs of the scenario (a
spread of its fault-free and fault runs), time them (CPU seconds), then build a
:class:`~fddflight.fdd.criteria.TraceSet` of the scenario's full campaign size by
repeating those real traces, and time :func:`~fddflight.fdd.criteria.evaluate` for
one new eta (``|r|`` cached, as in the tuning loop) and for a new pole ``a``.

Reported: the simulation time of the whole campaign (the sample's mean CPU time
per run times the number of runs), the evaluation time, their ratio (target:
<= 1/1000) and samples per second.

    python benchmarks/bench_fdd_vs_sim.py [--scenario scenarios/turn.yaml] [--sample 24]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from fddflight.execution.expand import expand
from fddflight.fdd.criteria import TraceSet, evaluate
from fddflight.fdd.residual import LinearResidual
from fddflight.plant.sim import RunStatus, simulate
from fddflight.scenario import load_scenario

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=REPO / "scenarios" / "turn.yaml")
    parser.add_argument("--sample", type=int, default=24, help="runs actually simulated")
    parser.add_argument("--repeat", type=int, default=15)
    args = parser.parse_args()

    scenario = load_scenario(args.scenario)
    runs = expand(scenario)
    dt = scenario.sim.dt_s
    free = [r for r in runs if r.fault is None]
    faulty = [r for r in runs if r.fault is not None]
    n_free_sample = max(1, args.sample * len(free) // len(runs))
    picks = (
        free[:: max(1, len(free) // n_free_sample)][:n_free_sample]
        + faulty[:: max(1, len(faulty) // (args.sample - n_free_sample))][
            : args.sample - n_free_sample
        ]
    )
    simulate(picks[0])  # warm-up: model build and caches
    cpu, traces = [], []
    for run in picks:
        t0 = time.process_time()
        result = simulate(run)
        cpu.append(time.process_time() - t0)
        if result.status is RunStatus.OK:
            onset = None if run.fault is None else int(round(run.fault.onset_s / dt))
            traces.append((result.columns["y_deg"], result.columns["u_deg"], onset))
    sim_per_run = statistics.mean(cpu)
    sim_total = sim_per_run * len(runs)

    # The campaign-sized trace set: the real traces repeated to the campaign's counts.
    free_tr = [t for t in traces if t[2] is None]
    fault_tr = [t for t in traces if t[2] is not None]
    chosen = [free_tr[i % len(free_tr)] for i in range(len(free))] + [
        fault_tr[i % len(fault_tr)] for i in range(len(faulty))
    ]
    residual = LinearResidual.actuator_first_order(
        scenario.fdd.residual.a_1ps, scenario.fdd.residual.k0_1ps, dt
    )
    ts = TraceSet.from_runs(
        [c[0] for c in chosen],
        [c[1] for c in chosen],
        dt,
        [c[2] for c in chosen],
        residual=residual,
        k0=scenario.fdd.residual.k0_1ps,
    )
    req = scenario.requirements
    evaluate(ts, (0.5, 0.5, 0.1), req.t_d_s, req.eps)  # fills the |r| cache
    rng = np.random.default_rng(0)
    t_eta, t_pole = [], []
    for _ in range(args.repeat):
        eta = (rng.uniform(0.01, 1), rng.uniform(0, 2), rng.uniform(0.001, 1))
        t0 = time.process_time()
        evaluate(ts, eta, req.t_d_s, req.eps)
        t_eta.append(time.process_time() - t0)
        eta_a = (*eta, rng.uniform(2.0, 20.0))
        t0 = time.process_time()
        evaluate(ts, eta_a, req.t_d_s, req.eps)
        t_pole.append(time.process_time() - t0)
    samples = int(ts.lengths.sum())
    ev, ev_a = statistics.median(t_eta), statistics.median(t_pole)
    print(
        f"campaign: {len(runs)} runs ({len(free)} fault-free, {len(faulty)} fault), "
        f"{samples} samples; {len(picks)} runs simulated for timing"
    )
    print(
        f"simulation: {sim_per_run * 1e3:.1f} ms CPU per run -> {sim_total:.1f} s for the campaign"
    )
    print(
        f"criteria, new (alpha, beta, gamma): {ev * 1e3:7.1f} ms  ({samples / ev / 1e6:6.1f} "
        f"M samples/s)  ratio to simulation {ev / sim_total:.2e}  (target <= 1.0e-03)"
    )
    print(
        f"criteria, new pole a too:           {ev_a * 1e3:7.1f} ms  "
        f"({samples / ev_a / 1e6:6.1f} M samples/s)  ratio to simulation {ev_a / sim_total:.2e}"
    )


if __name__ == "__main__":
    main()
