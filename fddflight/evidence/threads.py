"""Criteria of many etas at once on the parent's cores, in threads.

The tuning's criteria are first-order filter passes (:func:`fddflight.fdd.iir.lfilter`)
and numpy reductions over arrays of thousands of samples, which run without the GIL:
threads of this process share the traces (no copy to a worker process) and give the
same bits as one thread, each eta's numbers being computed alone
(``tests/test_tune_threads.py``). They run while the simulation workers wait for the
parent (between a search's levels and generations), so they take cores that would
otherwise be idle.

Examples
--------
>>> thread_map(lambda x: x * x, [1, 2, 3])
[1, 4, 9]
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from typing import Any, TypeVar

T = TypeVar("T")

#: ``1`` (or ``0``) evaluates in the calling thread only (an ablation, a debugger)
THREADS_ENV = "FDDFLIGHT_EVAL_THREADS"

_lock = threading.Lock()
_pool: ThreadPoolExecutor | None = None


def eval_threads() -> int:
    """Threads for the criteria: :data:`THREADS_ENV`, else one per core."""
    raw = os.environ.get(THREADS_ENV, "").strip()
    if raw:
        try:
            return max(1, int(raw))
        except ValueError:
            raise ValueError(f"{THREADS_ENV}={raw!r}: expected a whole number") from None
    return max(1, os.cpu_count() or 1)


def _executor(n: int) -> ThreadPoolExecutor:
    global _pool
    with _lock:
        if _pool is None or _pool._max_workers != n:  # made once per thread count
            _pool = ThreadPoolExecutor(max_workers=n, thread_name_prefix="fddflight-eval")
        return _pool


def thread_map(fn: Callable[[Any], T], items: Iterable[Any]) -> list[T]:
    """``[fn(x) for x in items]``, in order, over :func:`eval_threads` threads.

    ``fn`` must be safe to call from several threads at once (the tuning's evaluators
    read shared arrays and guard their caches). The first exception is raised.
    """
    items = list(items)
    n = eval_threads()
    if n <= 1 or len(items) <= 1:
        return [fn(x) for x in items]
    return list(_executor(n).map(fn, items))


__all__ = ["THREADS_ENV", "eval_threads", "thread_map"]
