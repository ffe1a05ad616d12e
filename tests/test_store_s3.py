"""A store on an object store: ``--out s3://bucket/prefix`` with Dask workers that share
no filesystem with it.

The test starts its own S3-compatible server (moto's ThreadedMotoServer on a free port
of 127.0.0.1, stopped at the end) and a real Dask scheduler with two worker processes
on loopback, runs the fake plant's small campaign into ``s3://`` and checks records,
traces and ``runs.parquet`` against a local run of the same scenario and seed.
"""

from __future__ import annotations

import io
import json
import logging
import os
import time
from pathlib import Path
from typing import Any

import pandas as pd
import pytest
from _campaign_common import N_RUNS, SCENARIO, runs_frame, trace_bytes, write_scenario
from _s3_common import (
    BUCKET,
    CREDENTIALS,
    boto3,
    bucket_objects,
    files_below,
    forget_clients,
    free_port,
    local_files,
    s3_client,
    same_stage_folder,
    start_server,
    stop_when_written,
    without_names,
)

from fddflight.campaign.runner import run_campaign
from fddflight.execution.fake import FakePlant
from fddflight.store import NONDETERMINISTIC_COLUMNS, Store, StoreError, StoreInUse

distributed = pytest.importorskip("distributed")

#: the local reference keeps per-run trace files (compaction off, tests/conftest.py):
#: the object store's traces are compared with them byte for byte
PER_RUN_TRACE_FILES = True

#: the module's S3 server by endpoint URL (a fault test stops it and starts another)
SERVERS: dict[str, Any] = {}


@pytest.fixture(scope="module")
def endpoint():
    """moto's S3 on 127.0.0.1:<free port>, with the environment pointing at it."""
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    SERVERS[url] = start_server(port)
    with pytest.MonkeyPatch.context() as mp:
        for key, value in {
            **CREDENTIALS,
            "AWS_ENDPOINT_URL": url,
            "AWS_DEFAULT_REGION": "us-east-1",
            # botocore: one attempt per call (s3fs still retries its own few): a stopped
            # server ends the fault tests in seconds, not after a minute of back-off
            "AWS_MAX_ATTEMPTS": "1",
        }.items():
            mp.setenv(key, value)
        mp.delenv("AWS_PROFILE", raising=False)
        forget_clients()
        boto3.client("s3").create_bucket(Bucket=BUCKET)
        yield url
        forget_clients()
    SERVERS.pop(url).stop()  # the one serving now (a test may have restarted it)


@pytest.fixture(scope="module")
def cluster(endpoint, tmp_path_factory):
    """Two Dask worker processes on loopback, started with the S3 environment in an
    empty folder of their own (their working and scratch directory): they get the
    store's URL, never a local path, and the test checks that folder afterwards."""
    import dask

    home = tmp_path_factory.mktemp("workers")
    with (
        dask.config.set({"distributed.scheduler.worker-saturation": 1.0}),
        pytest.MonkeyPatch.context() as mp,
    ):
        mp.chdir(home)
        cluster = distributed.LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=":0",
            local_directory=str(home / "scratch"),
            silence_logs=logging.ERROR,
        )
    cluster.home = home
    yield cluster
    cluster.close()


def _on(cluster) -> dict:
    """Run on the module's Dask workers: started with the S3 environment. (A local pool's
    forkserver keeps the environment of its first start in this pytest process, which
    may be before the S3 variables were set.)"""
    return {"scheduler": cluster.scheduler_address, "quiet": True, "simulate": FakePlant()}


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory):
    return write_scenario(tmp_path_factory.mktemp("scenario"))


@pytest.fixture(scope="module")
def reference(tmp_path_factory, scenario_file):
    out = tmp_path_factory.mktemp("ref") / "store"
    t0 = time.perf_counter()
    assert run_campaign(scenario_file, out, jobs=1, quiet=True, simulate=FakePlant()).all_ok
    return out, time.perf_counter() - t0


