"""Every run named by what it is: the one naming function, where it is used, the
alarm columns of runs.parquet without a fixed threshold, ``sim run --eta`` and
``fddflight plot``."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from _campaign_common import write_scenario

from fddflight.cli import main
from fddflight.evidence.summary import summarize
from fddflight.execution.fake import FakePlant
from fddflight.pipeline import run_pipeline
from fddflight.scenario.naming import run_label, run_name

TUNING = {
    "parameters": {"alpha": [0.001, 1], "beta": [0, 2], "gamma": [0.01, 5]},
    "problems": ["min_cdt"],
    "popsize": 5,
    "maxiter": 5,
}


@pytest.fixture(scope="module")
def tuned(tmp_path_factory) -> tuple[Path, Path]:
    """A fake-plant campaign without a fixed threshold, tuned (min_cdt)."""
    d = tmp_path_factory.mktemp("names")
    fdd = {
        "residual": {"kind": "actuator_first_order", "a_1ps": 10},
        "evaluation": {"alpha": 1, "beta": 0.5, "gamma_1ps": 0.1},
    }
    path = write_scenario(d, tuning=TUNING, fdd=fdd, stages=["simulate", "tune"])
    summary = run_pipeline(path, d / "res", jobs=1, quiet=True, simulate=FakePlant())
    assert summary.exit_code() == 0, summary.stages
    return path, d / "res"


def test_run_name_reads_what_was_flown():
    row = {
        "run_id": "f-jam_turn_left-calm-079cbf65fb347356",
        "fault_id": "jam_turn_left",
        "maneuver_id": "turn_left_30",
        "disturbance_id": "calm",
        "altitude_ft": 20500.0,
        "cas_kt": 290.0,
        "mass_t": 42.0,
        "cg_mac": 20.0,
    }
    assert run_name(row) == "jam_turn_left, calm, 20500 ft 290 kt 42 t 20 %MAC"
    assert run_label(row) == run_name(row) + " [f-jam_turn_left-calm-079cbf65fb347356]"
    free = {**row, "fault_id": None, "run_id": "ff-x"}
    assert run_name(free).startswith("turn_left_30, calm, ")
    amp = {**row, "fault_id": "bias_turn_left", "fault_amplitude": 0.05}
    assert run_name(amp).startswith("bias_turn_left 0.05, calm")
    assert run_name({"run_id": "ff-only"}) == "ff-only"  # nothing else known: the id


def test_names_in_tables_messages_and_junit(tuned):
    _, root = tuned
    table = pd.read_parquet(root / "tuning" / "per_run.parquet")
    runs = pd.read_parquet(root / "runs.parquet").set_index("run_id")
    for r in table.head(6).to_dict("records"):
        assert r["run"] == run_name(runs.loc[r["run_id"]].to_dict())
        assert "ft" in r["run"] and "%MAC" in r["run"]
    from fddflight.report.data import load_results
    from fddflight.report.requirements import check_requirements, junit_xml

    report = check_requirements(load_results(root))
    text = report.format()
    assert " ft " in text and "%MAC [" in text  # the worst runs by name, id beside
    suite = ET.fromstring(junit_xml(report)).find("testsuite")
    cases = suite.findall("testcase")
    run_cases = [c for c in cases if c.get("classname").endswith(".runs")]
    assert len(run_cases) == len(report.evaluation.table)
    names = {c.get("name") for c in run_cases}
    assert names == set(report.evaluation.table["run"])
    assert int(suite.get("tests")) == len(cases)
    # a detection slower than required fails that run's test case, named by the run
    report.detection_limit_s = 1e-9
    failed = ET.fromstring(junit_xml(report)).find("testsuite").findall("testcase/failure/..")
    assert failed and all(c.get("name") in names or ":" in c.get("name") for c in failed)


def test_runs_parquet_alarm_columns_are_null_without_a_fixed_threshold(tuned):
    _, root = tuned
    runs = pd.read_parquet(root / "runs.parquet")
    for col in ("first_alarm_s", "detection_time_s", "detected", "false_alarm"):
        assert runs[col].isna().all(), col
    # the per-run table holds them for every eta
    table = pd.read_parquet(root / "tuning" / "per_run.parquet")
    fault = table[table["is_fault"]]
    assert np.isfinite(fault["detection_time_s"]).any()
    # with a fixed threshold the online detector's verdict is kept
    t = np.arange(100) * 0.1
    cols = {"t_s": t, "theta": np.where(t >= 5.0, 1.0, 0.0), "alarm": t >= 5.0}
    got = summarize(cols, dt_s=0.1, fault_onset_s=4.0, threshold=0.5)
    assert got["detected"] is True and got["detection_time_s"] == pytest.approx(1.0)
    none = summarize(cols, dt_s=0.1, fault_onset_s=4.0, threshold=math.inf)
    assert none["detected"] is None and none["detection_time_s"] is None


def test_plot_command_draws_a_run_by_name(tuned, tmp_path, capsys):
    _, root = tuned
    table = pd.read_parquet(root / "tuning" / "per_run.parquet")
    row = table[(table["eta"] == "min_cdt") & table["is_fault"]].iloc[0]
    out = tmp_path / "run.png"
    assert main(["plot", str(root), row["run"], "--eta", "min_cdt", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and row["run"] in printed
    assert main(["plot", str(root), "jam", "--out", str(out)]) == 2  # several match
    assert "runs match 'jam'" in capsys.readouterr().err


def test_plot_data_theta_and_alarm_are_the_evidence_layers(tuned):
    _, root = tuned
    from fddflight.report.data import all_etas, evaluate_eta, load_results
    from fddflight.report.runplot import run_plot_data, worst_rows

    res = load_results(root)
    choice = next(c for c in all_etas(res) if "min_cdt" in c.labels)
    ev = evaluate_eta(res.traces(), choice, res.scenario)
    runs = {r["run_id"]: r for r in res.runs.to_dict("records")}
    picked = worst_rows(ev.table)
    assert [role.split(":")[0] for role, _ in picked][:1] == ["J_f"]
    for _, row in picked:
        data = run_plot_data(res, runs[row["run_id"]], choice, ev.J_th)
        assert data.name.startswith(row["run"])
        n = len(data.t_s)
        # theta recomputed from the trace equals the per-run metrics of the evidence layer
        assert float(np.max(data.signals["theta"])) == pytest.approx(row["max_theta"], rel=1e-9)
        assert set(data.signals) >= {"u_deg", "x_deg", "y_deg", "r_deg", "theta", "altitude_ft"}
        assert all(len(v) == n for v in data.signals.values())
        if row["is_fault"] and math.isfinite(row["detection_time_s"]):
            assert data.first_alarm_s - data.onset_s == pytest.approx(
                row["detection_time_s"], abs=1e-9
            )


def test_sim_run_flies_a_tuned_eta(tuned, tmp_path):
    path, root = tuned
    out = tmp_path / "t.parquet"
    proc = subprocess.run(
        [sys.executable, "-m", "fddflight", "sim", "run", str(path), "--fault", "jam"]
        + ["--eta", "min_cdt", "--results", str(root), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((root / "tuning" / "min_cdt.json").read_text())
    assert "eta min_cdt from" in proc.stdout and "jam, calm, " in proc.stdout
    table = pq.read_table(out)
    meta = {k.decode(): v.decode() for k, v in table.schema.metadata.items()}
    fdd = json.loads(meta["fddflight.fdd"])
    assert fdd["evaluation"]["beta"] == pytest.approx(doc["eta"]["beta"], rel=1e-15)
    assert fdd["threshold"] == pytest.approx(doc["criteria"]["J_th"], rel=1e-15)
    theta = table.column("theta").to_numpy()
    alarm = table.column("alarm").to_numpy()
    assert np.array_equal(alarm, theta >= doc["criteria"]["J_th"])
    bad = subprocess.run(
        [sys.executable, "-m", "fddflight", "sim", "run", str(path), "--eta", "min_cdt"]
        + ["--results", str(tmp_path / "nope"), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode == 2 and "is not a results folder" in bad.stderr
