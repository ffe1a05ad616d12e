"""The parent's CPU per run of :meth:`fddflight.execution.executor.LocalPool.run`, in a
big batch against a small one.

The C_LF bisection hands the local pool batches of up to about a thousand runs. Each
finished run should cost the parent the same whatever the batch's size: an executor
that waited with ``concurrent.futures.wait`` over every pending future paid a waiter
per pending future at each completion (about a millisecond a run at a thousand, issue
13's thirteenth stop). Tasks here do no work (a record after a short sleep), so what is
measured is the parent's own cost: its CPU time (every thread) per task, best of
``--repeat`` rounds, for ``--small`` and ``--big`` tasks a batch on warm workers. Each
task sleeps ``--task-ms`` so that runs end one at a time, as simulations do (tasks
that end at once are collected many per wait).

    python benchmarks/bench_pool.py [--small 64] [--big 1024] [--task-ms 2] [--max-ratio 2]

``--max-ratio`` fails (exit 1) when a big batch's cost per task exceeds that many times
a small one's.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

from fddflight.execution.executor import LocalPool


def echo(payload: tuple[str, float]) -> dict[str, Any]:
    """A task that only waits (``payload``: run id, seconds): its record."""
    time.sleep(payload[1])
    return {"run_id": payload[0], "status": "ok"}


def lost(run_id: str, payload: Any, reason: str) -> dict[str, Any]:
    return {"run_id": run_id, "status": "error", "reason": reason}


def cpu_per_task(pool: LocalPool, n: int, repeat: int, task_s: float) -> float:
    best = float("inf")
    for r in range(repeat):
        tasks = [(f"r{r}-{i}", (f"r{r}-{i}", task_s)) for i in range(n)]
        got: list[dict[str, Any]] = []
        c0 = time.process_time()
        summary = pool.run(tasks, got.append, lost)
        cpu = time.process_time() - c0
        if len(got) != n or summary.interrupted:
            raise SystemExit(
                f"bench_pool: {len(got)} of {n} records, interrupted {summary.interrupted}"
            )
        best = min(best, cpu / n)
    return best


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--small", type=int, default=64)
    ap.add_argument("--big", type=int, default=1024)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--task-ms", type=float, default=2.0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--max-ratio", type=float, default=None)
    args = ap.parse_args(argv)
    with LocalPool(args.jobs, echo) as pool:
        task_s = args.task_ms / 1e3
        cpu_per_task(pool, 8, 1, task_s)  # the workers started and warm
        small = cpu_per_task(pool, args.small, args.repeat, task_s)
        big = cpu_per_task(pool, args.big, args.repeat, task_s)
    ratio = big / small
    print(
        f"parent CPU per task: {args.small} a batch {small * 1e6:.0f} us, "
        f"{args.big} a batch {big * 1e6:.0f} us"
    )
    print(f"ratio big/small {ratio:.2f}")
    if args.max_ratio is not None and ratio > args.max_ratio:
        print(f"bench_pool: ratio {ratio:.2f} > {args.max_ratio}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