def test_dask_campaign_on_s3_equals_local_run(
    tmp_path, monkeypatch, endpoint, cluster, scenario_file, reference
):
    ref, local_s = reference
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)  # a relative path written by mistake would land here
    url = f"s3://{BUCKET}/mini"
    t0 = time.perf_counter()
    summary = run_campaign(
        scenario_file, url, scheduler=cluster.scheduler_address, quiet=True, simulate=FakePlant()
    )
    s3_s = time.perf_counter() - t0
    print(f"\n10-run fake campaign: local jobs=1 {local_s:.2f} s, s3 + Dask x2 {s3_s:.2f} s")
    assert summary.exit_code() == 0 and summary.execution.done == N_RUNS
    assert files_below(cwd) == [], "nothing of the store may be written locally"
    # nor by the workers: no trace, record or table of the store in their folder
    names = {p.name for p in (ref / "traces").iterdir()} | {
        p.name for p in (ref / "runs").iterdir()
    }
    names |= {"runs.parquet", "manifest.json", "run_ids.txt", "s3:"}
    written = [p for p in cluster.home.rglob("*") if p.name in names or p.suffix == ".parquet"]
    assert written == [], written

    objects = bucket_objects("mini")
    # traces: byte-identical to the local run's
    remote_traces = {k: v for k, v in objects.items() if k.startswith("traces/")}
    assert remote_traces == trace_bytes(ref)
    assert len(remote_traces) == N_RUNS
    # records: identical but for wall time, worker and time of writing
    drop = set(NONDETERMINISTIC_COLUMNS)
    for name in (p.name for p in (ref / "runs").glob("*.json")):
        local = json.loads((ref / "runs" / name).read_text())
        remote = json.loads(objects[f"runs/{name}"])
        assert {k: v for k, v in remote.items() if k not in drop} == {
            k: v for k, v in local.items() if k not in drop
        }
    # runs.parquet: the same rows; two Dask workers wrote them
    frame = pd.read_parquet(io.BytesIO(objects["runs.parquet"]))
    assert frame.worker.nunique() == 2
    frame = frame.drop(columns=list(drop)).sort_values("run_id").reset_index(drop=True)
    pd.testing.assert_frame_equal(frame, runs_frame(ref))
    # no lock and no temporary object left behind; the manifest names the scenario
    assert not [k for k in objects if k.rsplit("/", 1)[-1].startswith(".")]
    assert json.loads(objects["manifest.json"])["name"] == SCENARIO["name"]

    # the evidence layer reads the same arrays from the object store
    from fddflight.evidence.traces import load_traces

    a, b = load_traces(url), load_traces(ref)
    assert a.excluded == b.excluded == ()
    assert a.trace_set.run_ids == b.trace_set.run_ids and a.trace_set.n_fault == 2
    assert (a.trace_set.y == b.trace_set.y).all() and (a.trace_set.u == b.trace_set.u).all()

    # a rerun resumes: every run is found finished on the object store
    again = run_campaign(
        scenario_file, url, scheduler=cluster.scheduler_address, quiet=True, simulate=FakePlant()
    )
    assert (again.skipped, again.execution.done) == (N_RUNS, 0)


