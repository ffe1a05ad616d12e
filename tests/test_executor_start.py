"""Local workers that cannot start: one line at once, not every run a crash.

Regression: a script that called ``run_pipeline`` at its top level (no ``if __name__ ==
"__main__":``) had every worker re-import it and die while starting; every run became
an ``error`` record after pools were rebuilt for it, a traceback printed per worker,
and the script went on (the turn's worst-case stage for ten minutes, 3 244 runs, before
it was stopped; the 40 runs below in a few seconds, exit 0).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from fddflight import cli
from fddflight.execution import executor
from fddflight.execution.executor import LocalPool, WorkersCannotStart

CI_SCENARIO = Path(__file__).resolve().parents[1] / "campaigns" / "ci.yaml"


def _echo(payload):  # a task body: a record from its payload
    return {"run_id": payload, "status": "ok"}


def test_a_new_pool_proves_its_workers_start():
    with LocalPool(2, _echo) as pool:
        got = []
        summary = pool.run([("a", "a"), ("b", "b")], got.append, lambda *a: {})
    assert summary.counts == {"ok": 2} and pool.started == 1
    assert sorted(r["run_id"] for r in got) == ["a", "b"]


def test_regression_a_script_without_main_guard_stops_at_once_with_one_line(tmp_path):
    script = tmp_path / "no_guard.py"
    script.write_text(
        textwrap.dedent(
            """
            from fddflight.execution.executor import execute

            def body(payload):
                return {"run_id": payload, "status": "ok"}

            # no `if __name__ == "__main__":`: every worker re-imports this file and
            # starts an execution of its own, which a daemonic worker may not
            tasks = [(f"r{i}", f"r{i}") for i in range(40)]
            summary = execute(tasks, body, jobs=2, quiet=True)
            print("FINISHED", summary.counts)
            """
        )
    )
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=240, cwd=tmp_path
    )
    elapsed = time.perf_counter() - t0
    assert proc.returncode != 0, proc.stdout
    assert "FINISHED" not in proc.stdout
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("fddflight.execution._pool.WorkersCannotStart: local worker processes")
    assert "exit as they start" in last and 'if __name__ == "__main__":' in last
    # one pool probed, not 40 runs retried alone twice each (that took minutes)
    assert proc.stderr.count("Traceback") <= 4, proc.stderr[-3000:]
    assert elapsed < 120


def _cannot_start(jobs, ctx):
    raise WorkersCannotStart("local worker processes (forkserver) exit as they start")


def test_campaign_run_gives_one_line_and_exit_2_when_workers_cannot_start(
    tmp_path, monkeypatch, capsys
):
    monkeypatch.setattr(executor, "_new_pool", _cannot_start)
    monkeypatch.setenv("FDDFLIGHT_FAKE_PLANT", "1")
    out = tmp_path / "out"
    code = cli.main(["campaign", "run", str(CI_SCENARIO), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err == "fddflight: error: local worker processes (forkserver) exit as they start"
    assert not list((out / "runs").glob("*.json"))  # nothing half-written


def test_any_command_whose_workers_cannot_start_ends_in_one_line(monkeypatch, capsys):
    """tune, worstcase, montecarlo: their stages raise it from run_batch."""
    parser = argparse.ArgumentParser()
    parser.set_defaults(handler=lambda args: _cannot_start(2, None))
    monkeypatch.setattr(cli, "build_parser", lambda: parser)
    assert cli.main([]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "fddflight: error: local worker processes (forkserver) exit as they start"


def test_a_pool_whose_worker_dies_in_its_initializer_is_workers_cannot_start():
    """The probe every local pool runs (the executor's, the tuning's EvalPool)."""
    import multiprocessing as mp
    import os
    from concurrent.futures import ProcessPoolExecutor

    from fddflight.execution.executor import prove_started

    pool = ProcessPoolExecutor(
        1, mp_context=mp.get_context("forkserver"), initializer=os._exit, initargs=(1,)
    )
    with pytest.raises(WorkersCannotStart, match="exit as they start"):
        prove_started(pool, "forkserver")
    healthy = ProcessPoolExecutor(1, mp_context=mp.get_context("forkserver"))
    try:
        prove_started(healthy, "forkserver")  # returns: its worker ran the empty task
        assert healthy.submit(abs, -3).result(timeout=60) == 3
    finally:
        healthy.shutdown()


def test_the_campaign_forkserver_starts_before_any_heavy_import():
    """`campaign run` starts the workers' forkserver first thing, so that its preload
    runs beside the command's own imports: the module that starts it imports no more
    than the standard library, and the call returns before the preload is done."""
    code = textwrap.dedent(
        """
        import json, sys, time
        from fddflight.execution.context import PRELOAD, campaign_context
        heavy = [m for m in ("numpy", "pyarrow", "jsbsim", "fddflight.store") if m in sys.modules]
        t0 = time.perf_counter()
        method = campaign_context().get_start_method()
        took = time.perf_counter() - t0
        print(json.dumps([method, heavy, took, [m in sys.modules for m in PRELOAD]]))
        """
    )
    run = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60
    )
    method, heavy, took, loaded = json.loads(run.stdout)
    assert heavy == [], heavy
    assert loaded == [False, False, False], "the preload runs in the forkserver, not here"
    if method == "forkserver":
        # the preload takes about 0.6 s on this machine, starting the server (and the
        # resource tracker) a few tens of ms: the call does not wait for the preload
        assert took < 0.5, took


def test_regression_stages_option_parsed_without_importing_the_pipeline():
    """`--stages` was checked against the pipeline's stages at parse time, importing the
    whole pipeline (about a second) before `_run` could start the forkserver."""
    code = (
        "import sys; from fddflight.cli import build_parser; "
        "args = build_parser().parse_args(['campaign', 'run', 'x.yaml', '--stages', "
        "'simulate,report']); print(args.stages, 'fddflight.pipeline' in sys.modules)"
    )
    run = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60
    )
    assert run.stdout.split() == ["('simulate',", "'report')", "False"], run.stdout
