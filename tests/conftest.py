"""Fixtures shared by several test modules."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path
from typing import Any

import pytest

from fddflight.store.compact import ENABLE_ENV


@pytest.fixture(scope="module", autouse=True)
def _per_run_trace_files(request):
    """A module with ``PER_RUN_TRACE_FILES = True`` runs with compaction off: its tests
    damage, cut or glob the per-run files ``traces/<id>.parquet`` and ``runs/<id>.json``
    that a store holds until it is compacted (tests/test_compact.py and
    tests/test_compact_records.py cover the compacted store)."""
    if not getattr(request.module, "PER_RUN_TRACE_FILES", False):
        yield
        return
    old = os.environ.get(ENABLE_ENV)
    os.environ[ENABLE_ENV] = "0"
    try:
        yield
    finally:
        if old is None:
            os.environ.pop(ENABLE_ENV, None)
        else:
            os.environ[ENABLE_ENV] = old


@pytest.fixture
def tmpfs(tmp_path):
    """``mount(name, size, ro=False) -> Path``: a small tmpfs (skips where one cannot:
    the full-disk tests then rely on their injected ``ENOSPC`` cases)."""
    mounted: list[Path] = []

    def mount(name: str, size: str, ro: bool = False) -> Path:
        point = tmp_path / name
        point.mkdir()
        opts = f"size={size}" + (",ro" if ro else "")
        res = subprocess.run(
            ["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(point)], capture_output=True
        )
        if res.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here: {res.stderr.decode().strip()}")
        mounted.append(point)
        return point

    yield mount
    for point in reversed(mounted):
        subprocess.run(["umount", "-l", str(point)], capture_output=True)


def healthy_cluster(held: list, make: Any, n_workers: int, wait_s: float = 30.0) -> Any:
    """The last cluster in ``held`` once it has ``n_workers`` workers again (the nannies
    restart killed ones); else a new one from ``make(n_workers)``, appended to ``held``.
    Tests that kill workers share a module's cluster; a nanny that does not bring its
    worker back (seen under load in CI) must not leave the next test a cluster without
    workers."""
    if held:
        try:
            held[-1].wait_for_workers(n_workers, timeout=wait_s)
            return held[-1]
        except Exception:  # noqa: BLE001 - timed out: start afresh
            held.pop().close()
    held.append(make(n_workers))
    return held[-1]


@pytest.fixture(scope="module")
def _dask_clusters():
    held: list = []
    yield held
    for c in held:
        c.close()


@pytest.fixture
def cluster(_dask_clusters):
    """The module's Dask LocalCluster with both workers (as --scheduler local starts it);
    a fresh one when a test's killed workers were not brought back by their nannies."""
    from fddflight.execution.dask import local_cluster

    return healthy_cluster(_dask_clusters, local_cluster, 2)


@pytest.fixture
def killable_cluster():
    """A Dask cluster of its own with four workers, for a test whose runs kill four or
    more workers: in CI a nanny brought its killed worker back once at most, and a
    shared cluster of two was left without workers."""
    from fddflight.execution.dask import local_cluster

    with local_cluster(4) as own:
        yield own
