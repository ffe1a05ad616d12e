"""Run many independent tasks on a local process pool or a Dask cluster.

A task is ``(run_id, payload)``; ``fn(payload) -> record`` is a picklable top-level
function that does the work *in the worker* (simulate, write the trace and the record
to the shared store) and returns only the small record dict (``run_id``, ``status``,
``reason``, ...). The parent never sees a trace, keeps at most ``max_in_flight``
(default ``2 * jobs``) tasks submitted and pulls tasks lazily from the iterable, so its
memory stays flat however many runs there are.

Failures:

- an exception escaping ``fn`` is caught in the worker and becomes an ``error``
  record (via ``on_lost`` in the parent) with the exception's one-line reason;
- a worker process that dies (segfault, ``os._exit``, OOM kill) breaks a local pool:
  the pool is rebuilt and the tasks it held are resubmitted, each alone (so the culprit
  is known); a task that kills its worker twice gets an ``error`` record with reason
  ``worker crashed``. On Dask, runs travel in batches and a death loses only the run
  that was flying, which is retried once alone (:mod:`fddflight.execution.dask`);
- Ctrl-C stops submitting, kills the workers and returns with ``interrupted`` set;
  every run already finished is on disk (workers write atomically). Pool start-up is
  covered too: the forkserver starts with SIGINT blocked and ignored (so its preload
  and every worker it forks ignore Ctrl-C from birth), and a Ctrl-C while a worker is
  being spawned is held until the spawn is done, then acted on;
- an exception whose ``stop_execution`` attribute is true (the store's ``DiskFull``)
  stops the whole execution at once: it propagates from the worker to the parent,
  the workers are killed, no further task is started, and it is re-raised.

Local workers use the ``forkserver`` start method where available (``spawn``
otherwise): nothing from the parent's memory (such as a JSBSim object) is inherited,
each worker creates its own. Workers ignore SIGINT (the parent decides) and exit when
the parent dies, so a ``kill -9`` of the parent leaves no orphan computing.
"""

from __future__ import annotations

import collections
import contextlib
import os
import queue
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import (
    FIRST_COMPLETED,
    CancelledError,
    Future,
    ProcessPoolExecutor,
    wait,
)
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from typing import Any

from fddflight.execution._pool import (
    ExecutorError,
    WorkersCannotStart,
    _kill_children,
    _kill_pool,
    _new_pool,
    prove_started,
    sigint_deferred,
)
from fddflight.execution.context import mp_context, worker_context

__all__ = [
    "MAX_LISTED_FAILURES",
    "WORKER_CRASHED",
    "ExecSummary",
    "ExecutorError",
    "LocalPool",
    "WorkersCannotStart",
    "default_on_lost",
    "execute",
    "mp_context",
    "one_line",
    "prove_started",
    "stops_execution",
]

Task = tuple[str, Any]
Record = dict[str, Any]

#: reason recorded for a task that killed its worker process twice
WORKER_CRASHED = "worker crashed"
#: how many failed runs a summary lists (the records on disk hold all of them)
MAX_LISTED_FAILURES = 200


def one_line(exc: BaseException) -> str:
    """``Type: message`` on one line (the first line of the message)."""
    text = str(exc).strip().splitlines()
    first = text[0] if text else ""
    name = type(exc).__name__
    return f"{name}: {first}" if first else name


@dataclass
class ExecSummary:
    """What an execution did: counts per status, failures, timing."""

    counts: dict[str, int] = field(default_factory=dict)
    submitted: int = 0
    wall_time_s: float = 0.0
    interrupted: bool = False
    crashes: int = 0  # worker deaths seen (local pool breaks / Dask KilledWorker)
    failures: list[tuple[str, str, str]] = field(default_factory=list)  # (id, status, reason)

    @property
    def done(self) -> int:
        return sum(self.counts.values())

    @property
    def failed(self) -> int:
        return self.done - self.counts.get("ok", 0)

    @property
    def runs_per_s(self) -> float:
        return self.done / self.wall_time_s if self.wall_time_s > 0 else 0.0

    def add(self, record: Record) -> None:
        status = str(record.get("status"))
        self.counts[status] = self.counts.get(status, 0) + 1
        if status != "ok" and len(self.failures) < MAX_LISTED_FAILURES:
            self.failures.append((str(record.get("run_id")), status, str(record.get("reason"))))


