"""The worst case's first fault-free search, flown ahead on CPU time the tuning leaves idle.

The worst-case stage needs the tuned etas, so the campaign starts it after the tuning.
Its first fault-free search does not need them: the nominal eta's ``J_f`` search reads
only the grid and its own points (:func:`~fddflight.worstcase.algorithm.worst_case`:
the fault-free searches run in order and each reads the points of those before it;
the nominal's is the first), and a fault-free run never stops early, so its stored
result is the same whoever asked for it. The tuning, for its part, leaves about a
quarter of the two cores idle (its parent's criteria between the bisection's batches,
a batch's last runs, its problems without new runs).

So while the tuning runs, :class:`FlyAhead` runs that very search (:func:`fly_ahead`)
in a process of its own, with its own workers, all at idle priority (``SCHED_IDLE`` on
Linux, else nice 19: they get only CPU time nothing else wants), into the worst-case
store. When the tuning ends the campaign stops it: the runs in flight are killed, and
each finished one is stored (its record last, as every run). The stage's own nominal
``J_f`` search then asks for the same points in the same order, finds those runs in
the store and flies only the rest, so every point, value and table is that of a
stage without the run ahead (``tests/test_worstcase_ahead.py``); only the counts of
runs simulated and reused differ.

The process ignores Ctrl-C (the campaign stops it, as it stops the compaction) and
exits when the campaign's process dies.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import signal
import threading
from collections.abc import Callable
from typing import Any

from fddflight.evidence import discover_etas, nominal_eta
from fddflight.execution.batch import BatchStats
from fddflight.execution.context import campaign_context
from fddflight.execution.executor import one_line
from fddflight.execution.priority import idle_priority, prefer_oom_kill
from fddflight.scenario import Scenario
from fddflight.store import Location, is_remote, location
from fddflight.store.background import exit_with_campaign
from fddflight.worstcase.algorithm import worst_case
from fddflight.worstcase.stage import finished_grid, held_backend, open_worstcase_store

__all__ = ["FlyAhead", "fly_ahead", "start"]

#: how long :meth:`FlyAhead.stop` waits for the process to end before killing it
STOP_TIMEOUT_S = 20.0


def fly_ahead(
    root: Location | str,
    scenario: Scenario,
    *,
    jobs: int | None = None,
    simulate: Callable[..., Any] | None = None,
    stats: BatchStats | None = None,
) -> BatchStats:
    """Run the nominal eta's fault-free search into the worst-case store of ``root``.

    The worst-case stage's own first fault-free search, run alone: its new runs are
    stored, nothing else is written. Returns the batch counters.
    """
    root = location(root)
    stats = stats if stats is not None else BatchStats()
    grid = finished_grid(root, scenario)
    wc_store = open_worstcase_store(root, scenario)
    with contextlib.ExitStack() as stack:
        backend = held_backend(
            stack, root, wc_store, scenario, jobs=jobs, simulate=simulate, stats=stats
        )
        nominal = nominal_eta(scenario)
        worst_case(
            scenario,
            [nominal],
            backend,
            search=[nominal.label],
            options=scenario.worstcase_options,
            grid_runs=grid,
            abort=backend.abort,
            fault_free_only=True,
        )
    return stats


def _interrupt(signum: int, frame: Any) -> None:  # pragma: no cover - in the child
    raise KeyboardInterrupt


def _child(
    conn: Any,
    root: str,
    scenario: Scenario,
    jobs: int | None,
    simulate: Callable[..., Any] | None,
    pid: int,
) -> None:  # pragma: no cover - runs in the child process (tests/test_worstcase_ahead.py)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the campaign decides
    signal.signal(signal.SIGTERM, _interrupt)  # FlyAhead.stop
    threading.Thread(target=exit_with_campaign, args=(pid,), daemon=True).start()
    priority = idle_priority()
    prefer_oom_kill()  # short of memory, this process and its workers go first
    stats = BatchStats()
    outcome = "done"
    try:
        fly_ahead(root, scenario, jobs=jobs, simulate=simulate, stats=stats)
    except KeyboardInterrupt:
        outcome = "stopped"
    except Exception as exc:  # noqa: BLE001 - reported by the campaign; the stage flies all
        outcome = one_line(exc)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a stop now would only break the exit
    with contextlib.suppress(OSError):
        conn.send((outcome, stats.simulated, priority))
    conn.close()


class FlyAhead:
    """:func:`fly_ahead` in a process of its own at idle priority; :meth:`stop` ends it.

    Parameters
    ----------
    root, scenario, jobs, simulate
        As for :func:`fly_ahead`.
    context : multiprocessing context, optional
        Default the campaign workers' (:func:`fddflight.execution.context.campaign_context`).
    """

    def __init__(
        self,
        root: Location | str,
        scenario: Scenario,
        *,
        jobs: int | None = None,
        simulate: Callable[..., Any] | None = None,
        context: mp.context.BaseContext | None = None,
    ) -> None:
        ctx = context or campaign_context()
        self._conn, child_conn = ctx.Pipe(duplex=False)
        # not a daemon: it starts worker processes of its own (stop() ends it)
        self._proc = ctx.Process(
            target=_child,
            args=(child_conn, str(root), scenario, jobs, simulate, os.getpid()),
            name="fddflight-worstcase-ahead",
        )
        try:
            self._proc.start()
        except BaseException:
            self._conn.close()
            child_conn.close()
            raise
        child_conn.close()
        self.note: str | None = None

    @property
    def running(self) -> bool:
        """Whether its process is still alive (False once :meth:`stop` has returned)."""
        return self.note is None and self._proc.is_alive()

    def stop(self, during: str = "the stage before") -> str:
        """Stop the search now (if it still runs) and wait for its process; one line
        saying what it flew (``"done ..."``, or ``"not done ..."``: the stage flies all).

        The count is of the runs whose records reached the search: one a worker had
        just written when it was stopped is stored and reused, but not counted."""
        if self.note is not None:
            return self.note
        if self._proc.is_alive() and not self._conn.poll(0):
            with contextlib.suppress(OSError):
                self._proc.terminate()  # SIGTERM: KeyboardInterrupt in the child
        outcome, simulated, priority = "lost (its process ended without a result)", 0, ""
        try:
            if self._conn.poll(STOP_TIMEOUT_S):
                outcome, simulated, priority = self._conn.recv()
        except (EOFError, OSError):
            pass
        finally:
            self._conn.close()
            self._proc.join(STOP_TIMEOUT_S)
            if self._proc.is_alive():
                self._proc.kill()
                self._proc.join()
            self._proc.close()
        what = "the nominal eta's fault-free search"
        cpu = {"idle": "on idle CPU", "nice": "at nice 19"}.get(priority, "at normal priority")
        if outcome == "done":
            self.note = f"done during {during}: {what}, {simulated} runs {cpu}"
        elif outcome == "stopped":
            self.note = (
                f"done during {during}: {simulated} runs of {what} {cpu} "
                f"(stopped at the end of {during})"
            )
        else:
            self.note = f"not done during {during}: {outcome}"
        return self.note


def start(ctx: Any) -> FlyAhead | None:
    """The campaign's hook (``campaign.runner``): fly ahead while the stage before the
    worst case runs, on local workers into a local store only (a Dask cluster's workers
    are not the campaign's to share, and an object store's lock would be held by a
    process the campaign may have to kill)."""
    if ctx.scheduler is not None or is_remote(ctx.store.root):
        return None
    # the stage searches the eta discover_etas lists first: fly only if it is the
    # scenario's own (a tuning/nominal.json of another eta, left by a tuning that then
    # fails, would make these runs points the stage never asks for, yet adds to Table 2)
    if discover_etas(ctx.store.root, ctx.scenario)[0].key() != nominal_eta(ctx.scenario).key():
        return None
    return FlyAhead(ctx.store.root, ctx.scenario, jobs=ctx.jobs, simulate=ctx.simulate)
