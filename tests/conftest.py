"""Fixtures shared by several test modules."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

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