def stops_execution(exc: BaseException) -> bool:
    """Whether ``exc`` must stop every run (a full disk), not just fail one."""
    return bool(getattr(exc, "stop_execution", False))


def default_on_lost(run_id: str, payload: Any, reason: str) -> Record:
    """The record for a task whose worker returned none: status ``error``."""
    return {"run_id": run_id, "status": "error", "reason": reason}


# --------------------------------------------------------------------------- worker side


def _run_task(
    fn: Callable[[Any], Record], run_id: str, payload: Any
) -> tuple[str, Record | None, str]:
    """Worker entry: ``(run_id, record, "")`` or ``(run_id, None, reason)``; never raises."""
    try:
        record = fn(payload)
    except Exception as exc:  # noqa: BLE001 - every failure of a run is a result
        if stops_execution(exc):
            raise
        return run_id, None, one_line(exc)
    if not isinstance(record, dict) or "status" not in record:
        return run_id, None, f"worker function returned {type(record).__name__}, not a record"
    return run_id, record, ""


# --------------------------------------------------------------------------- progress


class _Progress:
    """The executor's use of :class:`fddflight.progress.Progress`: a bar on a terminal,
    a line every few seconds in a log (counts, failed, rate, ETA)."""

    def __init__(self, total: int | None, quiet: bool, desc: str, summary: ExecSummary):
        from fddflight.progress import Progress

        self.summary = summary
        self.progress = Progress(total, desc, unit="run", quiet=quiet)

    def update(self) -> None:
        s = self.summary
        self.progress.update(
            failed=s.failed, postfix=f"ok={s.counts.get('ok', 0)} failed={s.failed}"
        )

    def close(self) -> None:
        self.progress.close()


# --------------------------------------------------------------------------- executor


def execute(
    tasks: Iterable[Task],
    fn: Callable[[Any], Record],
    *,
    jobs: int | None = None,
    scheduler: str | None = None,
    max_in_flight: int | None = None,
    total: int | None = None,
    quiet: bool = False,
    desc: str = "runs",
    on_record: Callable[[Record], None] | None = None,
    on_lost: Callable[[str, Any, str], Record] = default_on_lost,
    preload: tuple[str, ...] = (),
    batch_size: int | None = None,
    recover: Callable[[str, Any, float], Record | None] | None = None,
) -> ExecSummary:
    """Run every task; return the summary.

    Parameters
    ----------
    tasks : iterable of (run_id, payload)
        Consumed lazily; run ids must be unique.
    fn : callable
        Picklable top-level ``fn(payload) -> record``; runs in the worker.
    jobs : int, optional
        Local worker processes (default ``os.cpu_count()``); for ``scheduler="local"``
        the Dask workers; for a cluster address only the in-flight bound (default:
        the cluster's thread count).
    scheduler : str, optional
        None: local process pool. ``"local"``: a Dask ``LocalCluster`` started here
        (``n_workers=jobs``, one thread each, processes). Anything else: the address
        of an existing Dask scheduler (workers must share the store's filesystem and
        have fddflight installed).
    max_in_flight : int, optional
        Tasks (on Dask: batches) submitted but not finished, default ``2 * jobs``.
    total : int, optional
        Number of tasks, for the progress bar (``len(tasks)`` when it has one).
    quiet : bool
        No progress bar (it is also off when stderr is not a terminal).
    on_record : callable, optional
        Called in the parent with each record, as it arrives.
    on_lost : callable
        ``on_lost(run_id, payload, reason) -> record`` makes (and may store) the
        record of a task whose worker gave none (exception, crash).
    preload : tuple of str
        Modules the forkserver imports once, so that each (re)started local worker
        is forked with them loaded (no effect with spawn or Dask).
    batch_size : int, optional
        Dask only: runs per Dask task (default: from ``total`` and the cluster's
        threads, at most 100; :func:`fddflight.execution.dask.batch_size_for`).
    recover : callable, optional
        Dask only: ``recover(run_id, payload, since)``, the stored record of a run
        finished at or after ``since``; what a worker death keeps of a batch.
    """
    if total is None and hasattr(tasks, "__len__"):
        total = len(tasks)  # type: ignore[arg-type]
    summary = ExecSummary()
    progress = _Progress(total, quiet, desc, summary)
    t0 = time.perf_counter()

    def deliver(record: Record) -> None:
        summary.add(record)
        if on_record is not None:
            on_record(record)
        progress.update()

    try:
        if scheduler is None:
            _execute_local(tasks, fn, jobs, max_in_flight, summary, deliver, on_lost, preload)
        else:
            from fddflight.execution.dask import execute_dask

            execute_dask(tasks, fn, jobs, scheduler, max_in_flight, summary, deliver, on_lost,
                         total=total, batch_size=batch_size, recover=recover)  # fmt: skip
    finally:
        summary.wall_time_s = time.perf_counter() - t0
        progress.close()
    return summary


