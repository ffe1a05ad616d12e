"""Many runs per Dask task (``fddflight.execution.dask``): batches give the same store as
one task per run and as the local pool; a worker killed mid-batch loses only the run it
was flying (the batch's recorded runs are never flown again); a run that kills its
worker every time is isolated within its batch and recorded as ``worker crashed``."""

from __future__ import annotations

import collections
import time
from pathlib import Path

import pandas as pd
import pytest
from _campaign_common import N_RUNS, assert_same_store, write_scenario

from fddflight.campaign.runner import run_campaign
from fddflight.execution import dask as dask_exec
from fddflight.execution.dask import MAX_BATCH, batch_size_for
from fddflight.execution.executor import WORKER_CRASHED, execute
from fddflight.execution.expand import iter_runs
from fddflight.execution.fake import FakePlant
from fddflight.execution.worker import FinishedRecord
from fddflight.scenario.loader import load_scenario
from fddflight.store import write_record

distributed = pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory):
    return write_scenario(tmp_path_factory.mktemp("scenario"))


@pytest.fixture(scope="module")
def reference(tmp_path_factory, scenario_file):
    out = tmp_path_factory.mktemp("ref") / "store"
    assert run_campaign(scenario_file, out, jobs=1, quiet=True, simulate=FakePlant()).all_ok
    return out


def flights(folder: Path) -> collections.Counter[str]:
    """How often each run was flown (FakePlant's ``flights_dir``)."""
    return collections.Counter(p.name.split(".")[0] for p in folder.iterdir())


def run_order(scenario_file: Path) -> list[str]:
    return [r.run_id for r in iter_runs(load_scenario(scenario_file))]


def test_batch_size_from_runs_and_threads():
    assert batch_size_for(10, 2) == 1  # 10 runs: one a task keeps 2 workers busiest
    assert batch_size_for(3_000, 2) == 94  # ceil(3000 / (16 * 2))
    assert batch_size_for(10**6, 1_000) == 63
    assert batch_size_for(10**5, 2) == MAX_BATCH
    assert batch_size_for(None, 8) == MAX_BATCH
    assert batch_size_for(10**5, 2, requested=7) == 7
    assert batch_size_for(0, 2) == 1


@pytest.mark.parametrize("size", [3, N_RUNS])
def test_batches_give_the_same_store(tmp_path, cluster, scenario_file, reference, size):
    out, log = tmp_path / "s", tmp_path / "flights"
    log.mkdir()
    plant = FakePlant(flights_dir=str(log))
    summary = run_campaign(
        scenario_file,
        out,
        scheduler=cluster.scheduler_address,
        quiet=True,
        simulate=plant,
        batch_size=size,
    )
    assert summary.exit_code() == 0 and summary.execution.done == N_RUNS
    assert_same_store(reference, out)
    assert flights(log) == dict.fromkeys(run_order(scenario_file), 1)
    if size == N_RUNS:  # one batch: one worker flew every run
        assert pd.read_parquet(out / "runs.parquet").worker.nunique() == 1


def test_worker_killed_mid_batch_loses_nothing(tmp_path, cluster, scenario_file, reference):
    """The fault run kills its worker once, half way through a batch of all 10 runs:
    the runs recorded before it are not flown again, the campaign ends as the reference."""
    order = run_order(scenario_file)
    jam = next(i for i, rid in enumerate(order) if rid.startswith("f-jam"))
    assert 0 < jam < N_RUNS - 1  # runs before and after it in the batch
    out, log = tmp_path / "s", tmp_path / "flights"
    log.mkdir()
    plant = FakePlant(
        crash_for=(order[jam],), crash_once_dir=str(tmp_path / "m"), flights_dir=str(log)
    )
    summary = run_campaign(
        scenario_file,
        out,
        scheduler=cluster.scheduler_address,
        quiet=True,
        simulate=plant,
        batch_size=N_RUNS,
    )
    assert summary.exit_code() == 0 and summary.execution.done == N_RUNS
    assert_same_store(reference, out)
    flown = flights(log)
    assert flown[order[jam]] == 2  # the flight that killed the worker, then the retry
    assert {rid: flown[rid] for rid in order if rid != order[jam]} == dict.fromkeys(
        (rid for rid in order if rid != order[jam]), 1
    )


