"""Cyclic garbage collection paused for a block that makes many short-lived objects."""

from __future__ import annotations

import gc
from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def collector_paused() -> Iterator[None]:
    """No cyclic garbage collection inside the block (reference counting still frees
    what has no cycle); the collector is enabled again after it if it was before.

    For a block that allocates thousands of acyclic objects (a compaction's parsed
    footers), whose collections would each walk every object of the process.
    """
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()
