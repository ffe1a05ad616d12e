"""The campaign runner with the fake plant: expansion, determinism across worker counts,
failures recorded, crashed workers, resume, a changed scenario refused, the CLI."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from _campaign_common import (
    N_RUNS,
    SCENARIO,
    assert_same_store,
    probe_stage,
    runs_frame,
    temp_files,
    trace_bytes,
    write_scenario,
)

from fddflight.campaign.runner import run_campaign
from fddflight.cli import main
from fddflight.evidence.detector import build_detector
from fddflight.execution.executor import WORKER_CRASHED, execute
from fddflight.execution.expand import derive_seed, expand
from fddflight.execution.fake import FakePlant
from fddflight.execution.worker import DETECTOR_COLUMNS, execute_run
from fddflight.plant.sim import MONITOR_COLUMNS
from fddflight.scenario import Scenario
from fddflight.store import Store, read_trace, trace_metadata

#: these tests read, damage or glob per-run trace files: compaction off (conftest)
PER_RUN_TRACE_FILES = True

CLI = [sys.executable, "-m", "fddflight"]


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory):
    return write_scenario(tmp_path_factory.mktemp("scenario"))


@pytest.fixture(scope="module")
def reference(tmp_path_factory, scenario_file):
    """An uninterrupted campaign with one worker: the store every other must equal."""
    out = tmp_path_factory.mktemp("ref") / "store"
    summary = run_campaign(scenario_file, out, jobs=1, quiet=True, simulate=FakePlant())
    assert summary.exit_code() == 0
    return out


# --------------------------------------------------------------------------- expansion


def test_expansion_counts_ids_and_seeds():
    scenario = Scenario.model_validate(SCENARIO)
    runs = expand(scenario)
    assert len(runs) == N_RUNS == scenario.run_counts()["runs"]
    assert len({r.run_id for r in runs}) == N_RUNS
    free = [r for r in runs if r.fault is None]
    faulty = [r for r in runs if r.fault is not None]
    assert len(free) == 8 and len(faulty) == 2
    assert all(r.run_id.startswith(f"ff-{r.maneuver.id}-{r.disturbance.id}-") for r in free)
    # fault runs fly the fault's maneuver with the fault's disturbances only
    assert all(r.maneuver.id == "turn_left_30" and r.disturbance.id == "calm" for r in faulty)
    assert all(r.run_id.startswith("f-jam-calm-") for r in faulty)
    assert all(len(r.run_id.rsplit("-", 1)[1]) == 16 for r in runs)
    # a disturbance is one signal of the set D: its seed, whatever the point or maneuver
    assert all(r.seed == derive_seed(7, f"disturbance:{r.disturbance.id}") for r in runs)
    assert len({r.seed for r in runs}) == len({r.disturbance.id for r in runs})


def test_ids_and_seeds_do_not_depend_on_order():
    base = Scenario.model_validate(SCENARIO)
    shuffled = Scenario.model_validate(
        {
            **SCENARIO,
            "maneuvers": SCENARIO["maneuvers"][::-1],
            "disturbances": SCENARIO["disturbances"][::-1],
        }
    )
    a = {r.run_id: r.seed for r in expand(base)}
    b = {r.run_id: r.seed for r in expand(shuffled)}
    assert a == b
    # another scenario seed: same ids (same inputs, on a seed-free grid), other seeds
    corners = {**SCENARIO, "sampling": {"plan": "corners"}}
    a = {r.run_id: r.seed for r in expand(Scenario.model_validate(corners))}
    reseeded = {r.run_id: r.seed for r in expand(Scenario.model_validate({**corners, "seed": 8}))}
    assert len(a) == 16 * 5 and reseeded.keys() == a.keys()
    assert all(reseeded[k] != a[k] for k in a)
    # derive_seed is hashlib-based: a fixed value, whatever PYTHONHASHSEED
    assert derive_seed(7, "x") == derive_seed(7, "x") != derive_seed(7, "y")
    code = "from fddflight.execution.expand import derive_seed; print(derive_seed(7, 'x'))"
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        env={"PYTHONHASHSEED": "123", "PATH": ""},
    ).stdout
    assert int(out) == derive_seed(7, "x")


# --------------------------------------------------------------------------- one run


def test_execute_run_writes_trace_then_record(tmp_path):
    scenario = Scenario.model_validate(SCENARIO)
    run = next(r for r in expand(scenario) if r.fault is not None)
    record = execute_run(run, scenario.fdd, tmp_path, simulate=FakePlant(), t_d_s=1.0)
    assert record["status"] == "ok" and record["run_id"] == run.run_id
    saved = json.loads((tmp_path / "runs" / f"{run.run_id}.json").read_text())
    assert saved == json.loads(json.dumps(record))
    table = read_trace(tmp_path, run.run_id)
    assert table.num_rows == record["trace_rows"] == 40
    assert {"u_deg", "y_deg"} <= set(table.column_names)
    # the online detector's columns are not stored: the trace's u and y give them back
    assert not set(DETECTOR_COLUMNS) & set(table.column_names)
    assert set(DETECTOR_COLUMNS) == set(MONITOR_COLUMNS)  # what the plant adds with a monitor
    y, u = (table.column(c).to_numpy() for c in ("y_deg", "u_deg"))
    r, theta, _ = build_detector(scenario.fdd, run.sim.dt_s).offline(y, u)
    assert theta.max() == pytest.approx(record["max_theta"], rel=1e-12)
    assert np.abs(r).max() == pytest.approx(record["max_abs_r_deg"], rel=1e-12)
    meta = trace_metadata(tmp_path / "traces" / f"{run.run_id}.parquet")
    assert meta["run"] == json.loads(json.dumps(run.to_dict()))
    assert meta["fdd"]["threshold"] == 0.05
    # the record carries every input and the summary
    for key, value in run.to_dict().items():
        assert record[key] == value
    assert record["detected"] is True and 0 <= record["detection_time_s"] <= 1.5
    assert record["false_alarm"] is False
    assert record["altitude_loss_ft"] > 0
    assert record["max_theta_fault_window"] <= record["max_theta"]


def test_execute_run_records_an_exception(tmp_path):
    scenario = Scenario.model_validate(SCENARIO)
    run = expand(scenario)[0]
    record = execute_run(run, scenario.fdd, tmp_path, simulate=FakePlant(raise_for=("ff-",)))
    assert record["status"] == "error"
    assert record["reason"] == f"RuntimeError: fake plant failure for {run.run_id}"
    assert record["trace_file"] is None
    assert not (tmp_path / "traces" / f"{run.run_id}.parquet").exists()


# --------------------------------------------------------------------------- determinism


def test_two_workers_equal_one_worker(tmp_path, reference, scenario_file):
    summary = run_campaign(scenario_file, tmp_path / "s", jobs=2, quiet=True, simulate=FakePlant())
    assert summary.exit_code() == 0 and summary.execution.done == N_RUNS
    assert_same_store(reference, tmp_path / "s")
    workers = set(pd.read_parquet(tmp_path / "s" / "runs.parquet").worker)
    assert len(workers) == 2  # both workers really ran
    assert not temp_files(tmp_path / "s")


def test_store_contents_and_readers(reference):
    import duckdb

    df = pd.read_parquet(reference / "runs.parquet")
    assert len(df) == N_RUNS and set(df.status) == {"ok"}
    traces = pd.read_parquet(reference / "traces")
    assert traces.run_id.nunique() == N_RUNS and len(traces) == 40 * N_RUNS
    q = duckdb.sql(
        f"SELECT r.fault_kind, count(*) FROM read_parquet('{reference}/traces/*.parquet') t "
        f"JOIN '{reference}/runs.parquet' r USING (run_id) GROUP BY 1 ORDER BY 1"
    ).fetchall()
    assert q == [("jam", 80), (None, 320)]
    manifest = json.loads((reference / "manifest.json").read_text())
    assert manifest["name"] == "mini" and manifest["runs_expected"] == N_RUNS
    assert manifest["last_campaign"]["counts"]["ok"] == N_RUNS


# --------------------------------------------------------------------------- failures


def test_a_raising_run_is_recorded_and_the_others_finish(tmp_path, scenario_file, capsys):
    bad = "ff-level-noisy"
    summary = run_campaign(
        scenario_file, tmp_path / "s", jobs=2, simulate=FakePlant(raise_for=(bad,))
    )
    assert summary.exit_code() == 1
    df = pd.read_parquet(tmp_path / "s" / "runs.parquet")
    errors = df[df.status == "error"]
    assert len(errors) == 2 and all(errors.run_id.str.startswith(bad))
    assert all(errors.reason.str.startswith("RuntimeError: fake plant failure"))
    assert (df.status == "ok").sum() == N_RUNS - 2
    out = capsys.readouterr().out
    assert "error 2" in out and bad in out


def test_a_crashing_worker_is_recorded_and_the_others_finish(tmp_path, scenario_file):
    victim = "f-jam-calm"
    summary = run_campaign(
        scenario_file, tmp_path / "s", jobs=2, quiet=True, simulate=FakePlant(crash_for=(victim,))
    )
    assert summary.exit_code() == 1
    assert summary.execution.crashes >= 2
    df = pd.read_parquet(tmp_path / "s" / "runs.parquet").set_index("run_id")
    crashed = df[df.status == "error"]
    assert sorted(crashed.index) == sorted(i for i in df.index if i.startswith(victim))
    assert set(crashed.reason) == {WORKER_CRASHED}
    assert crashed.altitude_ft.notna().all()  # the inputs are kept for crashed runs
    assert (df.status == "ok").sum() == N_RUNS - 2


def test_a_worker_crashing_once_is_retried(tmp_path, reference, scenario_file):
    plant = FakePlant(crash_for=("ff-level-calm",), crash_once_dir=str(tmp_path / "marks"))
    summary = run_campaign(scenario_file, tmp_path / "s", jobs=2, quiet=True, simulate=plant)
    assert summary.exit_code() == 0 and summary.execution.crashes >= 1
    assert_same_store(reference, tmp_path / "s")


def test_executor_bounds_in_flight_and_pulls_lazily():
    pulled = []

    def tasks():
        for i in range(12):
            pulled.append(i)
            yield f"t{i}", i

    seen = []

    def on_record(record):
        # when a result arrives, at most max_in_flight + done tasks have been pulled
        seen.append(len(pulled) - len(seen))

    summary = execute(tasks(), _square, jobs=2, max_in_flight=3, quiet=True, on_record=on_record)
    assert summary.counts == {"ok": 12} and summary.submitted == 12
    assert max(seen) <= 3


def _square(payload):  # a top-level worker function for the executor test
    return {"run_id": f"t{payload}", "status": "ok", "value": payload * payload}


# --------------------------------------------------------------------------- resume


def test_resume_skips_finished_runs_and_redoes_broken_ones(tmp_path, reference, scenario_file):
    out = tmp_path / "s"
    first = run_campaign(scenario_file, out, jobs=2, quiet=True, simulate=FakePlant())
    assert (first.skipped, first.execution.done) == (0, N_RUNS)
    again = run_campaign(scenario_file, out, jobs=2, quiet=True, simulate=FakePlant())
    assert (again.skipped, again.execution.done) == (N_RUNS, 0)
    ids = sorted(p.stem for p in (out / "runs").glob("*.json"))
    (out / "runs" / f"{ids[0]}.json").unlink()  # never finished
    (out / "runs" / f"{ids[1]}.json").write_text('{"run_id": "')  # torn record
    trace = out / "traces" / f"{ids[2]}.parquet"
    trace.write_bytes(trace.read_bytes()[:50])  # torn trace
    third = run_campaign(scenario_file, out, jobs=2, quiet=True, simulate=FakePlant())
    assert (third.skipped, third.execution.done) == (N_RUNS - 3, 3)
    assert_same_store(reference, out)


def test_error_runs_are_redone_on_resume(tmp_path, reference, scenario_file):
    out = tmp_path / "s"
    run_campaign(scenario_file, out, jobs=1, quiet=True, simulate=FakePlant(raise_for=("f-jam",)))
    fixed = run_campaign(scenario_file, out, jobs=1, quiet=True, simulate=FakePlant())
    assert (fixed.skipped, fixed.execution.done, fixed.exit_code()) == (N_RUNS - 2, 2, 0)
    assert_same_store(reference, out)


# --------------------------------------------------------------------------- CLI


def _cli(*args, env_fake="{}", cwd=None, timeout=120):
    import os

    env = {**os.environ, "FDDFLIGHT_FAKE_PLANT": env_fake}
    return subprocess.run(
        [*CLI, *args], capture_output=True, text=True, env=env, cwd=cwd, timeout=timeout
    )


def test_cli_run_status_and_changed_scenario(tmp_path, reference, scenario_file):
    out = tmp_path / "s"
    res = _cli("campaign", "run", str(scenario_file), "--out", str(out), "--jobs", "2")
    assert res.returncode == 0, res.stderr
    assert "campaign mini: 10 runs" in res.stdout
    assert_same_store(reference, out)
    # status
    assert main(["campaign", "status", str(out)]) == 0
    res = _cli("campaign", "status", str(out), "--json")
    status = json.loads(res.stdout)
    assert status["complete"] and status["done"] == N_RUNS and status["missing"] == 0
    # a changed scenario is refused: exit 2, one line, nothing touched
    before = trace_bytes(out)
    changed = write_scenario(tmp_path, "changed.yaml", seed=8)
    res = _cli("campaign", "run", str(changed), "--out", str(out))
    assert res.returncode == 2
    assert res.stderr.count("\n") == 1 and "another version of scenario 'mini'" in res.stderr
    assert trace_bytes(out) == before
    # --restart moves the old results aside and starts afresh
    res = _cli("campaign", "run", str(changed), "--out", str(out), "--restart", "--quiet")
    assert res.returncode == 0, res.stderr
    aside = [p for p in tmp_path.iterdir() if p.name.startswith("s.old-")]
    assert len(aside) == 1 and trace_bytes(aside[0]) == before
    assert Store.open(out).manifest["scenario"]["seed"] == 8


def test_cli_exit_codes(tmp_path, scenario_file):
    out = tmp_path / "s"
    res = _cli(
        "campaign",
        "run",
        str(scenario_file),
        "--out",
        str(out),
        "--jobs",
        "2",
        env_fake=json.dumps({"diverge_for": ["ff-turn"], "trim_fail_for": ["f-jam"]}),
    )
    assert res.returncode == 1
    assert "diverged 4" in res.stdout and "trim_failed 2" in res.stdout
    # the failed runs are named by what they are, the id in brackets
    assert re.search(
        r"    jam, calm, \d+ ft [\d.]+ kt [\d.]+ t [\d.]+ %MAC \[f-jam-calm-\w+\]: "
        r"trim_failed",
        res.stdout,
    ), res.stdout
    df = runs_frame(out)
    assert (df[df.status == "trim_failed"].trace_rows == 0).all()
    assert (main(["campaign", "status", str(out)])) == 0  # complete, though not all ok
    bad = tmp_path / "bad.yaml"
    bad.write_text(json.dumps({**SCENARIO, "sim": {"duration_s": -1}}))
    res = _cli("campaign", "run", str(bad), "--out", str(tmp_path / "never"))
    assert res.returncode == 2 and "sim.duration_s" in res.stderr
    assert res.stderr.count("\n") == 1 and not (tmp_path / "never").exists()
    assert _cli("campaign", "run", str(scenario_file), "--jobs", "0").returncode == 2
    assert _cli("campaign", "status", str(tmp_path)).returncode == 2
    res = _cli("campaign", "run", str(tmp_path / "missing.yaml"))
    assert res.returncode == 2 and res.stderr.count("\n") == 1


def test_later_stages_run_in_order_and_a_failure_is_reported(tmp_path):
    from fddflight.pipeline import STAGES
    from fddflight.scenario import STAGES as NAMES

    assert list(STAGES) == [n for n in NAMES if n != "simulate"]

    def broken(ctx):
        raise RuntimeError("boom")

    path = write_scenario(tmp_path, stages=["simulate", "worstcase", "report"])
    summary = run_campaign(
        path,
        tmp_path / "s",
        jobs=1,
        quiet=True,
        simulate=FakePlant(),
        stages={"worstcase": broken, "report": probe_stage},
    )
    assert summary.stages == {
        "simulate": f"done ({N_RUNS} runs flown, 0 already finished)",
        "worstcase": "failed (RuntimeError: boom)",
        "report": f"done (saw {N_RUNS} ok runs in s; out of date: report.html missing)",
    }
    assert summary.exit_code() == 1
    assert Store.open(tmp_path / "s").manifest["last_campaign"]["stages"] == summary.stages


def test_a_stage_without_runner_is_refused_before_simulating(tmp_path):
    path = write_scenario(tmp_path, stages=["simulate", "report"])
    with pytest.raises(ValueError, match="no runner for stage"):
        run_campaign(path, tmp_path / "s", jobs=1, quiet=True, simulate=FakePlant())
    assert not (tmp_path / "s" / "runs").exists()


def test_regression_a_killed_pool_left_its_manager_thread_running():
    """CI: a full disk stopped the campaign and the process printed 'Exception ignored
    ... Bad file descriptor' at exit (besides its one line): _kill_pool joined the
    pool's manager thread only after shutdown() had dropped the reference to it, so the
    thread was still closing its wake-up pipe when concurrent.futures' atexit hook
    wrote to it. Every pool killed with work in flight now has its manager thread gone."""
    import multiprocessing as mp
    import time
    from concurrent.futures import ProcessPoolExecutor

    from fddflight.execution.executor import _kill_pool

    ctx = mp.get_context("forkserver")
    still_running = 0
    for _ in range(5):
        pool = ProcessPoolExecutor(2, mp_context=ctx)
        for _ in range(4):
            pool.submit(time.sleep, 30)
        time.sleep(0.2)  # the workers have taken their first tasks
        manager = pool._executor_manager_thread
        _kill_pool(pool)
        still_running += manager.is_alive()
    assert still_running == 0