def _execute_local(
    tasks: Iterable[Task],
    fn: Callable[[Any], Record],
    jobs: int | None,
    max_in_flight: int | None,
    summary: ExecSummary,
    deliver: Callable[[Record], None],
    on_lost: Callable[[str, Any, str], Record],
    preload: tuple[str, ...] = (),
) -> None:
    jobs = max(1, jobs or os.cpu_count() or 1)
    limit = max(1, max_in_flight or 2 * jobs)
    source: Iterator[Task] = iter(tasks)
    backlog: collections.deque[Task] = collections.deque()  # never ran: submit first
    suspects: collections.deque[Task] = collections.deque()  # run alone after a pool break
    crashes: dict[str, int] = {}
    in_flight: dict[Future, Task] = {}
    ctx = worker_context(preload)
    pool: ProcessPoolExecutor | None = None
    exhausted = False

    def new_pool() -> ProcessPoolExecutor:
        return _new_pool(jobs, ctx)

    def submit(task: Task) -> bool:
        """Submit; False when the pool turned out to be broken (the task did not run)."""
        assert pool is not None
        try:
            with sigint_deferred():  # submit may spawn a worker
                fut = pool.submit(_run_task, fn, task[0], task[1])
        except (BrokenProcessPool, RuntimeError):
            return False
        in_flight[fut] = task
        summary.submitted += 1
        return True

    def next_task() -> Task | None:
        nonlocal exhausted
        if backlog:
            return backlog.popleft()
        if exhausted:
            return None
        try:
            return next(source)
        except StopIteration:
            exhausted = True
            return None

    def harvest(futures: Iterable[Future], broken: list[Task]) -> None:
        for fut in futures:
            task = in_flight.pop(fut)
            try:
                _, record, reason = fut.result()
            except BrokenProcessPool:
                broken.append(task)
                continue
            except Exception as exc:  # noqa: BLE001 - e.g. an unpicklable payload
                if stops_execution(exc):
                    raise
                record, reason = None, one_line(exc)
            deliver(record if record is not None else on_lost(task[0], task[1], reason))

    try:
        pool = new_pool()
        while True:
            # fill: suspects run strictly one at a time, alone in the pool
            refused = False
            if suspects:
                if not in_flight:
                    task = suspects.popleft()
                    if not submit(task):
                        suspects.appendleft(task)
                        refused = True
            else:
                while len(in_flight) < limit:
                    task = next_task()
                    if task is None:
                        break
                    if not submit(task):
                        backlog.appendleft(task)
                        refused = True
                        break
            if not in_flight and not refused:
                if exhausted and not backlog and not suspects:
                    break
                continue
            broken: list[Task] = []
            if in_flight and not refused:
                done, _ = wait(in_flight, return_when=FIRST_COMPLETED)
                harvest(done, broken)
                if not broken:
                    continue
            # the pool is dead: every future still in flight fails (or finished first)
            alone = not in_flight and len(broken) == 1
            if in_flight:
                # a future submitted while the pool was breaking may never be failed
                # by CPython: give up on it after a while (it is retried like the rest)
                done, _ = wait(in_flight, timeout=30)
                harvest(done, broken)
                broken += in_flight.values()
                in_flight.clear()
            summary.crashes += 1 if broken else 0
            _kill_pool(pool)
            pool = None  # not killed twice if the new one cannot start
            pool = new_pool()
            for task in sorted(broken, key=lambda t: t[0]):
                crashes[task[0]] = crashes.get(task[0], 0) + 1
                if alone and crashes[task[0]] >= 2:
                    deliver(on_lost(task[0], task[1], WORKER_CRASHED))
                else:
                    suspects.append(task)
    except KeyboardInterrupt:
        summary.interrupted = True
        if pool is not None:
            _kill_pool(pool)
            pool = None
        _kill_children()
    except BaseException:  # a full disk (stops_execution): no further run starts
        if pool is not None:
            _kill_pool(pool)
            pool = None
        raise
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)


