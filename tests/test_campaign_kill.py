"""Interrupting a campaign (kill -9 of the parent, kill -9 of a worker, Ctrl-C) loses no
finished run, leaves no corrupt file, and the same command then completes the store
exactly as an uninterrupted campaign would have."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import psutil
import pytest
from _campaign_common import N_RUNS, assert_same_store, default_sigint, temp_files, write_scenario

from fddflight.campaign.runner import run_campaign
from fddflight.execution.fake import FakePlant

CLI = [sys.executable, "-m", "fddflight"]


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory):
    return write_scenario(tmp_path_factory.mktemp("scenario"))


@pytest.fixture(scope="module")
def reference(tmp_path_factory, scenario_file):
    out = tmp_path_factory.mktemp("ref") / "store"
    assert run_campaign(scenario_file, out, jobs=2, quiet=True, simulate=FakePlant()).all_ok
    return out


def _start(scenario_file, out, fake):
    env = {**os.environ, "FDDFLIGHT_FAKE_PLANT": json.dumps(fake)}
    return subprocess.Popen(
        [*CLI, "campaign", "run", str(scenario_file), "--out", str(out), "--jobs", "2"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=default_sigint,
    )


def _records(out):
    return len(list((out / "runs").glob("*.json"))) if (out / "runs").is_dir() else 0


def _wait_records(proc, out, n, timeout=60.0):
    deadline = time.monotonic() + timeout
    while _records(out) < n:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "campaign made no progress"
        time.sleep(0.02)


def _workers(proc):
    """The pool's worker processes (children of the forkserver, grandchildren of the CLI)."""
    return [c for c in psutil.Process(proc.pid).children(recursive=True) if c.ppid() != proc.pid]


def _computing(procs, timeout=10.0):
    """The processes of ``procs`` still alive after ``timeout`` (zombies count as dead)."""
    deadline = time.monotonic() + timeout
    while True:
        alive = []
        for p in procs:
            try:
                if p.status() != psutil.STATUS_ZOMBIE:
                    alive.append(p)
            except psutil.NoSuchProcess:
                pass
        if not alive or time.monotonic() > deadline:
            return alive
        time.sleep(0.1)


def _finish(scenario_file, out):
    res = subprocess.run(
        [*CLI, "campaign", "run", str(scenario_file), "--out", str(out), "--jobs", "2"],
        env={**os.environ, "FDDFLIGHT_FAKE_PLANT": "{}"},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    return res.stdout


def test_kill_9_of_the_parent_then_rerun(tmp_path, scenario_file, reference):
    out = tmp_path / "s"
    proc = _start(scenario_file, out, {"delay_s": 0.3})
    _wait_records(proc, out, 3)
    family = psutil.Process(proc.pid).children(recursive=True)
    proc.send_signal(signal.SIGKILL)
    alive = _computing(family)  # before reaping the parent: a zombie parent is dead too
    proc.communicate(timeout=10)
    assert not alive, f"orphans left computing: {alive}"  # workers die with the parent
    done_before = _records(out)
    assert 3 <= done_before < N_RUNS
    stdout = _finish(scenario_file, out)
    skipped = int(stdout.split(" runs, ")[1].split(" already finished")[0])
    assert skipped == done_before
    assert_same_store(reference, out)
    assert not temp_files(out)


def test_kill_9_of_a_worker_loses_nothing(tmp_path, scenario_file, reference):
    out = tmp_path / "s"
    proc = _start(scenario_file, out, {"delay_s": 0.3})
    _wait_records(proc, out, 2)
    workers = _workers(proc)
    assert workers
    workers[0].kill()
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 0, stderr  # the killed worker's run was redone elsewhere
    assert "worker crashes: 1" in stdout
    assert_same_store(reference, out)


def test_ctrl_c_stops_cleanly_then_resumes(tmp_path, scenario_file, reference):
    out = tmp_path / "s"
    proc = _start(scenario_file, out, {"delay_s": 0.3})
    _wait_records(proc, out, 2)
    family = psutil.Process(proc.pid).children(recursive=True)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=30)
    assert time.monotonic() - t0 < 10
    assert proc.returncode == 130, stderr
    assert "interrupted" in stderr and "interrupted" in stdout
    assert not _computing(family)
    done_before = _records(out)
    assert done_before < N_RUNS
    assert (out / "runs.parquet").exists()  # what finished is consolidated
    _finish(scenario_file, out)
    assert_same_store(reference, out)
    assert not temp_files(out)
