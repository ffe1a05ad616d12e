"""Local workers that cannot start: one line at once, not every run a crash.

Regression: a script that called ``run_pipeline`` at its top level (no ``if __name__ ==
"__main__":``) had every worker re-import it and die while starting; each run was
retried alone in a fresh pool, recorded ``worker crashed``, and the worst-case stage
went on for ten minutes printing a traceback per worker.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time

from fddflight.execution.executor import LocalPool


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
