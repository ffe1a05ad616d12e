"""Criteria of many etas at once, in threads, where asked for.

The tuning's criteria are first-order filter passes (:func:`fddflight.fdd.iir.lfilter`)
and numpy reductions, which run without the GIL: threads of this process share the
traces (no copy to a worker process) and give the same bits as one thread, each eta's
numbers being computed alone (``tests/test_tune_threads.py``).

One thread is the default. Since the filter is compiled (about 8x scipy's), what is
left of an eta's criteria is mostly Python and small arrays under the GIL: two threads
on the 2 cores took more CPU and were not faster (the tuning stage on a full cache,
alternated: parent CPU 14.9-22.8 s with one thread against 20.1-28.7 s with two; the
whole campaign's tuning 108 s against 117 s, in a slower hour for the one thread).
:data:`THREADS_ENV` sets another count.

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

#: threads for the criteria; ``1`` (the default) or ``0`` evaluates in the calling thread
THREADS_ENV = "FDDFLIGHT_EVAL_THREADS"

_lock = threading.Lock()
_pool: ThreadPoolExecutor | None = None


def eval_threads() -> int:
    """Threads for the criteria: :data:`THREADS_ENV`, else 1 (module docstring)."""
    raw = os.environ.get(THREADS_ENV, "").strip()
    if raw:
        try:
            return max(1, int(raw))
        except ValueError:
            raise ValueError(f"{THREADS_ENV}={raw!r}: expected a whole number") from None
    return 1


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
