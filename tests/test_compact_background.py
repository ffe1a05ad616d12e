"""A stage's search store is compacted in the background while the next stage runs.

Probe stages stand in for tune (C_LF runs into ``clf/``), worst case (runs into
``worstcase/``) and report: each flies its runs with the fake plant through
``run_batch``, as the real stages do. The worst-case probe checks, while it runs, that
nothing compacts its own store and that the compaction running beside it is the clf
store's.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from _campaign_common import SCENARIO, write_scenario

import fddflight.campaign.runner as runner
from fddflight.campaign.runner import SEARCH_STORES, STAGE_STORES, run_campaign
from fddflight.execution.batch import finished_records, run_batch
from fddflight.execution.context import campaign_context
from fddflight.execution.expand import iter_runs
from fddflight.execution.fake import FakePlant
from fddflight.scenario import load_scenario
from fddflight.store import DiskFull
from fddflight.store.background import BackgroundCompaction, CompactionLost
from fddflight.store.compact import ENABLE_ENV, KILL_ENV
from fddflight.store.parts import parts_dir
from fddflight.store.records import parse_record, record_files
from fddflight.store.traces import read_columns

STAGES = ["simulate", "tune", "worstcase", "report"]
TUNING = {
    "parameters": {"alpha": [0.001, 1], "beta": [0, 2], "gamma": [0.001, 5]},
    "problems": ["min_crb"],
    "maxiter": 3,
    "popsize": 4,
}


@pytest.fixture(autouse=True)
def _compaction_on(monkeypatch):
    monkeypatch.setenv(ENABLE_ENV, "1")


def _per_run(store: Path) -> list[str]:
    return sorted(p.name for p in (store / "traces").glob("*.parquet"))


def _parts(store: Path) -> list[str]:
    d = parts_dir(store)
    return sorted(p.name for p in d.glob("part-*.parquet")) if d.is_dir() else []


def _fly(ctx: Any, folder: str) -> list[str]:
    runs = list(iter_runs(ctx.scenario))
    run_batch(runs, ctx.scenario.fdd, ctx.store.root / folder, jobs=1, simulate=FakePlant())
    return [r.run_id for r in runs]


def _probes(seen: dict[str, Any], parts_at: Path | None = None) -> dict[str, Any]:
    """``parts_at``: where the clf store's parts go (a symlink to it as its parts folder)."""

    def tune(ctx: Any) -> str:
        seen["clf_ids"] = _fly(ctx, "clf")
        if parts_at is not None:
            parts_dir(ctx.store.root / "clf").symlink_to(parts_at, target_is_directory=True)
        (ctx.store.root / "tuning").mkdir(exist_ok=True)
        (ctx.store.root / "tuning" / "table1.csv").write_text("tuned\n")
        return "tuned"

    def worstcase(ctx: Any) -> str:
        ids = _fly(ctx, "worstcase")
        # its own store is not compacted under it: its per-run files are all still there
        seen["worstcase_during"] = _per_run(ctx.store.root / "worstcase")
        seen["worstcase_ids"] = ids
        (ctx.store.root / "worstcase" / "table2.csv").write_text("worst\n")
        return "searched"

    def report(ctx: Any) -> str:
        (ctx.store.root / "report.html").write_text("<html></html>")
        return "reported"

    return {"tune": tune, "worstcase": worstcase, "report": report}


class _Recording(BackgroundCompaction):
    started: list[tuple[str, ...]] = []

    def __init__(self, root: Any, folders: Any, **kw: Any) -> None:
        super().__init__(root, folders, **kw)
        type(self).started.append(self.folders)


def test_each_stage_touches_only_its_own_search_store():
    assert sorted(s for v in STAGE_STORES.values() for s in v) == sorted(SEARCH_STORES)


