"""The Dask side of :func:`fddflight.execution.executor.execute`: a cluster (an address,
or ``"local"`` for a LocalCluster) runs the tasks; a worker death retries its task once,
alone, before the task counts as the crasher."""

from __future__ import annotations

import collections
import logging
import os
import time
from collections.abc import Callable, Iterable
from typing import Any

from fddflight.execution.executor import (
    WORKER_CRASHED,
    ExecSummary,
    ExecutorError,
    Record,
    Task,
    _run_task,
    one_line,
    stops_execution,
)

__all__ = ["execute_dask"]


def execute_dask(
    tasks: Iterable[Task],
    fn: Callable[[Any], Record],
    jobs: int | None,
    scheduler: str,
    max_in_flight: int | None,
    summary: ExecSummary,
    deliver: Callable[[Record], None],
    on_lost: Callable[[str, Any, str], Record],
) -> None:
    import dask
    from distributed import Client, LocalCluster, as_completed

    try:
        from distributed import KilledWorker
    except ImportError:  # pragma: no cover - older distributed
        from distributed.scheduler import KilledWorker

    cluster = None
    client = None
    try:
        if scheduler == "local":
            n = max(1, jobs or os.cpu_count() or 1)
            # a worker death retries its task once; one task per worker at a time (no
            # queueing on workers) so a death only makes the task that ran suspicious
            config = {
                "distributed.scheduler.allowed-failures": 1,
                "distributed.scheduler.worker-saturation": 1.0,
            }
            with dask.config.set(config):
                cluster = LocalCluster(
                    n_workers=n,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=":0",
                    silence_logs=logging.ERROR,
                )
            client = Client(cluster)
        else:
            try:
                client = Client(scheduler, timeout="30s")
            except (OSError, TimeoutError, ValueError) as exc:
                raise ExecutorError(
                    f"cannot connect to the Dask scheduler at {scheduler!r}: {one_line(exc)}"
                ) from None
        threads = sum(client.nthreads().values()) or 1
        limit = max(1, max_in_flight or 2 * (jobs or threads))
        source = iter(tasks)
        meta: dict[str, Task] = {}
        # a KilledWorker may hit a task that merely shared the dying worker: such a
        # task is retried once, alone on the cluster, before it counts as a crasher
        suspects: collections.deque[Task] = collections.deque()
        isolated: set[str] = set()
        ac = as_completed()
        exhausted = False
        token = f"{os.getpid()}-{time.time_ns()}"

        def submit(task: Task, attempt: str = "") -> None:
            fut = client.submit(
                _run_task, fn, task[0], task[1], key=f"run-{task[0]}-{token}{attempt}", pure=False
            )
            meta[fut.key] = task
            ac.add(fut)
            summary.submitted += 1

        def fill() -> None:
            nonlocal exhausted
            if suspects:
                if not meta:
                    task = suspects.popleft()
                    isolated.add(task[0])
                    submit(task, "-alone")
                return
            while not exhausted and len(meta) < limit:
                try:
                    task = next(source)
                except StopIteration:
                    exhausted = True
                    return
                submit(task)

        fill()
        while meta:
            fut = next(ac)
            task = meta.pop(fut.key)
            record: Record | None
            try:
                _, record, reason = fut.result()
                if record is None:
                    record = on_lost(task[0], task[1], reason)
            except KilledWorker:
                summary.crashes += 1
                if task[0] in isolated:
                    record = on_lost(task[0], task[1], WORKER_CRASHED)
                else:
                    record = None
                    suspects.append(task)
            except Exception as exc:  # noqa: BLE001 - e.g. a payload the cluster cannot load
                if stops_execution(exc):
                    raise
                record = on_lost(task[0], task[1], one_line(exc))
            fut.release()
            if record is not None:
                deliver(record)
            fill()
    except KeyboardInterrupt:
        summary.interrupted = True
    finally:
        if client is not None:
            try:
                client.close(timeout=10)
            except Exception:  # noqa: BLE001
                pass
        if cluster is not None:
            try:
                cluster.close(timeout=10)
            except Exception:  # noqa: BLE001
                pass
