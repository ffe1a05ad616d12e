"""Read ahead: the next few items of a sequence loaded in a thread while the caller
works on the current one (compaction's reads and footer parses beside its writing)."""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

__all__ = ["prefetched"]


def prefetched(load: Callable[[Any], Any], items: Sequence[Any], ahead: int) -> Any:
    """``load(item)`` for each item, in order, the next ``ahead`` loaded in a thread while
    the caller works on the current one: a part's reads and footer parses overlap its
    writing, and at most ``ahead + 2`` runs are in memory (the caller's last, the one it
    takes, and ``ahead`` loaded or loading)."""
    with ThreadPoolExecutor(max_workers=1) as pool:
        pending: deque[Future[Any]] = deque()
        try:
            for item in items:
                pending.append(pool.submit(load, item))
                if len(pending) > ahead:
                    yield pending.popleft().result()
            while pending:
                yield pending.popleft().result()
        finally:  # the caller stopped early (an error): drop what is not started
            for f in pending:
                f.cancel()
