"""Progress in every log: tune (DE generations, C_LF bisection levels), worst case and
report write ``fddflight.progress.Progress`` lines off a terminal (interval 0 here: a
line per update), and nothing when quiet."""

from __future__ import annotations

import re

import pytest
from test_tune_support import LinearPlantBatch, make_scenario, synthetic_store

from fddflight.evidence import evaluate_eta, load_traces
from fddflight.tune import ClfSearch, run_tuning

LINE = re.compile(r"^(?P<desc>.+): (?P<done>\d+)/(?P<total>\d+) done, 0 failed, .* ETA ")


def _lines(err: str, desc: str) -> list[tuple[int, int]]:
    out = []
    for ln in err.splitlines():
        m = LINE.match(ln)
        if m and m["desc"].startswith(desc):
            out.append((int(m["done"]), int(m["total"])))
    return out


@pytest.fixture(autouse=True)
def every_update(monkeypatch):
    monkeypatch.setenv("FDDFLIGHT_PROGRESS_INTERVAL_S", "0")


def test_tune_reports_generations_and_is_silent_when_quiet(tmp_path, capsys):
    root = tmp_path / "syn"
    synthetic_store(root)
    run_tuning(root, problems=["min_crb"], workers=1, maxiter=4, popsize=5, log=lambda m: None)
    err = capsys.readouterr().err
    seen = _lines(err, "tune min_crb")
    assert seen and seen[0] == (1, 4) and all(t == 4 for _, t in seen)
    assert "tune min_crb: finished" in err
    run_tuning(root, problems=["min_crb"], workers=1, maxiter=4, popsize=5)  # log None: quiet
    assert "tune min_crb" not in capsys.readouterr().err


def test_clf_bisection_reports_levels(tmp_path, capsys):
    sc = make_scenario()
    root = tmp_path / "syn"
    synthetic_store(root, sc)
    ts = load_traces(root).trace_set
    search = ClfSearch(sc, root, LinearPlantBatch(), residual=ts.residual, k0=ts.k0, quiet=False)
    eta = (1.0, 0.5, 0.2)
    j_f = evaluate_eta(ts, eta, sc.requirements.t_d_s, sc.requirements.eps)[0].J_f
    (res,) = search.search([eta], [j_f])
    assert res.status == "converged"
    err = capsys.readouterr().err
    seen = _lines(err, "C_LF bisection")
    assert seen, err
    # one line per level, up to the deepest level the bracket and tolerance allow
    assert [d for d, _ in seen] == list(range(1, len(seen) + 1))
    assert len(seen) == res.evaluations - 2 <= seen[0][1]


def test_report_and_worst_case_report_progress(tmp_path, capsys):
    from _campaign_common import write_scenario

    from fddflight.execution.fake import FakePlant
    from fddflight.pipeline import run_pipeline
    from fddflight.report.html import build_report

    path = write_scenario(
        tmp_path,
        stages=["simulate", "worstcase"],
        worstcase={"maxiter": 2, "popsize": 2, "refine": False},
    )
    out = tmp_path / "results"
    summary = run_pipeline(path, out_dir=out, jobs=1, quiet=False, simulate=FakePlant())
    assert summary.stages["worstcase"].startswith("done"), summary.stages
    err = capsys.readouterr().err
    assert _lines(err, "worst case nominal"), err[-2000:]
    build_report(out, quiet=False)
    err = capsys.readouterr().err
    figs = _lines(err, "report mini")
    assert figs and figs[-1][0] >= 3
    build_report(out, quiet=True)
    assert "report mini" not in capsys.readouterr().err
