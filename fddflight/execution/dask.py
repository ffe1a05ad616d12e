"""The Dask side of :func:`fddflight.execution.executor.execute`: a cluster (an address,
or ``"local"`` for a LocalCluster) runs the tasks, many runs per Dask task.

**Batches.** One Dask task per run costs the scheduler 5-7 ms and the parent 4-5 ms of
CPU plus a ``result()`` round trip (``docs/scale.md``), which caps a cluster at about 20
workers of 0.1 s runs. So runs travel in batches: one Dask task flies its runs one
after the other in the worker (:func:`_run_batch`), each run writing its own trace and
record as it finishes, and returns their records; the parent collects finished batches
in the background (``as_completed(with_results=True)``) and delivers each record (the
progress advances by a batch's runs). The batch size (:func:`batch_size_for`) is
``batch_size`` when given, else enough batches for every thread to get about
:data:`BATCHES_PER_THREAD` of them (so the last ones finish close together), at most
:data:`MAX_BATCH` runs; a batch also stops after :data:`BATCH_TIME_S` s and hands its
unflown runs back to the parent, which resubmits them (long runs make small batches).
``max_in_flight`` counts Dask tasks (batches), default 2 per thread.

**Failures.** With ``recover`` (the store's record of a run finished during this
execution, :class:`fddflight.execution.worker.FinishedRecord`), a worker death loses
only the run it was flying: the parent delivers the batch's runs whose records are on
disk (never flown again), the first run without one (runs go in order, so it is the
one that was flying) is retried once alone on the cluster before it counts as the
crasher (``worker crashed``), and the runs after it go back to the queue as a new
batch. A batch retried by the scheduler itself (``allowed-failures``) skips the runs
already recorded too. Without ``recover`` every run of a dead batch is retried alone.
An exception that fails a whole batch (e.g. a payload the cluster cannot load) splits
it into single runs, so each run gets its own record. A full disk (``stops_execution``)
stops everything, Ctrl-C sets ``interrupted``; a batch already running on an external
cluster finishes its current runs (each recorded), at most its time budget.
"""

from __future__ import annotations

import collections
import itertools
import logging
import math
import os
import pickle
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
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

__all__ = [
    "BATCHES_PER_THREAD",
    "BATCH_TIME_S",
    "LOCAL_CLUSTER_CONFIG",
    "MAX_BATCH",
    "batch_size_for",
    "execute_dask",
    "local_cluster",
]

#: most runs in one Dask task (100 runs pay the scheduler's per-task cost once)
MAX_BATCH = 100
#: batches per worker thread the automatic size aims at (a short, even tail)
BATCHES_PER_THREAD = 16
#: a batch hands back its unflown runs after this many seconds of flying
BATCH_TIME_S = 30.0
#: a cluster without a worker for this long, with runs left, stops the execution (one
#: line) instead of waiting for ever: every nanny gone, or a scheduler left alone
NO_WORKERS_S = 120.0
#: how often the scheduler is asked for its workers while no batch is ready
WORKER_CHECK_S = 5.0

#: ``recover(run_id, payload, since) -> record | None``: the stored record of a run
#: finished at or after ``since`` (Unix time), None when there is none
Recover = Callable[[str, Any, float], Record | None]
Result = tuple[str, Record | None, str]


def batch_size_for(total: int | None, threads: int, requested: int | None = None) -> int:
    """Runs per Dask task: ``requested``, else ``total / (BATCHES_PER_THREAD * threads)``
    rounded up, between 1 and :data:`MAX_BATCH` (:data:`MAX_BATCH` when ``total`` is
    unknown)."""
    if requested is not None:
        return max(1, int(requested))
    if total is None:
        return MAX_BATCH
    return max(1, min(MAX_BATCH, math.ceil(total / (BATCHES_PER_THREAD * max(1, threads)))))


