"""Throughput of :func:`fddflight.fdd.criteria.evaluate` on a campaign-sized trace set.

Synthetic traces of the default campaign's size (``--runs`` x ``--samples``, dt =
1/120 s): a rate-limited actuator with a load-dependent gain (so the residual is not
zero without a fault), sensor noise, maneuvers around random trims, and a jam in
the fault runs. Two figures, medians over ``--repeat`` calls, in samples per second
(all runs x all samples of the trace set per call; median and best call):

- new (alpha, beta, gamma): ``|r|`` comes from the trace set's cache (the tuning
  optimiser's inner loop);
- new pole a: the residual of every trace is recomputed first (cache miss; one
  first-order pass on the cached inverse-model signal).

``--workers N`` (default 2) also times ``evaluate(..., workers=N)`` (threads), and two
rows time the Narendra filter alone over the whole ``|r|``: ``scipy.signal.lfilter``
against :func:`fddflight.fdd.iir.lfilter` (the same bits, compiled), with their ratio.

    python benchmarks/bench_fdd_criteria.py [--runs 500] [--samples 7200] [--repeat 15]
                                            [--workers 2]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from scipy import signal

from fddflight.fdd.criteria import TraceSet, evaluate
from fddflight.fdd.evaluation import Narendra
from fddflight.fdd.iir import compiled_filter, lfilter

K0 = 15.7


def synthetic_traces(
    runs: int, samples: int, dt: float, fault_fraction: float, seed: int
) -> TraceSet:
    """Stacked (y, u) of a nonlinear actuator, simulated in numpy across runs at once."""
    rng = np.random.default_rng(seed)
    t = np.arange(samples) * dt
    trim = rng.uniform(-4.0, 2.0, size=(runs, 1))
    amp = rng.uniform(0.5, 5.0, size=(runs, 1))
    freq = rng.uniform(0.02, 0.5, size=(runs, 1))
    u = trim + amp * np.sin(2 * np.pi * freq * t) * np.sin(np.pi * t / t[-1]) ** 2
    u += 0.05 * rng.standard_normal((runs, samples)).cumsum(axis=1) * np.sqrt(dt)
    u[:, 0] = trim[:, 0]
    n_fault = int(round(fault_fraction * runs))
    onset = np.full(runs, -1, dtype=np.int64)
    onset[runs - n_fault :] = rng.integers(samples // 6, samples // 2, size=n_fault)
    load = rng.uniform(0.0, 0.6, size=runs)
    x = np.empty((runs, samples))
    x[:, 0] = trim[:, 0]
    for n in range(samples - 1):
        gain = K0 * np.sqrt(np.maximum(0.1, 1.0 - load * np.sign(u[:, n] - x[:, n]) * 0.5))
        rate = np.clip(gain * (u[:, n] - x[:, n]), -40.0, 40.0)
        nxt = x[:, n] + rate * dt
        jammed = (onset >= 0) & (n >= onset)
        x[:, n + 1] = np.where(jammed, x[:, n], nxt)
    y = x + 0.005 * rng.standard_normal((runs, samples))
    return TraceSet(y, u, dt, onset, k0=K0, cache_size=2)


def rates(fn, repeat: int, samples_per_call: int) -> tuple[float, float, float]:
    """(samples/s of the median call, samples/s of the best call, median seconds)."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    med = statistics.median(times)
    return samples_per_call / med, samples_per_call / min(times), med


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=500)
    parser.add_argument("--samples", type=int, default=7200)
    parser.add_argument("--dt", type=float, default=1 / 120)
    parser.add_argument("--fault-fraction", type=float, default=0.5)
    parser.add_argument("--t-d", type=float, default=2.0, help="detectability window [s]")
    parser.add_argument("--eps", type=float, default=0.05)
    parser.add_argument("--repeat", type=int, default=15)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2, help="also time evaluate(workers=N)")
    args = parser.parse_args(argv)

    t0 = time.perf_counter()
    ts = synthetic_traces(args.runs, args.samples, args.dt, args.fault_fraction, args.seed)
    build = time.perf_counter() - t0
    total = ts.n_runs * ts.n_samples
    print(f"trace set: {ts!r}  ({total / 1e6:.2f} M samples, built in {build:.1f} s)")

    rng = np.random.default_rng(args.seed + 1)
    a = 10.0
    ts.abs_residual(a)  # warm the cache for the (alpha, beta, gamma) loop

    def new_eta(workers: int = 1) -> None:
        eta = (rng.uniform(0.0, 1.0), rng.uniform(0.01, 2.0), rng.uniform(0.0, 1.0), a)
        evaluate(ts, eta, t_d=args.t_d, eps=args.eps, workers=workers)

    poles = iter(np.linspace(2.0, 40.0, 4 * args.repeat + 8))

    def new_pole(workers: int = 1) -> None:
        eta = (rng.uniform(0.0, 1.0), rng.uniform(0.01, 2.0), rng.uniform(0.0, 1.0), next(poles))
        evaluate(ts, eta, t_d=args.t_d, eps=args.eps, workers=workers)

    def abs_residual_only() -> None:
        ts.abs_residual(next(poles))

    def generic_filter() -> None:
        ts.resolve_residual(a).filter(ts.y, ts.u)

    abs_r = ts.abs_residual(a)
    b_nar, a_nar = Narendra(0.3, 0.8, 0.2, args.dt).theta_coefficients()

    def scipy_filter() -> None:
        signal.lfilter(b_nar, a_nar, abs_r, axis=-1)

    def compiled_narendra() -> None:
        lfilter(b_nar, a_nar, abs_r, axis=-1)

    new_eta()  # warm the cached masks and the inverse-model signal
    new_pole()
    rows = [
        ("evaluate, new (alpha, beta, gamma)", *rates(new_eta, args.repeat, total)),
        ("evaluate, new pole a (|r| recomputed)", *rates(new_pole, args.repeat, total)),
        ("  of which |r| for the new pole", *rates(abs_residual_only, args.repeat, total)),
        ("  (generic LinearResidual.filter)", *rates(generic_filter, args.repeat, total)),
    ]
    if args.workers > 1:
        w = args.workers
        rows += [
            (f"evaluate, new eta, workers={w}", *rates(lambda: new_eta(w), args.repeat, total)),
            (f"evaluate, new pole, workers={w}", *rates(lambda: new_pole(w), args.repeat, total)),
        ]
    kernel = "compiled" if compiled_filter() is not None else "NOT BUILT: scipy"
    rows += [
        ("Narendra filter, scipy.signal.lfilter", *rates(scipy_filter, args.repeat, total)),
        (f"Narendra filter, fdd.iir ({kernel})", *rates(compiled_narendra, args.repeat, total)),
    ]
    c = evaluate(ts, (0.05, 0.8, 0.2, a), t_d=args.t_d, eps=args.eps)
    print(
        f"example criteria: J_f={c.J_f:.4g} J_d={c.J_d:.4g} C_RB={c.C_RB:.3g} "
        f"C_DT={c.C_DT:.3g} s missed={c.missed}"
    )
    print()
    print(f"{'case':40s} {'M samples/s':>12s} {'(best)':>8s} {'ms/call':>9s}")
    for name, rate, best, med in rows:
        print(f"{name:40s} {rate / 1e6:12.1f} {best / 1e6:8.1f} {med * 1e3:9.2f}")
    print(f"compiled filter / scipy lfilter: {rows[-1][1] / rows[-2][1]:.1f} x the samples/s")


if __name__ == "__main__":
    main()
