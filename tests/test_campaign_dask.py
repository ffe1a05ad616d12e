"""The same campaign on a Dask cluster gives the same store as the local pool; a run that
raises or kills its Dask worker is recorded and the others finish. One LocalCluster
for the module (starting one costs a few seconds)."""

from __future__ import annotations

import pandas as pd
import pytest
from _campaign_common import N_RUNS, assert_same_store, write_scenario

from fddflight.campaign.runner import run_campaign
from fddflight.execution.executor import WORKER_CRASHED
from fddflight.execution.fake import FakePlant

distributed = pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory):
    return write_scenario(tmp_path_factory.mktemp("scenario"))


@pytest.fixture(scope="module")
def reference(tmp_path_factory, scenario_file):
    out = tmp_path_factory.mktemp("ref") / "store"
    assert run_campaign(scenario_file, out, jobs=1, quiet=True, simulate=FakePlant()).all_ok
    return out


def test_dask_cluster_equals_local_pool(tmp_path, cluster, scenario_file, reference):
    out = tmp_path / "s"
    summary = run_campaign(
        scenario_file, out, scheduler=cluster.scheduler_address, quiet=True, simulate=FakePlant()
    )
    assert summary.exit_code() == 0 and summary.execution.done == N_RUNS
    assert_same_store(reference, out)
    assert pd.read_parquet(out / "runs.parquet").worker.nunique() == 2
    again = run_campaign(
        scenario_file, out, scheduler=cluster.scheduler_address, quiet=True, simulate=FakePlant()
    )
    assert (again.skipped, again.execution.done) == (N_RUNS, 0)


def test_dask_failures_are_recorded(tmp_path, killable_cluster, scenario_file):
    out = tmp_path / "s"
    plant = FakePlant(raise_for=("ff-level-noisy",), crash_for=("f-jam",))
    summary = run_campaign(
        scenario_file, out, scheduler=killable_cluster.scheduler_address, quiet=True, simulate=plant
    )
    assert summary.exit_code() == 1
    df = pd.read_parquet(out / "runs.parquet").set_index("run_id")
    errors = df[df.status == "error"]
    raised = errors[errors.index.str.startswith("ff-level-noisy")]
    crashed = errors[errors.index.str.startswith("f-jam")]
    assert len(raised) == 2 and raised.reason.str.startswith("RuntimeError").all()
    assert len(crashed) == 2 and (crashed.reason == WORKER_CRASHED).all()
    assert (df.status == "ok").sum() == N_RUNS - 4


def test_scheduler_local_starts_and_stops_its_own_cluster(tmp_path, scenario_file, reference):
    out = tmp_path / "s"
    summary = run_campaign(
        scenario_file, out, jobs=2, scheduler="local", quiet=True, simulate=FakePlant()
    )
    assert summary.exit_code() == 0
    assert_same_store(reference, out)


def test_dask_worker_on_a_full_disk_stops_the_campaign(tmp_path, cluster, tmpfs):
    """A Dask worker's ENOSPC reaches the parent as the store's DiskFull: no run is
    recorded as failed, the finished ones are intact, the rest is not attempted."""
    from fddflight.store import DiskFull, Store

    scenario = write_scenario(tmp_path, sim={"duration_s": 30.0, "dt_s": 1 / 120})
    out = tmpfs("disk", "1200k") / "store"  # room for about 3 of the 10 traces
    with pytest.raises(DiskFull) as err:
        run_campaign(
            scenario, out, scheduler=cluster.scheduler_address, quiet=True, simulate=FakePlant()
        )
    assert str(err.value).startswith((f"{out / 'traces'}: ", f"{out / 'runs'}: "))
    assert "no space left on device" in str(err.value)
    ver = Store(out, {}).verify()
    assert not ver.bad and 0 < len(ver.records) < N_RUNS
    assert {r["status"] for r in ver.records.values()} == {"ok"}