def _run_batch(
    fn: Callable[[Any], Record],
    tasks: list[Task],
    recover: Recover | None,
    since: float,
    budget_s: float,
) -> list[Result]:
    """Worker entry: fly ``tasks`` in order; their results, a prefix of ``tasks``.

    A run already recorded since ``since`` (the scheduler retried this batch after a
    worker death) is not flown again. After ``budget_s`` s the rest is left to the
    parent. Never raises but for ``stops_execution`` (as :func:`_run_task`).
    """
    t0 = time.monotonic()
    out: list[Result] = []
    for i, (run_id, payload) in enumerate(tasks):
        if i and time.monotonic() - t0 > budget_s:
            break
        record = None
        if recover is not None:
            try:
                record = recover(run_id, payload, since)
            except Exception:  # noqa: BLE001 - unreadable: fly it
                record = None
        out.append((run_id, record, "") if record is not None else _run_task(fn, run_id, payload))
    return out


def _run_packed(
    fn: Callable[[Any], Record],
    packed: bytes,
    recover: Recover | None,
    since: float,
    budget_s: float,
) -> list[Result]:
    """:func:`_run_batch` of pickled tasks: the scheduler passes the bytes on unread
    (it would unpickle every ``RunTask`` of the batch otherwise, about 0.3 ms a run)."""
    return _run_batch(fn, pickle.loads(packed), recover, since, budget_s)


@dataclass
class _Batch:
    tasks: list[Task]
    alone: bool = False  # a suspect: runs with nothing else on the cluster


#: the scheduler settings of a ``"local"`` cluster: a worker death retries its task
#: once; one task per worker at a time (no queueing on workers), so a death only makes
#: the task that ran suspicious
LOCAL_CLUSTER_CONFIG = {
    "distributed.scheduler.allowed-failures": 1,
    "distributed.scheduler.worker-saturation": 1.0,
}


def local_cluster(n_workers: int) -> Any:
    """A ``distributed.LocalCluster`` of ``n_workers`` one-thread processes, set up as
    ``--scheduler local`` runs it (:data:`LOCAL_CLUSTER_CONFIG`)."""
    import dask
    from distributed import LocalCluster

    with dask.config.set(LOCAL_CLUSTER_CONFIG):
        return LocalCluster(
            n_workers=n_workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",
            silence_logs=logging.ERROR,
        )


