"""Every verdict of a finished campaign comes from one computation (the evidence layer).

A small fake-plant campaign runs every stage (simulate, tune, worstcase, report); then,
for every eta of the folder, the criteria J_f, J_d, C_RB, C_DT and J_th are the same
numbers (exactly, float for float) in:

- the tuning documents ``tuning/<eta>.json`` and ``tuning/table1.csv`` (Table 1),
- the tuning's per-run results table ``tuning/per_run.parquet`` (and its CSV),
- the worst-case Table 2 on the grid (``worstcase/table2.csv``) and the grid rows of
  ``worstcase/per_run.parquet``,
- the report's evaluation and ``fddflight check``'s (``check_requirements``).
"""

from __future__ import annotations

import json
import math

import pandas as pd
import pytest
from _campaign_common import write_scenario

from fddflight.evidence import discover_etas, load_traces
from fddflight.evidence.encoding import json_number
from fddflight.evidence.table import criteria_from_table, read_results_table
from fddflight.execution.fake import FakePlant
from fddflight.fdd.criteria import evaluate
from fddflight.pipeline import run_pipeline
from fddflight.report.data import all_etas, evaluate_eta, load_results
from fddflight.report.requirements import check_requirements

KEYS = ("J_f", "J_d", "C_RB", "C_DT", "J_th")


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    d = tmp_path_factory.mktemp("consistency")
    path = write_scenario(
        d,
        fdd={
            "residual": {"kind": "actuator_first_order", "a_1ps": 10},
            "evaluation": {"alpha": 1, "beta": 0.5, "gamma_1ps": 0.1},
            "threshold": None,
        },
        requirements={"t_d_s": 1.0, "detection_time_s": 1.5, "eps": 0.05},
        tuning={
            "parameters": {"alpha": [0.01, 1], "beta": [0, 2], "gamma": [0.01, 5]},
            "problems": ["min_crb", "min_cdt"],
            "popsize": 4,
            "maxiter": 3,
            "workers": 1,
        },
        worstcase={"maxiter": 2, "popsize": 2, "refine": False},
        stages=["simulate", "tune", "worstcase", "report"],
    )
    out = d / "results"
    summary = run_pipeline(path, out, jobs=2, quiet=True, simulate=FakePlant())
    assert all(v.startswith("done") for v in summary.stages.values()), summary.stages
    return out


def _same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


def test_every_eta_has_the_same_criteria_everywhere(finished):
    root = finished
    results = load_results(root)
    sc = results.scenario
    etas = discover_etas(root, sc)
    assert [e.label for e in etas] == ["nominal", "min_crb", "min_cdt"]
    table1 = pd.read_csv(root / "tuning" / "table1.csv").set_index("problem")
    table2 = pd.read_csv(root / "worstcase" / "table2.csv").set_index("eta")
    per_run = read_results_table(root / "tuning" / "per_run.parquet")
    per_run_csv = pd.read_csv(root / "tuning" / "per_run.csv")
    wc_runs = read_results_table(root / "worstcase" / "per_run.parquet")
    wc_grid = wc_runs[wc_runs["source"] == "grid"]
    traces = load_traces(root, sc)
    report_etas = {c.label: c for c in all_etas(results)}
    req = sc.requirements
    for spec in etas:
        doc = json.loads((root / "tuning" / f"{spec.label}.json").read_text())
        tuning = {k: json_number(doc["criteria"][k]) for k in KEYS}
        t1 = table1.loc[spec.label]
        table1_vals = {"J_f": t1["J_f"], "J_d": t1["J_d"], "C_RB": t1["C_RB"]}
        table1_vals |= {"C_DT": t1["C_DT_s"], "J_th": t1["J_th"]}
        t2 = table2.loc[spec.label]
        table2_vals = {k: float(t2[f"{k}_grid"]) for k in ("J_f", "J_d", "C_RB", "C_DT")}
        table2_vals["J_th"] = float(t2["J_th"])
        ev = evaluate_eta(traces, report_etas[spec.label], sc)
        report_vals = {k: getattr(ev, k) for k in KEYS}
        check = check_requirements(results, report_etas[spec.label]).evaluation
        check_vals = {k: getattr(check, k) for k in KEYS}
        fdd = evaluate(traces.trace_set, spec.eta, float(req.t_d_s), float(req.eps))
        fdd_vals = {k: getattr(fdd, k) for k in KEYS}
        seen = {
            "tuning json": tuning,
            "table1.csv": {k: float(v) for k, v in table1_vals.items()},
            "tuning per_run.parquet": criteria_from_table(per_run, spec.label),
            "tuning per_run.csv": criteria_from_table(_typed_csv(per_run_csv), spec.label),
            "table2.csv (grid)": table2_vals,
            "worstcase per_run.parquet (grid)": criteria_from_table(wc_grid, spec.label),
            "report": report_vals,
            "check": check_vals,
            "fdd.criteria.evaluate": fdd_vals,
        }
        for where, vals in seen.items():
            for k in KEYS:
                assert _same(float(vals[k]), float(tuning[k])), (spec.label, where, k, vals[k])


def _typed_csv(df: pd.DataFrame) -> pd.DataFrame:
    df = df.copy()
    for c in ("is_fault", "alarm"):
        df[c] = df[c].astype(str).str.lower() == "true"
    return df


def test_per_run_rows_name_the_run_and_carry_its_share(finished):
    per_run = read_results_table(finished / "tuning" / "per_run.parquet")
    traces = load_traces(finished)
    n = traces.trace_set.n_runs
    assert len(per_run) == 3 * n
    row = per_run[per_run["is_fault"]].iloc[0]
    assert row["fault_id"] == "jam" and row["maneuver_id"] == "turn_left_30"
    assert math.isfinite(row["altitude_ft"]) and row["onset_s"] == 0.5
    free = per_run[~per_run["is_fault"]]
    assert (free["alarm"] == (free["max_theta"] >= free["J_th"])).all()
    fault = per_run[per_run["is_fault"]]
    assert (fault["alarm"] == fault["detection_time_s"].map(math.isfinite)).all()


def test_the_maps_and_check_read_the_same_per_run_rows_as_the_tables(finished):
    """Per run (not only the extremes): the rows the report's maps and ``check`` use
    equal the tuning's and the worst case's per-run tables for every eta."""
    results = load_results(finished)
    traces = load_traces(finished, results.scenario)
    tuned = read_results_table(finished / "tuning" / "per_run.parquet")
    wc = read_results_table(finished / "worstcase" / "per_run.parquet")
    wc = wc[wc["source"] == "grid"]
    cols = ["max_theta", "window_max", "detection_time_s", "alarm", "J_th"]
    for choice in all_etas(results):
        ev = evaluate_eta(traces, choice, results.scenario)
        mine = ev.table.set_index("run_id")[cols].sort_index()
        for table in (tuned, wc):
            theirs = table[table["eta"] == choice.label].set_index("run_id")[cols].sort_index()
            pd.testing.assert_frame_equal(mine, theirs, check_exact=True)


def test_campaign_status_lists_the_etas_in_the_evidence_order(finished):
    from fddflight.campaign.status import campaign_status

    status = campaign_status(finished)
    assert status.etas == ("nominal", "min_crb", "min_cdt")
    assert status.as_dict()["etas"] == ["nominal", "min_crb", "min_cdt"]
    assert "etas: nominal, min_crb, min_cdt" in status.format()