def test_crasher_is_isolated_in_its_batch(tmp_path, killable_cluster, scenario_file, reference):
    """Both fault runs kill their worker every time: they alone are ``worker crashed``;
    every other run is flown once and equals the reference."""
    order = run_order(scenario_file)
    out, log = tmp_path / "s", tmp_path / "flights"
    log.mkdir()
    plant = FakePlant(crash_for=("f-jam",), flights_dir=str(log))
    summary = run_campaign(
        scenario_file,
        out,
        scheduler=killable_cluster.scheduler_address,
        quiet=True,
        simulate=plant,
        batch_size=5,
    )
    assert summary.exit_code() == 1 and summary.execution.done == N_RUNS
    df = pd.read_parquet(out / "runs.parquet").set_index("run_id")
    crashed = df[df.status == "error"]
    assert sorted(crashed.index) == sorted(r for r in order if r.startswith("f-jam"))
    assert (crashed.reason == WORKER_CRASHED).all()
    flown = flights(log)
    # each crasher: in its batch, the scheduler's retry of the batch (allowed-failures
    # 1; the retry skips the runs recorded), alone, the scheduler's retry of that
    assert all(flown[rid] == 4 for rid in crashed.index)
    others = [rid for rid in order if rid not in crashed.index]
    assert {rid: flown[rid] for rid in others} == dict.fromkeys(others, 1)
    ref = pd.read_parquet(reference / "runs.parquet").set_index("run_id")
    cols = ["status", "max_theta", "trace_checksum"]
    pd.testing.assert_frame_equal(df.loc[others, cols], ref.loc[others, cols])


def test_time_budget_hands_back_the_rest(tmp_path, cluster, scenario_file, reference, monkeypatch):
    """A batch past its time budget returns what it flew; the rest is resubmitted."""
    monkeypatch.setattr(dask_exec, "BATCH_TIME_S", 0.0)  # one run per attempt
    out, log = tmp_path / "s", tmp_path / "flights"
    log.mkdir()
    summary = run_campaign(
        scenario_file,
        out,
        scheduler=cluster.scheduler_address,
        quiet=True,
        simulate=FakePlant(flights_dir=str(log)),
        batch_size=N_RUNS,
    )
    assert summary.exit_code() == 0 and summary.execution.submitted == sum(
        range(1, N_RUNS + 1)
    )  # 10 runs handed over, then 9, 8, ...
    assert_same_store(reference, out)
    assert flights(log) == dict.fromkeys(run_order(scenario_file), 1)


def _square(payload: int) -> dict:
    if payload == 3:
        import os

        time.sleep(0.5)  # as FakePlant's crash: let a restarted worker finish starting
        os._exit(13)
    return {"run_id": f"r{payload}", "status": "ok", "value": payload * payload}


def test_without_recover_every_run_of_a_dead_batch_is_retried_alone(killable_cluster):
    # r3 kills four workers (its batch twice, then alone twice)
    records: list[dict] = []
    summary = execute(
        [(f"r{i}", i) for i in range(6)],
        _square,
        scheduler=killable_cluster.scheduler_address,
        quiet=True,
        batch_size=6,
        on_record=records.append,
    )
    by_id = {r["run_id"]: r for r in records}
    assert sorted(by_id) == [f"r{i}" for i in range(6)] and len(records) == 6
    assert by_id["r3"] == {"run_id": "r3", "status": "error", "reason": WORKER_CRASHED}
    assert all(by_id[f"r{i}"]["value"] == i * i for i in range(6) if i != 3)
    assert summary.counts == {"ok": 5, "error": 1}


def test_regression_a_cluster_without_workers_waited_for_ever(monkeypatch):
    # every worker gone (nannies that did not bring them back, seen in CI): the
    # execution stops with one line after NO_WORKERS_S instead of hanging
    from distributed import LocalCluster

    from fddflight.execution.executor import ExecutorError

    monkeypatch.setattr(dask_exec, "NO_WORKERS_S", 1.0)
    monkeypatch.setattr(dask_exec, "WORKER_CHECK_S", 0.2)
    with LocalCluster(n_workers=0, processes=False, dashboard_address=":0") as empty:
        t0 = time.monotonic()
        with pytest.raises(ExecutorError, match=r"no worker for 1 s with 2 run\(s\) in flight"):
            execute(
                [(f"r{i}", i) for i in range(2)],
                _square,
                scheduler=empty.scheduler_address,
                quiet=True,
                batch_size=1,
            )
        assert time.monotonic() - t0 < 30


def test_finished_record_ignores_records_from_before(tmp_path):
    recover = FinishedRecord(str(tmp_path))
    assert recover("a", None, 0.0) is None  # no record
    write_record(
        tmp_path, {"run_id": "a", "status": "error", "finished_at": "2020-01-01T00:00:00+00:00"}
    )
    assert recover("a", None, 1.7e9) is None  # a failed run of an earlier execution
    assert recover("a", None, 1.5e9)["status"] == "error"


