"""A stage's search store is compacted in the background while the next stage runs.

Probe stages stand in for tune (C_LF runs into ``clf/``), worst case (runs into
``worstcase/``) and report: each flies its runs with the fake plant through
``run_batch``, as the real stages do. The worst-case probe checks, while it runs, that
nothing compacts its own store and that the compaction running beside it is the clf
store's.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import pytest
from _campaign_common import SCENARIO, write_scenario

import fddflight.campaign.runner as runner
import fddflight.store.compact as compact_mod
from fddflight.campaign.runner import SEARCH_STORES, STAGE_STORES, run_campaign
from fddflight.execution.batch import finished_records, run_batch
from fddflight.execution.expand import iter_runs
from fddflight.execution.fake import FakePlant
from fddflight.store import DiskFull
from fddflight.store.compact import ENABLE_ENV, KILL_ENV, BackgroundCompaction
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


def _probes(seen: dict[str, Any]) -> dict[str, Any]:
    def tune(ctx: Any) -> str:
        seen["clf_ids"] = _fly(ctx, "clf")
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

    def __init__(self, root: Any, folders: Any) -> None:
        super().__init__(root, folders)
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


def test_a_failed_background_compaction_is_reported_and_the_stages_after_it_still_run(
    tmp_path, monkeypatch
):
    def broken(root: Any, folders: Any) -> Any:
        raise OSError(5, "Input/output error", str(Path(root) / "clf" / "trace_parts"))

    monkeypatch.setattr(compact_mod, "compact_stores", broken)
    path = write_scenario(tmp_path, stages=STAGES, tuning=TUNING)
    seen: dict[str, Any] = {}
    summary = run_campaign(
        path, tmp_path / "s", jobs=1, quiet=True, simulate=FakePlant(), stages=_probes(seen)
    )
    assert summary.stages["worstcase"].startswith("done (searched")
    assert summary.stages["report"].startswith("done (reported")
    assert summary.stages["compaction"].startswith("failed (")
    assert "Input/output error" in summary.stages["compaction"]
    assert summary.exit_code() == 1
    # nothing was lost: the per-run files are still the runs' traces
    store = tmp_path / "s" / "clf"
    assert set(finished_records(store, seen["clf_ids"])) == set(seen["clf_ids"])


def test_a_full_disk_in_a_background_compaction_stops_the_campaign(tmp_path, monkeypatch):
    def full(root: Any, folders: Any) -> Any:
        raise OSError(28, "No space left on device", str(Path(root) / "clf" / "trace_parts"))

    monkeypatch.setattr(compact_mod, "compact_stores", full)
    path = write_scenario(tmp_path, stages=STAGES, tuning=TUNING)
    with pytest.raises(DiskFull):
        run_campaign(
            path, tmp_path / "s", jobs=1, quiet=True, simulate=FakePlant(), stages=_probes({})
        )


def test_wait_joins_the_thread_and_raises_what_it_raised(tmp_path, monkeypatch):
    started, release = threading.Event(), threading.Event()

    def slow(root: Any, folders: Any) -> Any:
        started.set()
        release.wait(10)
        raise ValueError(f"bad part in {tuple(folders)}")

    monkeypatch.setattr(compact_mod, "compact_stores", slow)
    job = BackgroundCompaction(tmp_path, ["clf"])
    assert started.wait(10) and job._thread.is_alive()
    release.set()
    with pytest.raises(ValueError, match=r"bad part in \('clf',\)"):
        job.wait()
    assert not job._thread.is_alive()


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
