"""The compaction's read-ahead (``store._prefetch.prefetched``): order, a bounded number
of runs in memory, and errors, on both sides, that reach the caller."""

from __future__ import annotations

import threading

import pytest

from fddflight.store._prefetch import prefetched as _prefetched


def test_items_come_back_in_order_each_loaded_once():
    calls: list[int] = []
    lock = threading.Lock()

    def load(i: int) -> int:
        with lock:
            calls.append(i)
        return i * i

    assert list(_prefetched(load, range(50), ahead=3)) == [i * i for i in range(50)]
    assert sorted(calls) == list(range(50))


def test_at_most_ahead_runs_are_loaded_before_the_caller_takes_one():
    loaded: list[int] = []
    gate = threading.Event()

    def load(i: int) -> int:
        loaded.append(i)
        return i

    it = _prefetched(load, range(10), ahead=2)
    assert next(it) == 0
    gate.wait(0.2)  # give the loader every chance to run further ahead than it may
    # item 0 was taken; items 1 and 2 may be loaded (ahead=2), item 3 only once 1 is taken
    assert loaded == [0, 1, 2]
    assert next(it) == 1
    gate.wait(0.2)
    assert loaded == [0, 1, 2, 3]
    it.close()


def test_a_load_error_reaches_the_caller_at_its_item():
    def load(i: int) -> int:
        if i == 4:
            raise OSError("disk gone at item 4")
        return i

    got = []
    with pytest.raises(OSError, match="item 4"):
        for x in _prefetched(load, range(10), ahead=2):
            got.append(x)
    assert got == [0, 1, 2, 3]


def test_a_caller_that_stops_early_leaves_no_load_running():
    loaded: list[int] = []

    def load(i: int) -> int:
        loaded.append(i)
        return i

    it = _prefetched(load, range(1000), ahead=2)
    next(it)
    it.close()  # the writer failed: the generator is closed, its pool shut down
    n = len(loaded)
    assert n <= 4
    threading.Event().wait(0.1)
    assert len(loaded) == n
