"""The local workers' start method and their forkserver, on the standard library alone.

Kept apart from :mod:`fddflight.execution._pool` (which imports the store, and with it
pyarrow) so that ``fddflight campaign run`` can start the forkserver first thing
(:func:`campaign_context`): its preload (jsbsim, numpy, the plant: about 0.6 s) then runs on
the other core while the command imports the pipeline, instead of after it.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
import threading
from collections.abc import Iterable

#: what a worker imports once, in the forkserver, before any run (every stage's pool)
PRELOAD = ("fddflight.execution.worker", "fddflight.fdd.detector", "fddflight.plant.sim")


def mp_context() -> mp.context.BaseContext:
    """forkserver where available (Linux, macOS), else spawn; never plain fork."""
    methods = mp.get_all_start_methods()
    return mp.get_context("forkserver" if "forkserver" in methods else "spawn")


def in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def start_forkserver(ctx: mp.context.BaseContext) -> None:
    """Start the resource tracker, then the forkserver with SIGINT blocked.

    The blocked mask is inherited across fork and exec: the forkserver's start-up and
    preload, and every worker it forks, never see the terminal's Ctrl-C (the parent
    decides; the forkserver then ignores SIGINT itself, the workers' initializer too).
    In the parent a Ctrl-C meanwhile stays pending and is raised once it is unblocked:
    nothing is lost (SIGINT is never set to SIG_IGN here). The resource tracker is
    started first because starting it unblocks SIGINT (CPython blocks it around that
    spawn itself). Once running, the forkserver is this process's for good: a later
    call (another preload, another environment) reuses it.
    """
    if ctx.get_start_method() != "forkserver" or not in_main_thread():
        return
    from multiprocessing import forkserver, resource_tracker

    resource_tracker.ensure_running()
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        forkserver.ensure_running()
    finally:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def worker_context(preload: Iterable[str] = ()) -> mp.context.BaseContext:
    """:func:`mp_context` with ``preload`` imported once in the forkserver."""
    ctx = mp_context()
    preload = list(preload)
    if preload and ctx.get_start_method() == "forkserver":
        ctx.set_forkserver_preload(preload)  # type: ignore[attr-defined]
    start_forkserver(ctx)
    return ctx


def campaign_context() -> mp.context.BaseContext:
    """The start method the campaign's local workers use (forkserver with
    :data:`PRELOAD`, started from the calling thread if not running yet), for every
    process of the campaign's. Returns at once: the forkserver imports its preload while
    the caller goes on."""
    return worker_context(PRELOAD)
