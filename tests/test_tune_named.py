"""Tunings as named results: ``fddflight tune DIR --name NAME``.

A tuning writes its own folder (``tuning/`` or ``tunings/<NAME>/``), replaced whole, so
no stale file survives a re-tune; every named tuning is discovered in one order with
stable labels, and the report, ``check`` and ``export`` show or resolve them.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from test_tune_support import synthetic_store

from fddflight.cli import main
from fddflight.evidence import discover_etas, scenario_of_results
from fddflight.tune import run_tuning
from fddflight.tune.output import publish_dir, staging_dir

FAST = {"workers": 1, "maxiter": 4, "popsize": 5}


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("named") / "syn"
    synthetic_store(root)
    run_tuning(root, problems=["min_crb", "min_cdt"], **FAST)
    run_tuning(root, problems=["min_cdt"], name="quick", seed=11, maxiter=2, workers=1, popsize=4)
    run_tuning(root, problems=["min_crb"], name="alt", seed=7, **FAST)
    return root


def test_retune_leaves_no_stale_problem_file(tmp_path):
    root = tmp_path / "syn"
    synthetic_store(root)
    run_tuning(root, problems=["min_crb", "min_cdt"], **FAST)
    assert (root / "tuning" / "min_crb.json").exists()
    run_tuning(root, problems=["min_cdt"], **FAST)
    names = sorted(p.name for p in (root / "tuning").iterdir())
    assert "min_crb.json" not in names and "min_cdt.json" in names
    assert not [p for p in root.iterdir() if p.name.startswith(".tuning")]  # no staging left
    labels = [e.label for e in discover_etas(root, scenario_of_results(root))]
    assert labels == ["nominal", "min_cdt"]


def test_named_tunings_have_their_own_folder_and_stable_labels(folder):
    assert sorted(p.name for p in (folder / "tunings").iterdir()) == ["alt", "quick"]
    etas = discover_etas(folder, scenario_of_results(folder))
    # nominal, the default tuning in problem order, then the named ones by name
    assert [e.label for e in etas] == [
        "nominal",
        "min_crb",
        "min_cdt",
        "alt/min_crb",
        "quick/min_cdt",
    ]
    assert [e.source for e in etas[3:]] == [
        "tunings/alt/min_crb.json",
        "tunings/quick/min_cdt.json",
    ]
    assert etas[4].tuning_name == "quick" and etas[4].problem == "min_cdt"
    assert etas[1].tuning_name is None
    doc = json.loads((folder / "tunings" / "quick" / "min_cdt.json").read_text())
    assert doc["tuning_name"] == "quick" and doc["label"] == "quick/min_cdt"
    # the named tuning's per-run table carries the same labels
    import pandas as pd

    runs = pd.read_parquet(folder / "tunings" / "quick" / "per_run.parquet")
    assert sorted(set(runs["eta"])) == ["nominal", "quick/min_cdt"]


def test_retuning_one_name_leaves_the_others(folder, tmp_path):
    import shutil

    root = tmp_path / "copy"
    shutil.copytree(folder, root)
    before = (root / "tunings" / "alt" / "min_crb.json").read_bytes()
    default = (root / "tuning" / "min_crb.json").read_bytes()
    run_tuning(root, problems=["min_crb"], name="quick", **FAST)
    assert sorted(p.name for p in (root / "tunings" / "quick").glob("*.json")) == [
        "min_crb.json",
        "nominal.json",
    ]
    assert (root / "tunings" / "alt" / "min_crb.json").read_bytes() == before
    assert (root / "tuning" / "min_crb.json").read_bytes() == default


def test_publish_dir_swaps_whole_folders(tmp_path):
    final = tmp_path / "t"
    tmp = staging_dir(final)
    (tmp / "a.json").write_text("1")
    publish_dir(tmp, final)
    assert [p.name for p in final.iterdir()] == ["a.json"]
    tmp = staging_dir(final)
    (tmp / "b.json").write_text("2")
    publish_dir(tmp, final)
    assert [p.name for p in final.iterdir()] == ["b.json"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t"]  # nothing left beside it


def test_failed_tuning_keeps_the_previous_folder(folder, tmp_path, monkeypatch):
    import shutil

    import fddflight.tune.run as run_mod

    root = tmp_path / "copy"
    shutil.copytree(folder, root)
    before = sorted(os.listdir(root / "tuning"))

    def boom(*_a, **_k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(run_mod, "write_table1", boom)
    with pytest.raises(OSError):
        run_tuning(root, problems=["min_cdt"], **FAST)
    assert sorted(os.listdir(root / "tuning")) == before
    assert not [p for p in root.iterdir() if p.name.startswith(".tuning")]


def test_cli_name_validation_and_export_resolves_a_named_eta(folder, tmp_path, capsys):
    assert main(["tune", str(folder), "--name", "../x", "--quiet"]) == 2
    assert "--name: tuning name '../x'" in capsys.readouterr().err
    out = tmp_path / "exp"
    code = main(["export", str(folder), "--eta", "quick/min_cdt", "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    doc = json.loads((out / "detector.json").read_text())
    tuned = json.loads((folder / "tunings" / "quick" / "min_cdt.json").read_text())
    assert doc["source"]["eta_name"] == "quick/min_cdt"
    assert doc["source"]["eta"]["beta"] == tuned["eta"]["beta"]
    assert main(["export", str(folder), "--eta", "nope/min_cdt", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "no tuning result 'nope/min_cdt'" in err and "quick/min_cdt" in err


def test_report_and_check_show_every_tuning_side_by_side(folder):
    from fddflight.report.data import all_etas, evaluate_eta, load_results
    from fddflight.report.html import build_report
    from fddflight.report.requirements import check_requirements
    from fddflight.report.tunings import COMPARISON_ROWS, comparison_table

    res = load_results(folder)
    assert [f.name for f in res.tunings] == [None, "alt", "quick"]
    assert set(res.tuning) == {"min_crb", "min_cdt", "alt/min_crb", "quick/min_cdt"}
    evals = [evaluate_eta(res.traces(), c, res.scenario) for c in all_etas(res)]
    table = comparison_table(res, evals).set_index("criterion")
    assert list(table.index) == list(COMPARISON_ROWS)
    # one column per distinct eta (equal etas share a column, named by all their labels)
    col = {lab: c for c in table.columns for lab in c.split(" = ")}
    assert {"nominal", "min_crb", "min_cdt", "alt/min_crb", "quick/min_cdt"} <= set(col)
    assert list(table.columns).index(col["quick/min_cdt"]) > list(table.columns).index(
        col["min_cdt"]
    )
    assert table.loc["tuning", col["min_cdt"]] == "default"
    assert table.loc["tuning", col["alt/min_crb"]] in ("alt", "default")
    doc = json.loads((folder / "tunings" / "quick" / "min_cdt.json").read_text())
    assert table.loc["C_RB (grid)", col["quick/min_cdt"]] == pytest.approx(
        doc["criteria"]["C_RB"], rel=1e-12
    )
    check = check_requirements(res, problem="quick/min_cdt")
    assert check.choice.label == "quick/min_cdt"
    text = check.format()
    assert "other etas of the folder" in text and "alt/min_crb: C_RB" in text
    out = build_report(folder)
    html = out.html.read_text()
    assert "Tunings side by side" in html and "tuning &#x27;quick&#x27;" in html
    assert html.count("Table 1") >= 1 and "tunings/alt/table1.csv" in html


def test_table2_lists_a_named_tuning(tmp_path, monkeypatch):
    """The worst case (fake plant) searches every discovered eta, a named tuning's too:
    Table 2 and worstcase/etas/ carry its label."""
    import pandas as pd
    from _campaign_common import write_scenario

    from fddflight.execution.fake import FakePlant
    from fddflight.pipeline import run_pipeline

    tuning = {
        "parameters": {"alpha": [0.001, 1], "beta": [0, 2], "gamma": [0.01, 5]},
        "problems": ["min_crb"],
        "popsize": 4,
        "maxiter": 3,
    }
    path = write_scenario(
        tmp_path,
        tuning=tuning,
        stages=["simulate", "tune", "worstcase"],
        worstcase={"maxiter": 1, "popsize": 2, "refine": False},
    )
    out = tmp_path / "res"
    run_pipeline(path, out, jobs=1, quiet=True, simulate=FakePlant(), only=["simulate", "tune"])
    run_tuning(out, problems=["min_cdt"], name="quick", **FAST)
    summary = run_pipeline(path, out, jobs=1, quiet=True, simulate=FakePlant())
    assert summary.stages["worstcase"].startswith("done"), summary.stages
    assert summary.stages["tune"].startswith("skipped (up to date"), summary.stages
    t2 = pd.read_csv(out / "worstcase" / "table2.csv")
    assert list(t2["eta"]) == ["nominal", "min_crb", "quick/min_cdt"]
    assert (out / "worstcase" / "etas" / "quick" / "min_cdt.json").is_file()