def test_regression_a_finished_record_beside_a_torn_trace_was_kept(tmp_path):
    # a node that died before its files were written back can leave a record whose
    # trace does not match it: the run is flown again, not taken as finished
    from fddflight.execution.worker import execute_run

    scenario = load_scenario(write_scenario(tmp_path))
    run = next(iter_runs(scenario))
    since = time.time() - 1.0
    record = execute_run(run, scenario.fdd, tmp_path / "s", simulate=FakePlant())
    recover = FinishedRecord(str(tmp_path / "s"))
    assert recover(run.run_id, None, since) == record
    trace = tmp_path / "s" / record["trace_file"]
    data = bytearray(trace.read_bytes())
    data[len(data) // 2] ^= 0xFF  # the size kept, the checksum not
    trace.write_bytes(bytes(data))
    assert recover(run.run_id, None, since) is None
    trace.unlink()
    assert recover(run.run_id, None, since) is None


def test_a_finished_record_on_an_object_store_is_checked_the_same_way(tmp_path):
    from fddflight.execution.worker import execute_run
    from fddflight.store import location
    from fddflight.store._fs import read_bytes, remove, write_bytes_atomic

    scenario = load_scenario(write_scenario(tmp_path))
    run = next(iter_runs(scenario))
    url = f"memory://finished-record-{time.time_ns()}/s"
    since = time.time() - 1.0
    record = execute_run(run, scenario.fdd, url, simulate=FakePlant())
    recover = FinishedRecord(url)
    assert recover(run.run_id, None, since) == record
    trace = location(url) / record["trace_file"]
    data = bytearray(read_bytes(trace))
    data[len(data) // 2] ^= 0xFF
    write_bytes_atomic(trace, bytes(data))
    assert recover(run.run_id, None, since) is None
    remove(trace)  # no part to look in on an object store: missing, not a crash
    assert recover(run.run_id, None, since) is None


def test_full_disk_mid_batch_stops_the_campaign(tmp_path, cluster, tmpfs):
    """ENOSPC inside a batch reaches the parent as DiskFull: the runs recorded before it
    are intact, none is recorded as failed, nothing more is attempted."""
    from fddflight.store import DiskFull, Store

    scenario = write_scenario(tmp_path, sim={"duration_s": 30.0, "dt_s": 1 / 120})
    out = tmpfs("disk", "1200k") / "store"  # room for about 3 of the 10 traces
    with pytest.raises(DiskFull):
        run_campaign(
            scenario,
            out,
            scheduler=cluster.scheduler_address,
            quiet=True,
            simulate=FakePlant(),
            batch_size=5,
        )
    ver = Store(out, {}).verify()
    assert not ver.bad and 0 < len(ver.records) < N_RUNS
    assert {r["status"] for r in ver.records.values()} == {"ok"}


def test_ctrl_c_stops_between_batches(cluster):
    seen: list[str] = []

    def on_record(record: dict) -> None:
        seen.append(record["run_id"])
        if len(seen) == 3:
            raise KeyboardInterrupt

    summary = execute(
        [(f"r{i}", i) for i in range(40)],
        _square_ok,
        scheduler=cluster.scheduler_address,
        quiet=True,
        batch_size=2,
        max_in_flight=2,
        on_record=on_record,
    )
    assert summary.interrupted and summary.done == 3 and len(seen) == 3
    assert summary.submitted <= 8  # no batch submitted after the interrupt


def _square_ok(payload: int) -> dict:
    return {"run_id": f"r{payload}", "status": "ok", "value": payload * payload}


def _fail_to_load() -> None:
    raise RuntimeError("cannot load this payload")


class _Unloadable:
    """Pickles in the parent, fails to unpickle in the worker."""

    def __reduce__(self):
        return (_fail_to_load, ())


def _value(payload: object) -> dict:
    return {"run_id": f"r{payload}", "status": "ok", "value": payload}


def test_a_payload_the_worker_cannot_load_fails_alone(cluster):
    """The whole batch fails to load: it is split, and only the bad run is an error."""
    records: list[dict] = []
    tasks = [("r0", 0), ("r1", _Unloadable()), ("r2", 2)]
    summary = execute(
        tasks,
        _value,
        scheduler=cluster.scheduler_address,
        quiet=True,
        batch_size=3,
        on_record=records.append,
    )
    by_id = {r["run_id"]: r for r in records}
    assert summary.counts == {"ok": 2, "error": 1} and len(records) == 3
    assert by_id["r1"]["reason"] == "RuntimeError: cannot load this payload"
    assert (by_id["r0"]["value"], by_id["r2"]["value"]) == (0, 2)