#: how long the tasks of a pool another caller retired may take to end before they are
#: run again (a crash breaks them at once; this is for the one CPython can lose)
RETIRED_GRACE_S = 30.0


def _finished_within(finished: queue.SimpleQueue[Future], timeout: float) -> set[Future]:
    """The futures done so far (waiting up to ``timeout`` for the first)."""
    try:
        done = {finished.get(timeout=timeout)}
    except queue.Empty:
        return set()
    with contextlib.suppress(queue.Empty):
        while True:
            done.add(finished.get_nowait())
    return done


class LocalPool:
    """Local worker processes kept alive across many :meth:`run` calls of ``fn``.

    For many small batches (one per generation of a search), where starting a pool per
    call would cost more than the runs. Use as a context manager (or call
    :meth:`close`). Workers are started as :func:`execute` starts them (forkserver with
    ``preload``, Ctrl-C ignored, exit with the parent). ``jobs`` defaults to
    ``os.cpu_count()``.

    Several threads may call :meth:`run` at once (the worst case's two searches): their
    tasks share the workers, each call waits for its own. :meth:`abort` (from any
    thread: the main one on Ctrl-C, or one whose batch met a full disk) kills the
    workers and ends every call in flight, and every later one, as interrupted. A
    worker's death breaks the pool under every call in flight: each isolates the
    culprit among its own tasks as before, one call at a time, and the next call starts
    a new pool. Call :meth:`prepare` in the main thread when the calls come from others
    (the forkserver is started with Ctrl-C blocked only from there).
    """

    def __init__(
        self, jobs: int | None, fn: Callable[[Any], Record], *, preload: Iterable[str] = ()
    ) -> None:
        self.jobs = max(1, jobs or os.cpu_count() or 1)
        self.fn = fn
        self.preload = tuple(preload)
        self._pool: ProcessPoolExecutor | None = None
        self._lock = threading.Lock()  # the pool's identity, among the calling threads
        # one crash isolation at a time: each starts its own pool of ``jobs`` workers
        self._recovering = threading.Lock()
        self.aborted = False
        self.started = 0  # pools started (1 unless a worker crashed)

    def __enter__(self) -> LocalPool:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def _ensure(self) -> ProcessPoolExecutor | None:
        with self._lock:
            if self._pool is None and not self.aborted:
                self._pool = _new_pool(self.jobs, worker_context(self.preload))
                self.started += 1
            return self._pool

    def prepare(self) -> None:
        """Start the forkserver (with its preload) now, from the calling thread."""
        worker_context(self.preload)

    def _retire(self, pool: ProcessPoolExecutor) -> None:
        """Forget ``pool`` (unless another call has replaced it already), then kill it:
        no call is handed a pool being killed."""
        with self._lock:
            if self._pool is pool:
                self._pool = None
        _kill_pool(pool)

    def abort(self) -> None:
        """Kill the workers now; every call in flight and every later one is interrupted."""
        with self._lock:
            self.aborted = True
            pool, self._pool = self._pool, None
        if pool is not None:
            _kill_pool(pool)

    def close(self) -> None:
        with self._lock:
            pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)

    def run(
        self,
        tasks: Sequence[tuple[str, Any]],
        on_record: Callable[[Record], None],
        on_lost: Callable[[str, Any, str], Record],
    ) -> ExecSummary:
        """Run every task (all submitted at once); the summary as :func:`execute` gives it."""
        summary = ExecSummary()
        t0 = time.perf_counter()

        def deliver(record: Record) -> None:
            summary.add(record)
            on_record(record)

        futures: dict[Future, tuple[str, Any]] = {}
        # each future, once done, in the order they end: one wait() over a thousand
        # pending futures installs and removes a waiter on every one of them, a
        # millisecond of this process's CPU per finished run (the C_LF's big batches).
        # A future cancelled by a pool's shutdown comes too (wait() never reported one
        # as done): it is a lost task, run again, as a crash's are
        finished: queue.SimpleQueue[Future] = queue.SimpleQueue()
        broken: list[tuple[str, Any]] = []
        pool = None
        try:
            pool = self._ensure()
            if pool is None:  # aborted before this call
                summary.interrupted = True
                return summary
            for i, (rid, p) in enumerate(tasks):
                try:
                    with sigint_deferred():  # submit may spawn a worker
                        fut = pool.submit(_run_task, self.fn, rid, p)
                    futures[fut] = (rid, p)
                    fut.add_done_callback(finished.put)
                except RuntimeError as exc:  # BrokenProcessPool is one too
                    gone = self.aborted or self._pool is not pool  # abort(), the other's _retire
                    if not (isinstance(exc, BrokenProcessPool) or gone):
                        raise  # e.g. no thread for the pool's manager: not a crash
                    broken += list(tasks[i:])
                    break
            summary.submitted = len(futures)
            pending = set(futures)
            retired_at = None
            while pending:
                # a timeout, to see an abort() by another thread: the futures of a pool
                # killed from outside may never complete (CPython 3.11 can drop a work
                # item submitted while the other caller's crash breaks the pool)
                done = _finished_within(finished, 0.25)
                pending -= done
                for fut in done:
                    rid, payload = futures[fut]
                    try:
                        _, record, reason = fut.result()
                    except (BrokenProcessPool, CancelledError):
                        broken.append((rid, payload))
                        continue
                    except Exception as exc:  # noqa: BLE001 - e.g. an unpicklable payload
                        if stops_execution(exc):
                            raise
                        record, reason = None, one_line(exc)
                    deliver(record if record is not None else on_lost(rid, payload, reason))
                if self.aborted:
                    broken += [futures[f] for f in pending]
                    break
                if self._pool is not pool and retired_at is None:
                    retired_at = time.perf_counter()
                if retired_at is not None and time.perf_counter() - retired_at > RETIRED_GRACE_S:
                    broken += [futures[f] for f in pending]  # run again, as a crash's are
                    break
        except KeyboardInterrupt:
            summary.interrupted = True
            self.abort()
            _kill_children()
            summary.wall_time_s = time.perf_counter() - t0
            return summary
        except BaseException:  # a full disk (stops_execution): no further run starts
            self.abort()
            raise
        if broken and pool is not None:
            self._retire(pool)
        if broken:  # a worker died: let the executor isolate the culprit, then rebuild
            with self._recovering:
                if self.aborted:  # killed by abort(), not by one of these runs
                    summary.interrupted = True
                    summary.wall_time_s = time.perf_counter() - t0
                    return summary
                summary.crashes += 1
                again = execute(
                    sorted(broken),
                    self.fn,
                    jobs=self.jobs,
                    quiet=True,
                    on_record=on_record,
                    on_lost=on_lost,
                    preload=self.preload,
                )
                for record_status, n in again.counts.items():
                    summary.counts[record_status] = summary.counts.get(record_status, 0) + n
                summary.failures += again.failures
                summary.crashes += again.crashes
                summary.interrupted = again.interrupted
        summary.wall_time_s = time.perf_counter() - t0
        return summary