def execute_dask(
    tasks: Iterable[Task],
    fn: Callable[[Any], Record],
    jobs: int | None,
    scheduler: str,
    max_in_flight: int | None,
    summary: ExecSummary,
    deliver: Callable[[Record], None],
    on_lost: Callable[[str, Any, str], Record],
    *,
    total: int | None = None,
    batch_size: int | None = None,
    recover: Recover | None = None,
) -> None:
    from distributed import Client, as_completed

    try:
        from distributed import KilledWorker
    except ImportError:  # pragma: no cover - older distributed
        from distributed.scheduler import KilledWorker

    since = time.time()  # a record finished before this is not of this execution
    cluster = None
    client = None
    try:
        if scheduler == "local":
            n = max(1, jobs or os.cpu_count() or 1)
            cluster = local_cluster(n)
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
        size = batch_size_for(total, jobs or threads, batch_size)
        source: Iterator[Task] = iter(tasks)
        meta: dict[str, _Batch] = {}
        pending: collections.deque[_Batch] = collections.deque()  # handed back: first
        # a KilledWorker may hit a run that merely shared the dying worker: such a run
        # is retried once, alone on the cluster, before it counts as the crasher
        suspects: collections.deque[_Batch] = collections.deque()
        ac = as_completed(with_results=True, raise_errors=False)
        exhausted = False
        token = f"{os.getpid()}-{time.time_ns()}"
        counter = itertools.count()

        def submit(batch: _Batch) -> None:
            first = batch.tasks[0][0]
            key = f"runs-{first}-{token}-{next(counter)}{'-alone' if batch.alone else ''}"
            packed = pickle.dumps(batch.tasks, protocol=pickle.HIGHEST_PROTOCOL)
            fut = client.submit(
                _run_packed, fn, packed, recover, since, BATCH_TIME_S, key=key, pure=False
            )
            meta[fut.key] = batch
            ac.add(fut)
            summary.submitted += len(batch.tasks)

        def fill() -> None:
            nonlocal exhausted
            if suspects:
                if not meta:
                    submit(suspects.popleft())
                return
            while len(meta) < limit:
                if pending:
                    submit(pending.popleft())
                    continue
                chunk = [] if exhausted else list(itertools.islice(source, size))
                if not chunk:
                    exhausted = True
                    return
                submit(_Batch(chunk))

        def finished(task: Task) -> Record | None:
            if recover is None:
                return None
            try:
                return recover(task[0], task[1], since)
            except Exception:  # noqa: BLE001 - unreadable: not finished
                return None

        def killed(batch: _Batch) -> None:
            """A worker died under ``batch``: keep what is recorded, isolate the rest."""
            summary.crashes += 1
            rest: list[Task] = []
            for task in batch.tasks:
                record = finished(task)
                if record is not None:
                    deliver(record)
                else:
                    rest.append(task)
            if not rest:
                return
            if batch.alone and len(batch.tasks) == 1:
                deliver(on_lost(rest[0][0], rest[0][1], WORKER_CRASHED))
            elif recover is None:  # which runs finished is unknown: each alone
                suspects.extend(_Batch([task], alone=True) for task in rest)
            else:  # runs go in order: the first unrecorded one was flying (or raised)
                suspects.append(_Batch(rest[:1], alone=True))
                if rest[1:]:
                    pending.append(_Batch(rest[1:]))

        def next_done() -> tuple[Any, Any]:
            """The next finished batch; an ExecutorError when the cluster has had no
            worker for :data:`NO_WORKERS_S` (asked every :data:`WORKER_CHECK_S` while no
            batch is ready)."""
            alone_since = None
            next_check = time.monotonic() + WORKER_CHECK_S
            while not ac.has_ready():
                with ac.thread_condition:
                    ac.thread_condition.wait(timeout=0.1)
                now = time.monotonic()
                if now < next_check:
                    continue
                next_check = now + WORKER_CHECK_S
                if client.scheduler_info(n_workers=1).get("workers"):
                    alone_since = None
                elif alone_since is None:
                    alone_since = now
                elif now - alone_since > NO_WORKERS_S:
                    left = sum(len(b.tasks) for b in meta.values())
                    raise ExecutorError(
                        f"the Dask cluster at {scheduler!r} has had no worker for "
                        f"{NO_WORKERS_S:g} s with {left} run(s) in flight: start workers "
                        "and rerun (finished runs are kept)"
                    )
            return next(ac)

        fill()
        while meta:
            fut, result = next_done()
            batch = meta.pop(fut.key)
            if fut.status == "finished":
                results: list[Result] = result
                done = batch.tasks[: len(results)]  # a prefix, in order
                for (run_id, payload), (_, record, reason) in zip(done, results, strict=True):
                    deliver(record if record is not None else on_lost(run_id, payload, reason))
                if len(results) < len(batch.tasks):  # the time budget ran out
                    pending.appendleft(_Batch(batch.tasks[len(results) :], batch.alone))
            else:
                exc = result[1] if isinstance(result, tuple) else result
                if isinstance(exc, KilledWorker):
                    killed(batch)
                elif stops_execution(exc):
                    raise exc
                elif len(batch.tasks) > 1:  # e.g. a payload the cluster cannot load
                    for task in batch.tasks:  # one by one, each to its own record
                        record = finished(task)
                        if record is not None:
                            deliver(record)
                        else:
                            pending.append(_Batch([task]))
                else:
                    run_id, payload = batch.tasks[0]
                    deliver(on_lost(run_id, payload, one_line(exc)))
            fut.release()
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
