"""The worst case's first fault-free search flown ahead (``fddflight.worstcase.ahead``).

Flying it ahead, whole or stopped at any point, must leave every point, value and table
of the worst-case stage as they are without it: the stage asks for the same points and
finds the runs flown ahead in the store. The process runs at idle priority, stops when
told, and the campaign reports what it flew.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time

import pandas as pd
import pytest
from _campaign_common import write_scenario

from fddflight.campaign.runner import run_campaign, run_stages
from fddflight.execution.fake import FakePlant
from fddflight.scenario import load_scenario
from fddflight.worstcase import run_worstcase
from fddflight.worstcase.ahead import FlyAhead, fly_ahead

SEARCH = {"maxiter": 3, "popsize": 3, "refine": True}
TUNED = {"alpha": 0.01, "beta": 0.9, "gamma": 0.2}


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    """A fake-plant campaign (grid only) with one tuned eta beside the nominal."""
    d = tmp_path_factory.mktemp("ahead")
    path = write_scenario(d, stages=["simulate"], worstcase=SEARCH)
    out = d / "results"
    assert run_campaign(path, out, jobs=2, quiet=True, simulate=FakePlant()).all_ok
    (out / "tuning").mkdir()
    (out / "tuning" / "min_cdt.json").write_text(json.dumps({"eta": TUNED}))
    return path, out


def _copy(out, to):
    shutil.copytree(out, to)
    return to


def _answers(root):
    """What the worst-case stage leaves a reader: Table 2 and the points (every column:
    a point's ``found_by`` names the search that asked for it first, not who flew it)."""
    points = pd.read_parquet(root / "worstcase" / "points.parquet")
    points = points.sort_values(["run_id", "eta"]).reset_index(drop=True)
    return (root / "worstcase" / "table2.csv").read_bytes(), points


def _stage(root, path):
    return run_worstcase(
        root, scenario=load_scenario(path), jobs=2, quiet=True, simulate=FakePlant()
    )


def test_a_whole_search_flown_ahead_leaves_every_point_and_table_unchanged(campaign, tmp_path):
    path, out = campaign
    plain = _copy(out, tmp_path / "plain")
    ahead = _copy(out, tmp_path / "ahead")
    first = _stage(plain, path)
    stats = fly_ahead(ahead, load_scenario(path), jobs=2, simulate=FakePlant())
    flown = {r.stem for r in (ahead / "worstcase" / "runs").glob("*.json")}
    assert stats.simulated == len(flown) > 0
    assert all(rid.startswith("ff-") for rid in flown)  # fault-free runs only
    second = _stage(ahead, path)
    table, points = _answers(plain)
    table2, points2 = _answers(ahead)
    assert table2 == table
    pd.testing.assert_frame_equal(points2, points)
    # the stage found exactly the runs flown ahead, and flew the others
    assert second.stats.reused == stats.simulated
    assert second.stats.simulated == first.stats.simulated - stats.simulated
    nominal_jf = [s for s in first.searches if (s.label, s.criterion) == ("nominal", "J_f")]
    assert nominal_jf[0].new_points == stats.simulated


def test_a_search_stopped_midway_leaves_the_stage_unchanged(campaign, tmp_path):
    path, out = campaign
    plain = _copy(out, tmp_path / "plain")
    ahead = _copy(out, tmp_path / "ahead")
    _stage(plain, path)
    # a slow plant: the process is stopped with most of its search not flown
    fly = FlyAhead(ahead, load_scenario(path), jobs=2, simulate=FakePlant(delay_s=0.05))
    runs = ahead / "worstcase" / "runs"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(list(runs.glob("*.json"))) < 4:
        time.sleep(0.05)
    note = fly.stop("tune")
    assert not fly.running
    flown = len(list(runs.glob("*.json")))
    assert flown >= 4
    # counted: the runs whose records reached the search before the stop (a worker may
    # have stored one more just then, which the stage reuses all the same)
    counted = re.fullmatch(
        r"done during tune: (\d+) runs of the nominal eta's fault-free search on idle "
        r"CPU \(stopped at the end of tune\)",
        note,
    )
    assert counted is not None, note
    assert int(counted.group(1)) <= flown
    second = _stage(ahead, path)
    assert second.stats.reused == flown
    table, points = _answers(plain)
    table2, points2 = _answers(ahead)
    assert table2 == table
    pd.testing.assert_frame_equal(points2, points)


def test_the_campaign_flies_ahead_while_the_stage_before_runs(campaign, tmp_path):
    from fddflight.campaign.runner import CampaignSummary, StageContext
    from fddflight.store import Store
    from fddflight.worstcase.ahead import start

    path, out = campaign
    root = _copy(out, tmp_path / "c")
    scenario = load_scenario(path)
    seen = {}

    def tune(ctx):  # stands for the tuning: long enough for the search ahead to finish
        runs = root / "worstcase" / "runs"
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not seen.get("n"):
            time.sleep(0.2)
            seen["n"] = len(list(runs.glob("*.json"))) if runs.is_dir() else 0
        return "waited"

    def worstcase(ctx):
        return "ran"

    summary = CampaignSummary(scenario.name, root, "")
    ctx = StageContext(scenario, Store.open(root), summary, 2, None, True, FakePlant())
    out_lines = run_stages(
        ctx,
        ("tune", "worstcase"),
        {"tune": tune, "worstcase": worstcase},
        force=True,
        ahead={"worstcase": start},
    )
    assert seen["n"] > 0
    assert out_lines["tune"].startswith("done (waited")
    assert out_lines["worstcase ahead"].startswith("done during tune: "), out_lines
    assert list(out_lines) == ["tune", "worstcase ahead", "worstcase"]
    # a Dask scheduler's workers are not the campaign's to share: nothing flown ahead
    ctx.scheduler = "tcp://127.0.0.1:1"
    assert start(ctx) is None


@pytest.mark.skipif(not hasattr(os, "SCHED_IDLE"), reason="SCHED_IDLE is Linux's")
def test_idle_priority_is_sched_idle_and_inherited():
    code = (
        "import os, subprocess, sys\n"
        "from fddflight.execution.priority import idle_priority\n"
        "print(idle_priority(), os.sched_getscheduler(0) == os.SCHED_IDLE)\n"
        "child = subprocess.run([sys.executable, '-c', "
        "'import os; print(os.sched_getscheduler(0) == os.SCHED_IDLE)'], "
        "capture_output=True, text=True)\n"
        "print(child.stdout.strip())\n"
    )
    got = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert got.stdout.split() == ["idle", "True", "True"], got


def test_it_searches_the_eta_the_stage_searches_first_or_nothing(campaign, tmp_path, monkeypatch):
    """The stage's first eta is discover_etas' (tuning/nominal.json when there is one):
    the ahead flies only when that is the scenario's own, and searches exactly it."""
    from fddflight.campaign.runner import CampaignSummary, StageContext
    from fddflight.evidence import discover_etas
    from fddflight.store import Store
    from fddflight.worstcase import ahead as ahead_module

    path, out = campaign
    root = _copy(out, tmp_path / "c")
    scenario = load_scenario(path)
    ev = scenario.fdd.evaluation
    own = {"alpha": ev.alpha, "beta": ev.beta, "gamma": ev.gamma_1ps}
    nominal = root / "tuning" / "nominal.json"
    nominal.write_text(json.dumps({"eta": own}))  # as the tuning writes it
    searched = []

    class Seen(Exception):
        pass

    def spy(scenario, etas, backend, **kw):
        searched.extend(etas)
        raise Seen  # nothing flown

    monkeypatch.setattr(ahead_module, "worst_case", spy)
    with pytest.raises(Seen):
        fly_ahead(root, scenario, jobs=1, simulate=FakePlant())
    assert [e.key() for e in searched] == [discover_etas(root, scenario)[0].key()]

    ctx = StageContext(
        scenario, Store.open(root), CampaignSummary(scenario.name, root, ""), 1, None, True
    )
    nominal.write_text(json.dumps({"eta": TUNED}))  # another eta, left by an earlier tuning
    assert ahead_module.start(ctx) is None
