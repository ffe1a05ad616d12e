"""``campaign run --stages``: a rerun does only what is out of date and says why.

Probe stages stand in for tune / worst case / report: each writes its main output and
counts its calls, so the test sees exactly which stage ran.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from _campaign_common import N_RUNS, write_scenario

from fddflight.campaign.runner import run_campaign
from fddflight.cli import main
from fddflight.execution.fake import FakePlant
from fddflight.store import Store

TUNING = {
    "parameters": {"alpha": [0.001, 1], "beta": [0, 2], "gamma": [0.001, 5]},
    "problems": ["min_crb"],
    "maxiter": 3,
    "popsize": 4,
}
STAGES3 = ["simulate", "tune", "report"]


def _probes(calls: list[str]) -> dict[str, Any]:
    def tune(ctx: Any) -> str:
        calls.append("tune")
        out = ctx.store.root / "tuning"
        out.mkdir(exist_ok=True)
        # a tuning's content depends on the scenario's tuning settings
        (out / "table1.csv").write_text(json.dumps(ctx.scenario.tuning.model_dump(mode="json")))
        return "tuned"

    def report(ctx: Any) -> str:
        calls.append("report")
        (ctx.store.root / "report.html").write_text("<html></html>")
        return "reported"

    return {"tune": tune, "report": report}


def _run(path: Path, out: Path, calls: list[str], **kw: Any) -> Any:
    return run_campaign(
        path, out, jobs=1, quiet=True, simulate=FakePlant(), stages=_probes(calls), **kw
    )


def test_a_rerun_of_a_finished_campaign_does_nothing_and_says_so(tmp_path):
    path = write_scenario(tmp_path, stages=STAGES3, tuning=TUNING)
    calls: list[str] = []
    first = _run(path, tmp_path / "s", calls)
    assert calls == ["tune", "report"]
    assert first.stages["simulate"] == f"done ({N_RUNS} runs flown, 0 already finished)"
    assert "out of date: tuning/table1.csv missing" in first.stages["tune"]
    assert (tmp_path / "s" / "tuning" / "stage.json").exists()
    assert (tmp_path / "s" / "report" / "stage.json").exists()
    calls.clear()
    again = _run(path, tmp_path / "s", calls)
    assert calls == []
    assert again.stages["simulate"] == f"skipped (up to date: all {N_RUNS} runs already finished)"
    for stage in ("tune", "report"):
        assert again.stages[stage].startswith("skipped (up to date: its inputs are unchanged")
    assert "nothing to do: every stage is up to date" in again.format()
    assert again.exit_code() == 0


def test_a_changed_section_reruns_its_stage_and_those_after_it(tmp_path):
    path = write_scenario(tmp_path, stages=STAGES3, tuning=TUNING)
    calls: list[str] = []
    _run(path, tmp_path / "s", calls)
    calls.clear()
    # the worst-case section is not read by tune: only the report (which reads it) reruns
    write_scenario(tmp_path, stages=STAGES3, tuning=TUNING, worstcase={"maxiter": 3})
    summary = _run(path, tmp_path / "s", calls)
    assert calls == ["report"], summary.stages
    assert "out of date: the scenario changed" in summary.stages["report"]
    calls.clear()
    # a new tuning setting: tune reruns, its new output makes the report out of date
    write_scenario(
        tmp_path, stages=STAGES3, tuning={**TUNING, "maxiter": 4}, worstcase={"maxiter": 3}
    )
    summary = _run(path, tmp_path / "s", calls)
    assert calls == ["tune", "report"]
    assert "the scenario changed" in summary.stages["tune"]
    assert "its input files (tunings, worst case) changed" in summary.stages["report"]


def test_a_new_run_makes_the_later_stages_out_of_date(tmp_path):
    path = write_scenario(tmp_path, stages=STAGES3, tuning=TUNING)
    calls: list[str] = []
    _run(path, tmp_path / "s", calls)
    calls.clear()
    rid = Store.open(tmp_path / "s").expected_run_ids()[0]
    # a run lost (its record compacted: a torn per-run record wins), flown again
    (tmp_path / "s" / "runs" / f"{rid}.json").write_text('{"run_id": "')
    summary = _run(path, tmp_path / "s", calls)
    assert summary.stages["simulate"] == f"done (1 runs flown, {N_RUNS - 1} already finished)"
    assert calls == ["tune", "report"]
    assert "the store's runs changed" in summary.stages["tune"]


def test_stages_picks_and_force_reruns(tmp_path):
    path = write_scenario(tmp_path, stages=STAGES3, tuning=TUNING)
    calls: list[str] = []
    _run(path, tmp_path / "s", calls, only=["tune"])
    assert calls == ["tune"]
    assert (tmp_path / "s" / "runs").exists()  # simulate not requested: nothing flown
    summary = _run(path, tmp_path / "s", calls, only=["simulate"])
    assert calls == ["tune"] and summary.stages == {
        "simulate": f"done ({N_RUNS} runs flown, 0 already finished)"
    }
    calls.clear()
    summary = _run(path, tmp_path / "s", calls, only=["report", "tune"])
    assert calls == ["tune", "report"]  # pipeline order, tune out of date (new runs)
    calls.clear()
    summary = _run(path, tmp_path / "s", calls, only=["report"], force=True)
    assert calls == ["report"] and "forced (--force)" in summary.stages["report"]
    with pytest.raises(ValueError, match="unknown stage"):
        _run(path, tmp_path / "s", calls, only=["tuning"])


def test_cli_refuses_an_unknown_stage(tmp_path, capsys):
    path = write_scenario(tmp_path, stages=["simulate"])
    with pytest.raises(SystemExit) as exc:
        main(["campaign", "run", str(path), "--stages", "simulate,plot"])
    assert exc.value.code == 2
    assert "unknown stage(s) plot; known: simulate, tune, worstcase, montecarlo, report" in (
        capsys.readouterr().err
    )
