"""Run a list of RunSpecs into a store directory, resumably, and return their records.

:func:`run_batch` is the building block of every stage that needs new simulations
after the campaign (the worst-case search, the C_LF amplitude bisection of tuning):
it runs the given runs through :func:`fddflight.execution.executor.execute` with the
campaign's worker body (:func:`fddflight.execution.worker.execute_task` on a
:class:`~fddflight.execution.worker.RunTask`: fly, write the trace, write the record),
so a batch run is stored exactly like a campaign run (``runs/<id>.json`` +
``traces/<id>.parquet``).

Resume: a run whose record in ``store_dir`` is intact (parsable, its trace present
with the recorded size) and whose status is not ``error`` is not run again; its
stored record is returned. Run ids are the cache keys, so give runs ids derived from
their inputs (``fddflight.execution.expand``): then a re-evaluated point costs nothing.
Duplicate ids in one call are run once.

Early stop (``stop``, a :class:`~fddflight.execution.stop.StopRule`): each fault run
ends at the last row its criteria read (:mod:`fddflight.execution.stop`). A stopped
run is another result than a full one or one stopped under another rule, so a
finished fault run is reused only when its record's ``stop_rule`` is this rule's
digest (a record from before early stops, or from a full-length batch, has none and
is flown again); fault-free runs never stop and are reused as before.

``store_dir`` is a plain folder (created if missing; it needs no manifest): the
caller owns it (and its lock, if any).

Many small batches (one per generation of a search): pass a pool from
:func:`campaign_pool` (a :class:`~fddflight.execution.executor.LocalPool`) so the
worker processes (and the aircraft each has loaded, ~0.7 s per process) live across
calls instead of a new pool per call. A pool break (a worker crash) falls back to
:func:`~fddflight.execution.executor.execute` for the runs it held, which isolates the
culprit as usual, and the pool is rebuilt for the next call.
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from fddflight.execution.context import PRELOAD
from fddflight.execution.executor import ExecSummary, LocalPool, execute
from fddflight.execution.stop import StopRule
from fddflight.execution.worker import (
    SEARCH_TRACE_COLUMNS,
    FinishedRecord,
    RunTask,
    execute_task,
    lost_record,
)
from fddflight.store import RETRY_STATUSES, Store, find_record, location
from fddflight.store.parts import Scan

Record = dict[str, Any]

__all__ = [
    "BatchStats",
    "LocalPool",
    "campaign_pool",
    "finished_records",
    "run_batch",
]


@dataclass
class BatchStats:
    """Counters accumulated over the :func:`run_batch` calls it is passed to."""

    calls: int = 0
    requested: int = 0  # run ids asked for (after de-duplication)
    reused: int = 0  # already finished in the store: not simulated
    simulated: int = 0  # run now
    wall_time_s: float = 0.0  # spent executing new runs
    counts: dict[str, int] = field(default_factory=dict)  # statuses of the runs simulated
    crashes: int = 0
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False, compare=False)

    def add(self, summary: ExecSummary, requested: int, reused: int) -> None:
        with self._lock:  # batches of two threads may end at once
            self._add(summary, requested, reused)

    def _add(self, summary: ExecSummary, requested: int, reused: int) -> None:
        self.calls += 1
        self.requested += requested
        self.reused += reused
        self.simulated += summary.done
        self.wall_time_s += summary.wall_time_s
        self.crashes += summary.crashes
        for k, v in summary.counts.items():
            self.counts[k] = self.counts.get(k, 0) + v


def campaign_pool(jobs: int | None = None) -> LocalPool:
    """A :class:`~fddflight.execution.executor.LocalPool` running the campaign's worker
    body (:func:`~fddflight.execution.worker.execute_task`) with its preloaded modules."""
    return LocalPool(jobs, execute_task, preload=PRELOAD)


def finished_records(
    store_dir: str | os.PathLike[str],
    run_ids: Iterable[str],
    *,
    retry: Iterable[str] = RETRY_STATUSES,
) -> dict[str, Record]:
    """``{run_id: record}`` of the given runs already finished in ``store_dir``.

    A record counts when it parses, its trace (if it names one) exists with the
    recorded size, and its status is not in ``retry`` (default: ``error``).
    """
    store = Store(store_dir, {})
    retry = frozenset(retry)
    out: dict[str, Record] = {}
    scan = Scan()  # a part's footer checked once, the index listed once
    for run_id in run_ids:
        path = find_record(store_dir, run_id)  # its per-run file, else its record part
        if not path.exists():
            continue
        record, problem = store.check_record(path, scan)
        if record is not None and problem is None and record["status"] not in retry:
            out[run_id] = record
    return out


def run_batch(
    runs: Sequence[Any],
    fdd_config: Any,
    store_dir: str | os.PathLike[str],
    jobs: int | None = None,
    scheduler: str | None = None,
    quiet: bool = True,
    *,
    t_d_s: float | None = None,
    simulate: Callable[..., Any] | None = None,
    max_in_flight: int | None = None,
    desc: str = "batch",
    stats: BatchStats | None = None,
    pool: LocalPool | None = None,
    trace_columns: tuple[str, ...] | None = SEARCH_TRACE_COLUMNS,
    stop: StopRule | None = None,
) -> list[Record]:
    """Run every RunSpec not already finished in ``store_dir``; return all their records.

    Parameters
    ----------
    runs : sequence of RunSpec
        Runs with stable ids (duplicates by id are run once).
    fdd_config : FDDConfig or None
        The online detector flown with each run (its ``r_deg, theta, alarm`` columns);
        None flies without one. Criteria for other parameters are computed from the
        logged ``y, u`` later, so any config works for them.
    store_dir : path
        Folder receiving ``runs/<id>.json`` and ``traces/<id>.parquet``.
    jobs, scheduler : optional
        As for :func:`fddflight.execution.executor.execute` (local processes by default,
        ``"local"`` or a Dask scheduler address).
    quiet : bool
        No progress bar.
    t_d_s : float, optional
        Detectability window for the per-run summary metrics of the record.
    simulate : callable, optional
        Replaces ``fddflight.plant.sim.simulate`` (tests: a picklable fake plant).
    max_in_flight : int, optional
        Bound on submitted tasks (default ``2 * jobs``).
    desc : str
        Progress bar label.
    stats : BatchStats, optional
        Updated with what this call reused and simulated.
    pool : LocalPool, optional
        Persistent local workers (ignored with a ``scheduler``): saves starting a pool
        per call.
    trace_columns : tuple of str or None
        Columns kept in each trace (default
        :data:`~fddflight.execution.worker.SEARCH_TRACE_COLUMNS`: search runs are many,
        and a full trace is about 1 MB); None keeps every column.
    stop : StopRule, optional
        End each fault run at the last row its criteria read (see the module
        docstring); None flies every run to its end.

    Returns
    -------
    list of dict
        One record per input run, in input order (a duplicate id gets the same record).

    Raises
    ------
    KeyboardInterrupt
        When the execution was interrupted (Ctrl-C); every run finished so far is on disk.
    """
    store_dir = str(store_dir)
    root = location(store_dir)
    (root / "runs").mkdir(parents=True, exist_ok=True)
    (root / "traces").mkdir(parents=True, exist_ok=True)
    unique: dict[str, Any] = {}
    for run in runs:
        unique.setdefault(run.run_id, run)
    records = finished_records(store_dir, unique)
    if stop is not None:  # a run stopped under another rule (or none) is another result
        records = {
            rid: rec
            for rid, rec in records.items()
            if rec.get("stop_rule") == stop.digest_for(unique[rid])
        }
    else:
        records = {rid: rec for rid, rec in records.items() if rec.get("stopped_at_s") is None}
    todo = [run for rid, run in unique.items() if rid not in records]
    summary = ExecSummary()
    if todo:

        def keep(record: Record) -> None:
            records[str(record["run_id"])] = record

        tasks = [
            (r.run_id, RunTask(r, fdd_config, store_dir, t_d_s, simulate, trace_columns, stop))
            for r in todo
        ]
        try:
            if pool is not None and scheduler is None:
                summary = pool.run(tasks, keep, lost_record(store_dir))
            else:
                summary = execute(
                    tasks,
                    execute_task,
                    jobs=jobs,
                    scheduler=scheduler,
                    max_in_flight=max_in_flight,
                    total=len(tasks),
                    quiet=quiet,
                    desc=desc,
                    on_record=keep,
                    on_lost=lost_record(store_dir),
                    preload=PRELOAD,
                    recover=FinishedRecord(store_dir),
                )
        except Exception as exc:
            if getattr(exc, "stop_execution", False):
                # a full disk: the workers were killed, maybe mid-write; their temporary
                # files go now, not on the rerun (as the campaign's simulate stage does)
                with contextlib.suppress(OSError):
                    Store(root, {}).clean_temp()
            raise
    if stats is not None:
        stats.add(summary, len(unique), len(unique) - len(todo))
    if summary.interrupted:
        raise KeyboardInterrupt
    missing = [rid for rid in unique if rid not in records]
    if missing:  # pragma: no cover - execute delivers a record for every task
        raise RuntimeError(f"run_batch: no record for {len(missing)} run(s), e.g. {missing[0]}")
    return [records[run.run_id] for run in runs]
