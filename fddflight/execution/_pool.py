"""Local worker processes: their start-up and their end.

Workers are started by ``forkserver`` where available (``spawn`` otherwise:
:mod:`fddflight.execution.context`), ignore Ctrl-C and exit when the parent dies
(:func:`_init_worker`). A new pool proves that its workers start (:func:`prove_started`
runs one empty task): a worker that dies while it starts -- a script that starts a
campaign at import time without ``if __name__ == "__main__":``, which multiprocessing
re-imports in every worker, or a broken environment -- is :class:`WorkersCannotStart`
at once, one line, instead of every run recorded as a crash after two attempts each.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import signal
import threading
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

from fddflight.execution.context import in_main_thread
from fddflight.store.background import exit_with_campaign

#: how long a new pool's first worker may take to start and answer [s]
START_TIMEOUT_S = 300.0


class ExecutorError(RuntimeError):
    """The executor could not start (e.g. no Dask scheduler at the address); one line."""


class WorkersCannotStart(ExecutorError):
    """Local worker processes die as they start: no run can be flown (stops the stage)."""

    stop_execution = True


def _started() -> int:  # pragma: no cover - runs in workers
    return os.getpid()


def _init_worker(parent_pid: int) -> None:  # pragma: no cover - runs in workers
    """Local worker initializer: ignore Ctrl-C, die with the parent."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    t = threading.Thread(
        target=exit_with_campaign,
        args=(parent_pid, os.getppid(), 3),
        daemon=True,
        name="watch-parent",
    )
    t.start()


@contextlib.contextmanager
def sigint_deferred() -> Iterator[None]:
    """Hold a Ctrl-C that arrives inside until the block is done, then raise it.

    Around the spawn of a worker: interrupted half way, the child would be left
    rebuilding semaphores its parent is already removing (a ``SemLock._rebuild``
    traceback). No-op outside the main thread.
    """
    if not in_main_thread():
        yield
        return
    caught: list[int] = []
    old = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
        if caught and old is signal.default_int_handler:
            raise KeyboardInterrupt
        if caught and callable(old):
            old(signal.SIGINT, None)


def _kill_children() -> None:
    """Kill this process's own multiprocessing children still alive (after Ctrl-C)."""
    for p in mp.active_children():
        try:
            p.kill()
            p.join(timeout=5)
        except Exception:  # noqa: BLE001 - already gone
            pass


def _new_pool(jobs: int, ctx: mp.context.BaseContext) -> ProcessPoolExecutor:
    """A local pool whose workers ignore Ctrl-C and exit with this process, once one of
    them has run an empty task (else :class:`WorkersCannotStart`)."""
    pool = ProcessPoolExecutor(
        max_workers=jobs, mp_context=ctx, initializer=_init_worker, initargs=(os.getpid(),)
    )
    prove_started(pool, ctx.get_start_method())
    return pool


def prove_started(pool: ProcessPoolExecutor, start_method: str) -> None:
    """Run an empty task on a new ``pool``; kill it and raise :class:`WorkersCannotStart`
    when its worker dies while starting (or does not start in :data:`START_TIMEOUT_S`)."""
    try:
        with sigint_deferred():  # submit spawns the workers
            probe = pool.submit(_started)
        probe.result(timeout=START_TIMEOUT_S)
    except BrokenProcessPool:
        _kill_pool(pool)
        raise WorkersCannotStart(
            f"local worker processes ({start_method}) exit as they start: no run "
            "can be flown (their error is on stderr). A script that starts fddflight must "
            'do so under `if __name__ == "__main__":`, which multiprocessing needs'
        ) from None
    except TimeoutError:
        _kill_pool(pool)
        raise WorkersCannotStart(
            f"local worker processes ({start_method}) did not start in "
            f"{START_TIMEOUT_S:g} s: is the machine out of memory or processes?"
        ) from None
    except BaseException:
        _kill_pool(pool)
        raise


def _kill_pool(pool: ProcessPoolExecutor) -> None:
    """Stop a pool now: cancel what is queued, kill its workers (their writes are atomic).

    Also the way to retire a broken pool: CPython's own clean-up after a worker death
    can wait forever on a worker it spawned while it was terminating the others.
    """
    procs = getattr(pool, "_processes", None) or {}
    processes = list(procs.values())
    # before shutdown(), which drops it: a manager thread alive at exit races the atexit
    # wake-up of concurrent.futures ("Exception ignored ... Bad file descriptor")
    manager = getattr(pool, "_executor_manager_thread", None)
    for p in processes:
        try:
            p.kill()
        except Exception:  # noqa: BLE001 - already gone
            pass
    pool.shutdown(wait=False, cancel_futures=True)
    for p in processes:
        p.join(timeout=5)
    if manager is not None:
        manager.join(timeout=10)