def test_campaign_status_on_s3(endpoint, cluster, scenario_file, capsys):
    from fddflight.cli import main

    url = f"s3://{BUCKET}/status"
    assert run_campaign(scenario_file, url, **_on(cluster)).all_ok
    capsys.readouterr()
    assert main(["campaign", "status", url]) == 0
    out = capsys.readouterr().out
    assert f"ok {N_RUNS}" in out and "complete: yes" in out
    assert main(["campaign", "verify", url]) == 0
    # a damaged trace is found on the object store as on a disk
    key = next(k for k in bucket_objects("status") if k.startswith("traces/"))
    body = bytearray(bucket_objects("status")[key])
    body[len(body) // 2] ^= 0xFF
    s3_client().put_object(Bucket=BUCKET, Key=f"status/{key}", Body=bytes(body))
    capsys.readouterr()
    assert main(["campaign", "verify", url]) == 1
    assert "does not match its checksum" in capsys.readouterr().out


def test_second_campaign_on_the_same_prefix_is_refused(endpoint, cluster, scenario_file):
    url = f"s3://{BUCKET}/locked"
    assert run_campaign(scenario_file, url, **_on(cluster)).all_ok
    store = Store.open(url)
    with store.locked():
        lock = json.loads(bucket_objects("locked")[".lock"])
        assert {"owner", "host", "pid", "acquired"} <= set(lock) and lock["pid"] == os.getpid()
        with pytest.raises(StoreInUse, match=r"s3://fdd-results/locked is in use .* since"):
            run_campaign(scenario_file, url, **_on(cluster))
        with pytest.raises(StoreInUse):
            with Store.open(url).locked():
                pass
    assert ".lock" not in bucket_objects("locked")  # released
    with pytest.raises(StoreError, match="--restart cannot move a prefix aside"):
        run_campaign(scenario_file, url, restart=True, **_on(cluster))
    assert ".lock" not in bucket_objects("locked")


def test_lock_of_a_dead_process_on_this_host_is_taken_over(endpoint, cluster, scenario_file):
    from fddflight.store.lock import _HOST

    url = f"s3://{BUCKET}/stale"
    assert run_campaign(scenario_file, url, **_on(cluster)).all_ok
    dead = {"owner": "fddflight campaign", "host": _HOST, "pid": 2**22 + 12345, "acquired": "x"}
    s3_client().put_object(Bucket=BUCKET, Key="stale/.lock", Body=json.dumps(dead).encode())
    again = run_campaign(scenario_file, url, **_on(cluster))
    assert again.skipped == N_RUNS
    other = {**dead, "host": "another-host"}
    s3_client().put_object(Bucket=BUCKET, Key="stale/.lock", Body=json.dumps(other).encode())
    with pytest.raises(StoreInUse, match="another-host.*delete s3://fdd-results/stale/.lock"):
        run_campaign(scenario_file, url, **_on(cluster))


# --------------------------------------------------------------------------- faults


def _run_cli(url: str, scenario_file: Path, capsys, monkeypatch) -> tuple[int, str]:
    from fddflight.cli import main

    monkeypatch.setenv("FDDFLIGHT_FAKE_PLANT", "1")
    capsys.readouterr()
    code = main(["campaign", "run", str(scenario_file), "--out", url, "--quiet"])
    return code, capsys.readouterr().err


def test_unreachable_endpoint_is_one_line_exit_2(
    tmp_path, endpoint, scenario_file, capsys, monkeypatch
):
    monkeypatch.setenv("AWS_ENDPOINT_URL", f"http://127.0.0.1:{free_port()}")
    monkeypatch.chdir(tmp_path)
    forget_clients()
    try:
        t0 = time.perf_counter()
        code, err = _run_cli(f"s3://{BUCKET}/down", scenario_file, capsys, monkeypatch)
        took = time.perf_counter() - t0
    finally:
        monkeypatch.undo()
        forget_clients()
    assert code == 2 and took < 20
    assert err.count("\n") == 1 and err.startswith(f"fddflight: error: s3://{BUCKET}/down: ")
    assert "cannot reach the object store's endpoint" in err
    assert files_below(tmp_path) == []
    assert bucket_objects("down") == {}


def test_missing_bucket_is_one_line_exit_2(tmp_path, endpoint, scenario_file, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, err = _run_cli("s3://no-such-bucket/x", scenario_file, capsys, monkeypatch)
    assert code == 2 and err.count("\n") == 1
    assert "s3://no-such-bucket/x: the bucket 'no-such-bucket' does not exist" in err
    assert files_below(tmp_path) == []
    names = [b["Name"] for b in s3_client().list_buckets()["Buckets"]]
    assert names == [BUCKET]


def test_refused_credentials_are_one_line_exit_2(
    tmp_path, endpoint, scenario_file, capsys, monkeypatch
):
    import moto.settings

    # moto checks every request's key against its (empty) IAM: the key is unknown
    monkeypatch.setattr(moto.settings, "INITIAL_NO_AUTH_ACTION_COUNT", 0)
    monkeypatch.chdir(tmp_path)
    forget_clients()
    try:
        code, err = _run_cli(f"s3://{BUCKET}/denied", scenario_file, capsys, monkeypatch)
    finally:
        monkeypatch.undo()
        forget_clients()
    assert code == 2 and err.count("\n") == 1
    assert f"s3://{BUCKET}/denied: access denied: check the credentials" in err
    assert files_below(tmp_path) == []
    assert bucket_objects("denied") == {}


# --------------------------------------------------------------------------- later stages

TUNING = {
    "parameters": {"alpha": [0.001, 1], "beta": [0, 2], "gamma": [0.001, 5]},
    "maxiter": 3,
    "popsize": 4,
    "problems": ["min_crb", "min_cdt"],
    "workers": 1,
}


def test_tune_on_s3_equals_tune_on_a_local_store(tmp_path, endpoint, cluster, capsys):
    from fddflight.cli import main
    from fddflight.pipeline import run_pipeline

    scenario = write_scenario(tmp_path, stages=["simulate", "tune"], tuning=TUNING)
    local = tmp_path / "local"
    url = f"s3://{BUCKET}/tuned"
    for out in (local, url):
        summary = run_pipeline(scenario, out, **_on(cluster))
        assert summary.exit_code() == 0, summary.stages
        assert summary.stages["tune"].startswith("done"), summary.stages
    remote = bucket_objects("tuned")
    for name in ("table1.csv", "pareto.csv"):
        assert remote[f"tuning/{name}"] == (local / "tuning" / name).read_bytes()
    for problem in TUNING["problems"]:
        a = json.loads(remote[f"tuning/{problem}.json"])
        b = json.loads((local / "tuning" / f"{problem}.json").read_text())
        assert (a["eta"], a["criteria"]) == (b["eta"], b["criteria"])
    assert "tuning/stage.json" in remote and "tuning/per_run.parquet" in remote
    # rerun: every stage up to date on the object store too
    again = run_pipeline(scenario, url, **_on(cluster))
    assert again.stages["tune"].startswith("skipped (up to date"), again.stages
    # a named tuning through the CLI, kept beside the first
    capsys.readouterr()
    assert main(["tune", url, "--name", "quick", "--problem", "min_crb", "--quiet"]) == 0
    assert "tunings/quick/min_crb.json" in bucket_objects("tuned")
    assert main(["campaign", "status", url]) == 0
    assert "quick/min_crb" in capsys.readouterr().out


# --------------------------------------------------------------------------- search stages

#: the smallest worst case and Monte Carlo that still fly new runs (a few seconds each)
WORSTCASE = {"maxiter": 1, "popsize": 2, "refine": False}
MONTECARLO = {"draws": 1, "bootstrap_resamples": 100}
SEARCH_STAGES = ["simulate", "tune", "worstcase", "montecarlo", "report"]


@pytest.fixture(scope="module")
def searched(tmp_path_factory, endpoint, cluster):
    """One campaign with every stage, on a local folder and on the object store (the
    same Dask workers fly both): ``(local folder, URL)``."""
    from fddflight.pipeline import run_pipeline

    tmp = tmp_path_factory.mktemp("searched")
    scenario = write_scenario(
        tmp,
        stages=SEARCH_STAGES,
        tuning={**TUNING, "problems": ["min_crb"]},
        worstcase=WORSTCASE,
        montecarlo=MONTECARLO,
    )
    local, url = tmp / "local", f"s3://{BUCKET}/searched"
    for out in (local, url):
        t0 = time.perf_counter()
        summary = run_pipeline(scenario, out, **_on(cluster))
        print(f"\n{out}: every stage in {time.perf_counter() - t0:.1f} s")
        assert summary.exit_code() == 0, summary.stages
        assert all(summary.stages[s].startswith("done") for s in SEARCH_STAGES[1:]), summary.stages
    return scenario, local, url


def test_worstcase_and_montecarlo_on_s3_equal_a_local_store(searched, cluster):
    """The Dask workers fly the worst-case and Monte Carlo runs into the object store;
    tables, traces and records equal those of the same campaign on a local folder."""
    from fddflight.pipeline import run_pipeline

    scenario, local, url = searched
    remote = bucket_objects("searched")
    assert same_stage_folder(remote, local, "worstcase") > 0  # new runs were flown
    assert same_stage_folder(remote, local, "montecarlo") == N_RUNS  # one draw per case
    assert json.loads(remote["worstcase/summary.json"])["simulated"] > 0
    # rerun: every stage up to date on the object store
    again = run_pipeline(scenario, url, **_on(cluster))
    for stage in SEARCH_STAGES[1:]:
        assert again.stages[stage].startswith("skipped (up to date"), again.stages


def test_object_store_lost_during_the_worstcase_stage_and_a_rerun_resumes(
    endpoint, cluster, searched, capsys, monkeypatch
):
    """The server goes away while the Dask workers fly worst-case runs: `campaign run`
    stops with one line, exit 2; with it back the rerun keeps every finished run and
    ends with the Table 2 of the uninterrupted run (``searched``'s local folder)."""
    from fddflight.cli import main
    from fddflight.pipeline import run_pipeline

    scenario, local, _ = searched
    url = f"s3://{BUCKET}/lost-wc"
    assert run_pipeline(scenario, url, only=["simulate", "tune"], **_on(cluster)).exit_code() == 0
    cmd = ["campaign", "run", str(scenario), "--out", url, "--stages", "worstcase"]
    cmd += ["--scheduler", cluster.scheduler_address, "--quiet"]
    monkeypatch.setenv("FDDFLIGHT_FAKE_PLANT", json.dumps({"delay_s": 0.3}))
    watcher = stop_when_written(SERVERS, endpoint, "lost-wc/worstcase/runs/")
    capsys.readouterr()
    try:
        assert main(cmd) == 2
        err = capsys.readouterr().err
        watcher.join()
        assert err.count("\n") == 1 and err.startswith(f"fddflight: error: {url}/"), err
        assert "cannot reach the object store's endpoint" in err
    finally:
        SERVERS[endpoint] = start_server(int(endpoint.rsplit(":", 1)[1]))  # back, same port
    left = bucket_objects("lost-wc")
    done = {k: v for k, v in left.items() if "worstcase/runs/" in k}
    assert done and {json.loads(v)["status"] for v in done.values()} == {"ok"}
    # the locks the release could not remove name this process, which lives on: delete
    # them as the message says (a new process takes them over itself, test above)
    locks = sorted(k for k in left if k.endswith(".lock"))
    assert locks == [".lock", "worstcase/.lock"], locks
    for key in locks:
        s3_client().delete_object(Bucket=BUCKET, Key=f"lost-wc/{key}")
    monkeypatch.setenv("FDDFLIGHT_FAKE_PLANT", "1")
    assert main(cmd) == 0, capsys.readouterr().err
    after = bucket_objects("lost-wc")
    assert {k: after[k] for k in done} == done  # reused, not flown again
    assert json.loads(after["worstcase/summary.json"])["reused_from_store"] >= len(done)
    for name in ("table2.csv", "table2.md", "points.parquet"):
        assert after[f"worstcase/{name}"] == (local / "worstcase" / name).read_bytes(), name


def test_report_check_plot_export_read_the_object_store(tmp_path, searched, capsys):
    """The read-only commands take the URL as a folder: figures, plots and the export
    go below it as below a folder (the report stage's too); the JUnit file where --junit
    says; all equal to the local folder's."""
    from fddflight.cli import main

    _, local, url = searched
    remote = bucket_objects("searched")
    # the campaign's report stage: the same page and byte-identical figures
    figures = {k: v for k, v in local_files(local, "report").items() if "stage.json" not in k}
    assert figures and {k: remote[k] for k in figures} == figures
    assert without_names(remote["report.html"], url) == without_names(
        (local / "report.html").read_bytes(), local
    )
    records = [json.loads(v) for k, v in sorted(remote.items()) if k.startswith("runs/")]
    run_id = next(r["run_id"] for r in records if r.get("fault_id"))
    for where in (local, url):
        capsys.readouterr()
        junit = tmp_path / f"junit-{Path(str(where)).name}.xml"
        codes = (
            main(["check", str(where), "--junit", str(junit)]),
            main(["plot", str(where), run_id]),
            main(["export", str(where), "--eta", "min_crb"]),
        )
        assert codes[1:] == (0, 0), capsys.readouterr()
        out = without_names(capsys.readouterr().out, where)
        if where == local:
            first, first_codes = out, codes
    assert (out, codes) == (first, first_codes)
    assert without_names(junit.read_text(), url) == without_names(
        (tmp_path / "junit-local.xml").read_text(), local
    )
    remote = bucket_objects("searched")
    assert remote[f"plots/{run_id}.png"] == (local / "plots" / f"{run_id}.png").read_bytes()
    exported = local_files(local, "export")
    assert len(exported) == 3 and {k: without_names(remote[k], url) for k in exported} == {
        k: without_names(v, local) for k, v in exported.items()
    }


def test_commands_on_a_lost_object_store_are_one_line_exit_2(searched, capsys, monkeypatch):
    from fddflight.cli import main

    monkeypatch.setenv("AWS_ENDPOINT_URL", f"http://127.0.0.1:{free_port()}")
    monkeypatch.setenv("FDDFLIGHT_FAKE_PLANT", "1")
    forget_clients()
    try:
        for command in ("report", "check", "worstcase", "montecarlo"):
            capsys.readouterr()
            assert main([command, searched[2]]) == 2, command
            err = capsys.readouterr().err
            assert err.count("\n") == 1, (command, err)
            assert "cannot reach the object store's endpoint" in err, (command, err)
    finally:
        monkeypatch.undo()
        forget_clients()


def test_clf_batch_runs_are_stored_and_reused_on_s3(endpoint, cluster):
    """The C_LF amplitude cache (``clf/`` under the store) on the object store."""
    from test_tune_support import make_scenario

    from fddflight.fdd.criteria import window_samples
    from fddflight.scenario.timing import onset_row
    from fddflight.store import read_trace
    from fddflight.tune.batch import CampaignRunBatch
    from fddflight.tune.clf import clf_runs

    sc = make_scenario()
    runs = clf_runs(sc, "bias", 0.5, "q1d1")
    cache = f"s3://{BUCKET}/clf-store/clf"
    with CampaignRunBatch(
        scheduler=cluster.scheduler_address, simulate=FakePlant(), t_d_s=3.0
    ) as batch:
        recs = batch(runs, cache)
        assert {r["status"] for r in recs} == {"ok"} and batch.stats.simulated == len(runs)
        # C_LF reads the window only: each run ends at its last row (early stop)
        last = onset_row(runs[0].fault.onset_s, sc.sim.dt_s) + window_samples(3.0, sc.sim.dt_s)
        assert read_trace(cache, runs[0].run_id).num_rows == last < sc.sim.n_steps
        batch(runs, cache)
        assert batch.stats.simulated == len(runs) and batch.stats.reused == len(runs)
    keys = bucket_objects("clf-store")
    assert sum(k.startswith("clf/traces/") for k in keys) == len(runs)


def test_object_store_lost_mid_campaign_stops_it_and_a_rerun_resumes(
    tmp_path, endpoint, scenario_file
):
    """The server goes away while workers write: `campaign run` (its own process, local
    workers) stops with one line naming the URL, exit 2, no run recorded as failed; with
    the server back, the rerun does the rest."""
    import subprocess
    import sys

    port = free_port()
    server = start_server(port)
    url = f"s3://{BUCKET}/lost"  # moto's buckets live in this process: the same bucket
    env = {**os.environ, "AWS_ENDPOINT_URL": f"http://127.0.0.1:{port}"}
    cmd = [sys.executable, "-m", "fddflight", "campaign", "run", str(scenario_file)]
    cmd += ["--out", url, "--jobs", "1", "--quiet"]
    slow = {**env, "FDDFLIGHT_FAKE_PLANT": json.dumps({"delay_s": 0.4})}
    try:
        proc = subprocess.Popen(cmd, env=slow, cwd=tmp_path, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 90
        while not any(k.startswith("runs/") for k in bucket_objects("lost")):
            assert time.monotonic() < deadline and proc.poll() is None
            time.sleep(0.1)
        server.stop()
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 2, err
        assert err.count("\n") == 1 and err.startswith(f"fddflight: error: {url}/"), err
        assert "cannot reach the object store's endpoint" in err
        # back up on the same port: the finished runs are there, the rest is done now
        server = start_server(port)
        done = [k for k in bucket_objects("lost") if k.startswith("runs/")]
        assert 0 < len(done) < N_RUNS
        assert {json.loads(bucket_objects("lost")[k])["status"] for k in done} == {"ok"}
        # the lock's release found no server; that campaign's pid is gone: taken over
        assert ".lock" in bucket_objects("lost")
        rerun = subprocess.run(
            cmd[:-1],
            env={**env, "FDDFLIGHT_FAKE_PLANT": "1"},
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=180,
        )
        assert rerun.returncode == 0, rerun.stderr
        assert f"{len(done)} already finished, {N_RUNS - len(done)} run now" in rerun.stdout
        assert files_below(tmp_path) == []
    finally:
        server.stop()