def test_the_clf_store_is_compacted_beside_the_worst_case_and_every_store_in_the_end(
    tmp_path, monkeypatch
):
    monkeypatch.setattr(runner, "BackgroundCompaction", _Recording)
    _Recording.started = []
    path = write_scenario(tmp_path, stages=STAGES, tuning=TUNING)
    seen: dict[str, Any] = {}
    out = tmp_path / "s"
    summary = run_campaign(
        path, out, jobs=1, quiet=True, simulate=FakePlant(), stages=_probes(seen)
    )
    assert summary.exit_code() == 0, summary.stages
    assert "compaction" not in summary.stages
    # after tune: every search store but the worst case's (the next stage's own)
    assert _Recording.started[0] == ("clf", "montecarlo")
    # after the worst case, beside the report (which reads no search store): all three
    assert _Recording.started[1:] == [SEARCH_STORES, SEARCH_STORES]
    assert seen["worstcase_during"] == sorted(f"{i}.parquet" for i in seen["worstcase_ids"])
    for folder, key in (("clf", "clf_ids"), ("worstcase", "worstcase_ids")):
        store = out / folder
        assert _per_run(store) == [] and len(_parts(store)) == 1, folder
        ids = seen[key]
        assert set(finished_records(store, ids)) == set(ids)
        cols = read_columns(store, ids, ["x_deg"])
        assert all(isinstance(c, dict) and len(c["x_deg"]) == 40 for c in cols), folder


def _campaign_with_parts_at(path: Path, out: Path, seen: dict[str, Any], parts_at: Path) -> Any:
    return run_campaign(
        path,
        out,
        jobs=1,
        quiet=True,
        simulate=FakePlant(),
        stages=_probes(seen, parts_at=parts_at),
    )


def test_a_failed_background_compaction_is_reported_and_the_stages_after_it_still_run(
    tmp_path,
):
    # the clf store's parts folder is a file: its compaction fails for real (in its process)
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("")
    path = write_scenario(tmp_path, stages=STAGES, tuning=TUNING)
    seen: dict[str, Any] = {}
    summary = _campaign_with_parts_at(path, tmp_path / "s", seen, blocker)
    assert summary.stages["worstcase"].startswith("done (searched")
    assert summary.stages["report"].startswith("done (reported")
    assert summary.stages["compaction"].startswith("failed (")
    assert (
        "not_a_folder" in summary.stages["compaction"]
        or "trace_parts" in (summary.stages["compaction"])
    ), summary.stages["compaction"]
    assert summary.exit_code() == 1
    # nothing was lost: the per-run files are still the runs' traces
    store = tmp_path / "s" / "clf"
    assert set(finished_records(store, seen["clf_ids"])) == set(seen["clf_ids"])
    assert _per_run(store)


def test_a_full_disk_in_a_background_compaction_stops_the_campaign(tmp_path, tmpfs):
    full = tmpfs("parts_disk", "8k")  # the clf store's parts land on a disk with no room
    path = write_scenario(tmp_path, stages=STAGES, tuning=TUNING)
    seen: dict[str, Any] = {}
    with pytest.raises(DiskFull):
        _campaign_with_parts_at(path, tmp_path / "s", seen, full)
    store = tmp_path / "s" / "clf"
    assert set(finished_records(store, seen["clf_ids"])) == set(seen["clf_ids"])


def test_wait_returns_the_result_of_the_compaction_process(tmp_path):
    store = tmp_path / "clf"
    runs = list(iter_runs(load_scenario(write_scenario(tmp_path))))
    run_batch(runs, None, store, jobs=1, simulate=FakePlant())
    job = BackgroundCompaction(tmp_path, ["clf", "worstcase"], context=campaign_context())
    assert job._proc.pid != os.getpid()
    result = job.wait()
    assert not job._proc.is_alive() and job._proc.exitcode == 0
    assert result.runs == len(runs) and result.parts == 1 and result.skipped == []
    assert _per_run(store) == [] and set(finished_records(store, [r.run_id for r in runs]))


