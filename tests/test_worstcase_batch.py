"""run_batch: RunSpecs into a store folder, resumable, with a persistent local pool."""

from __future__ import annotations

import pytest
from _campaign_common import SCENARIO

from fddflight.execution.batch import (
    BatchStats,
    campaign_pool,
    finished_records,
    run_batch,
)
from fddflight.execution.expand import iter_runs
from fddflight.execution.fake import FakePlant
from fddflight.scenario import parse_scenario


@pytest.fixture(scope="module")
def scenario():
    return parse_scenario(SCENARIO)


def test_run_batch_resumes_and_keeps_order(scenario, tmp_path):
    runs = list(iter_runs(scenario))
    stats = BatchStats()
    batch = [runs[3], runs[0], runs[3], runs[5]]  # a duplicate id runs once
    recs = run_batch(batch, scenario.fdd, tmp_path, jobs=2, simulate=FakePlant(), stats=stats)
    assert [r["run_id"] for r in recs] == [r.run_id for r in batch]
    assert all(r["status"] == "ok" for r in recs)
    assert stats.simulated == 3 and stats.reused == 0
    assert (tmp_path / "traces" / f"{runs[0].run_id}.parquet").exists()
    # again, plus one new run: only the new one is simulated
    recs2 = run_batch(runs[:6], scenario.fdd, tmp_path, jobs=2, simulate=FakePlant(), stats=stats)
    assert stats.simulated == 3 + 3 and stats.reused == 3
    assert recs2[0] == recs[1]
    assert set(finished_records(tmp_path, [r.run_id for r in runs])) == {r.run_id for r in runs[:6]}


def test_local_pool_survives_a_crash_and_retries_errors(scenario, tmp_path):
    runs = list(iter_runs(scenario))
    bad = runs[2].run_id
    stats = BatchStats()
    plant = FakePlant(crash_for=(bad,))
    with campaign_pool(2) as pool:
        recs = run_batch(runs[:5], scenario.fdd, tmp_path, simulate=plant, stats=stats, pool=pool)
        by_id = {r["run_id"]: r for r in recs}
        assert by_id[bad]["status"] == "error"
        assert by_id[bad]["reason"] == "worker crashed"
        assert all(r["status"] == "ok" for rid, r in by_id.items() if rid != bad)
        assert stats.crashes >= 1
        # the pool is rebuilt; an error record is retried (and now succeeds)
        recs = run_batch(
            runs[:6], scenario.fdd, tmp_path, simulate=FakePlant(), pool=pool, stats=stats
        )
        assert all(r["status"] == "ok" for r in recs)
        assert pool.started == 2
    assert stats.simulated == 5 + 2


def test_search_runs_keep_the_compact_trace_and_campaign_runs_all_columns(scenario, tmp_path):
    from fddflight.execution.worker import SEARCH_TRACE_COLUMNS, execute_run
    from fddflight.store import read_trace

    run = list(iter_runs(scenario))[0]
    run_batch([run], scenario.fdd, tmp_path / "search", jobs=1, simulate=FakePlant())
    execute_run(run, scenario.fdd, tmp_path / "grid", simulate=FakePlant())
    # the columns the store's reader gives back (t_s is derived, not stored)
    search_cols = set(read_trace(tmp_path / "search", run.run_id).column_names)
    grid_cols = set(read_trace(tmp_path / "grid", run.run_id).column_names)
    assert search_cols == {"run_id"} | (set(SEARCH_TRACE_COLUMNS) & grid_cols)
    assert {"t_s", "u_deg", "y_deg"} <= search_cols < grid_cols