def test_a_compaction_process_that_dies_is_a_lost_compaction_and_loses_nothing(tmp_path):
    store = tmp_path / "clf"
    runs = list(iter_runs(load_scenario(write_scenario(tmp_path))))
    run_batch(runs, None, store, jobs=1, simulate=FakePlant())
    job = BackgroundCompaction(tmp_path, ["clf"], context=campaign_context())
    os.kill(job._proc.pid, signal.SIGKILL)  # at once: before or during its work
    with pytest.raises(CompactionLost, match="ended without a result"):
        job.wait()
    out: dict[str, str] = {}
    runner._settled(
        BackgroundCompaction(tmp_path, ["clf"], context=campaign_context()), out
    )  # a later one finishes it
    assert "compaction" not in out, out
    assert _per_run(store) == [] and len(finished_records(store, [r.run_id for r in runs])) == len(
        runs
    )


def test_the_compaction_process_ends_when_its_campaign_dies():
    """Its watch: once the campaign's pid is gone it exits (kill -9 of a campaign leaves
    no compaction going on beside a rerun's)."""
    campaign = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    code = (
        "from fddflight.store.background import exit_with_campaign; "
        f"exit_with_campaign({campaign.pid})"
    )
    child = subprocess.Popen([sys.executable, "-c", code])
    try:
        with pytest.raises(subprocess.TimeoutExpired):
            child.wait(timeout=1.0)  # watching while the campaign lives
        campaign.kill()
        campaign.wait()
        assert child.wait(timeout=10) == 1
    finally:
        campaign.kill()
        child.kill()


def _search_scenario(directory: Path) -> Path:
    """The mini scenario with C_LF (a bias) and a small worst case: every stage that
    flies into a search store, on the fake plant."""
    bias = {
        "id": "bias",
        "kind": "bias",
        "amplitude_deg": 0.5,
        "onset_s": 0.5,
        "maneuver": "turn_left_30",
        "disturbances": ["calm"],
    }
    tuning = {**TUNING, "problems": ["min_crb", "min_clf"], "clf_fault": "bias"}
    tuning.update(clf_bracket=[0.005, 2.0], clf_rel_tol=0.1)
    return write_scenario(
        directory,
        faults=[*SCENARIO["faults"], bias],
        tuning=tuning,
        worstcase={"maxiter": 2, "popsize": 3, "refine": False},
        stages=STAGES,
    )


def _campaign(path: Path, out: Path, **env: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "fddflight", "campaign", "run", str(path), "--out", str(out)]
    full = {**os.environ, "FDDFLIGHT_FAKE_PLANT": "{}", ENABLE_ENV: "1", **env}
    return subprocess.run([*cmd, "--jobs", "2", "--quiet"], env=full, capture_output=True)


def _results(out: Path) -> dict[str, Any]:
    """What a finished campaign holds: its tables, and every search store's records."""
    got: dict[str, Any] = {
        name: (out / name).read_bytes() for name in ("tuning/table1.csv", "worstcase/table2.csv")
    }
    for folder in ("clf", "worstcase"):
        records = [parse_record(p) for p in record_files(out / folder)]
        got[folder] = {r["run_id"]: (r["status"], r["trace_checksum"]) for r in records}
    return got


# part 1 is the main store's (after the simulate stage); part 2 the clf store's, written
# in the background during the worst case; part 3 the worst case's, during the report
@pytest.mark.parametrize("kill_at", ["part:2", "part:3"])
def test_a_kill_in_a_background_compaction_loses_nothing_and_a_rerun_finishes(tmp_path, kill_at):
    path = _search_scenario(tmp_path)
    whole = _campaign(path, tmp_path / "whole")
    assert whole.returncode == 0, whole.stderr
    want = _results(tmp_path / "whole")
    assert want["clf"] and want["worstcase"]
    out = tmp_path / "killed"
    killed = _campaign(path, out, **{KILL_ENV: kill_at})
    assert killed.returncode == -9
    # killed after the stage whose store it compacted had finished: in the background
    done_before = {"part:2": "tuning", "part:3": "worstcase"}[kill_at]
    assert (out / done_before / "stage.json").exists()
    assert not (out / "report" / "stage.json").exists()
    again = _campaign(path, out)
    assert again.returncode == 0, again.stderr
    assert _results(out) == want
    for folder in ("clf", "worstcase"):
        assert _per_run(out / folder) == [], folder
        assert _parts(out / folder), folder
    assert not list(out.rglob(".*.tmp"))
