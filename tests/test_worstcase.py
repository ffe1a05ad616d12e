"""Worst-case search over the continuous envelope (paper 5.4, Table 2).

Two levels:

- a synthetic problem (a fake backend: the metrics are a known function of the point,
  with a planted worst case inside the box, not on a grid point): the search must
  find it; the same seed gives the same answer;
- a real tiny campaign (JSBSim, 2 grid points, 1 maneuver, 20 s): the values over the
  continuous envelope are no better than the grid's, the grid values equal
  ``fddflight.fdd.criteria.evaluate`` on the grid traces, a rerun resumes without a
  single new simulation and gives the same table, and the CLI works on the folder.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from fddflight.evidence import LabelledEta, nominal_eta
from fddflight.fdd import Eta
from fddflight.scenario import ENVELOPE_AXES, load_scenario
from fddflight.worstcase import (
    CRITERIA,
    DECIMALS,
    POINT_COLUMNS,
    Measured,
    Space,
    run_worstcase,
    worst_case,
)

ROOT = Path(__file__).resolve().parents[1]
TURN = ROOT / "scenarios" / "turn.yaml"

# --------------------------------------------------------------------------- synthetic

#: the planted worst case: inside the box, off every grid point and off the rounding grid
PEAK = {"altitude_ft": 16873.0, "cas_kt": 283.4, "mass_t": 55.7, "cg_mac": 23.3}
PLANTED_MANEUVER = "climb_1000ft"
PLANTED_FAULT = "jam_turn_right"
WIDTH = 0.2  # Gaussian width, fraction of each range


def _bump(scenario, point: dict[str, float]) -> float:
    env = scenario.envelope
    d2 = sum(
        ((point[a] - PEAK[a]) / (env.range(a)[1] - env.range(a)[0])) ** 2 for a in ENVELOPE_AXES
    )
    return math.exp(-d2 / (2 * WIDTH**2))


class PlantedBackend:
    """Metrics as a known function of (point, maneuver/fault): max at PEAK.

    Fault-free: max theta = 1 + 2 b (planted maneuver) or 1 + 0.5 b (others), so
    J_f(Pi) = 3 at PEAK with the planted maneuver; fault runs: window max = 5 - 3 b
    (planted fault) or 5 - b: J_d(Pi) = 2; detection time 10 / window max: C_DT = 5 s.
    The eta scales theta (the criteria ratios do not depend on it).
    """

    def __init__(self, scenario):
        self.scenario = scenario
        self.calls = 0
        self.measured = 0

    def measure(self, runs, etas, jth):
        self.calls += 1
        out = []
        for run in runs:
            self.measured += 1
            b = _bump(self.scenario, run.point.as_dict())
            metrics = {}
            for spec in etas:
                k = spec.alpha + spec.beta
                if run.fault is None:
                    top = 2.0 if run.maneuver.id == PLANTED_MANEUVER else 0.5
                    metrics[spec.label] = {"max_theta": k * (1.0 + top * b)}
                else:
                    drop = 3.0 if run.fault.id == PLANTED_FAULT else 1.0
                    w = 5.0 - drop * b
                    metrics[spec.label] = {
                        "max_theta": k * w,
                        "max_theta_pre": 0.1 * k,
                        "window_max": k * w,
                        "t_det": 10.0 / w,
                    }
            out.append(Measured("ok", "", 0.6, metrics))
        return out


@pytest.fixture(scope="module")
def turn():
    return load_scenario(TURN)


def _run_synthetic(scenario):
    backend = PlantedBackend(scenario)
    etas = [nominal_eta(scenario), LabelledEta("tuned", Eta(0.01, 0.9, 0.2))]
    result = worst_case(scenario, etas, backend)
    return result, backend


@pytest.fixture(scope="module")
def synthetic(turn):
    return _run_synthetic(turn)


def test_synthetic_finds_planted_worst_case(turn, synthetic):
    result, _ = synthetic
    nominal = result.row("nominal")
    # the grid (corners) is far from the peak: its values are much better than the truth
    assert nominal["J_f_grid"] < 1.2
    assert nominal["J_d_grid"] > 4.7
    # the search gets within 3 % of the planted extremes ...
    assert nominal["J_f_cont"] == pytest.approx(3.0, rel=0.03)
    assert nominal["J_f_cont"] <= 3.0 + 1e-12
    assert nominal["J_d_cont"] == pytest.approx(2.0, rel=0.03)
    assert nominal["C_DT_cont"] == pytest.approx(5.0, rel=0.03)
    # ... with the planted maneuver / fault, close to the planted point
    w = nominal["worst"]["J_f"]
    assert w["maneuver_id"] == PLANTED_MANEUVER
    assert w["source"] == "search"
    for crit in ("J_d", "C_DT"):
        assert nominal["worst"][crit]["fault_id"] == PLANTED_FAULT
    env = turn.envelope
    for crit in CRITERIA:
        pt = nominal["worst"][crit]
        for ax in ENVELOPE_AXES:
            lo, hi = env.range(ax)
            assert abs(pt[ax] - PEAK[ax]) <= 0.06 * (hi - lo), (crit, ax, pt[ax])
    # the other eta: theta scaled by alpha + beta, same ratio
    tuned = result.row("tuned")
    assert tuned["C_RB_cont"] == pytest.approx(nominal["C_RB_cont"], rel=0.05)
    assert tuned["C_RB_cont"] == pytest.approx(1.5, rel=0.06)


def test_synthetic_budget_and_reuse(turn, synthetic):
    result, backend = synthetic
    opts = turn.worstcase_options
    n_pop = opts.popsize * 4
    searched = [s for s in result.searches if not s.skipped]
    assert len(searched) == 6  # 2 etas x (J_f, J_d, C_DT)
    for s in searched:
        assert s.population == n_pop
        assert s.generations <= opts.maxiter
        # one simulation per DE member and generation at most, plus the refinement
        assert s.evaluations <= n_pop * (opts.maxiter + 1) + 8 * 4
        assert s.seeds_from_archive == n_pop // 2
    # every point measured once: grid + distinct search points
    n_grid = turn.run_counts()["runs"]
    assert backend.measured == len(result.archive.points)
    assert sum(p.source == "grid" for p in result.archive.points.values()) == n_grid
    # the later searches reuse the points of the first ones where they coincide
    assert backend.measured < n_grid + sum(s.evaluations for s in searched)


def test_synthetic_same_seed_same_answer(turn, synthetic):
    again, _ = _run_synthetic(turn)
    first, _ = synthetic
    for a, b in zip(first.rows, again.rows, strict=True):
        for crit in CRITERIA:
            assert a[f"{crit}_cont"] == b[f"{crit}_cont"]
            assert a["worst"][crit]["run_id"] == b["worst"][crit]["run_id"]
    assert set(first.archive.points) == set(again.archive.points)


def test_space_maps_grid_runs_to_their_ids(turn):
    from fddflight.execution.expand import iter_runs

    spaces = {k: Space(turn, k) for k in ("free", "fault")}
    for run in list(iter_runs(turn))[::37]:
        space = spaces["fault" if run.fault is not None else "free"]
        labels = {
            **run.point.as_dict(),
            "maneuver_id": run.maneuver.id,
            "disturbance_id": run.disturbance.id,
            "fault_id": None if run.fault is None else run.fault.id,
        }
        again = space.run_for(space.encode(labels))
        assert again.run_id == run.run_id
        assert again.seed == run.seed
    free = spaces["free"]
    assert free.n_vars == 6 and list(free.integrality) == [False] * 4 + [True] * 2
    assert free.upper[4] == len(turn.maneuvers) - 1


# --------------------------------------------------------------------------- real tiny campaign

TINY = """\
base: {turn}
name: tiny
envelope:
  altitude_ft: [15000, 20500]
  cas_kt: [275, 275]
  mass_t: [62, 62]
  cg_mac: [25, 25]
sim:
  duration_s: 20
maneuvers:
  - id: turn_left_30
    kind: turn
    bank_deg: 30
    direction: left
    start_s: 12
    duration_s: 5
disturbances:
  - id: calm
    sensor_noise_deg: 0.02
faults:
  - id: jam_turn_left
    kind: jam
    onset_s: 10
    maneuver: turn_left_30
tuning: null
worstcase:
  maxiter: 2
  popsize: 3
  refine: true
stages: [simulate]
"""
TUNED = {"alpha": 0.01, "beta": 0.9, "gamma": 0.2}


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    from fddflight.campaign.runner import run_campaign

    d = tmp_path_factory.mktemp("wc")
    path = d / "tiny.yaml"
    path.write_text(TINY.format(turn=TURN))
    out = d / "results"
    summary = run_campaign(path, out_dir=out, jobs=2, quiet=True)
    assert summary.exit_code() == 0, summary.format()
    (out / "tuning").mkdir()
    (out / "tuning" / "min_cdt.json").write_text(
        json.dumps({"eta": TUNED, "criteria": {"C_RB": 0.5}})
    )
    (out / "tuning" / "table1.json").write_text("{}")  # not an eta: skipped
    result = run_worstcase(out, jobs=2, quiet=True)
    return load_scenario(path), out, result


def test_real_continuous_no_better_than_grid(tiny):
    scenario, out, result = tiny
    assert [r["eta"] for r in result.rows] == ["nominal", "min_cdt"]
    assert result.stats.simulated > 0
    for row in result.rows:
        assert row["J_f_cont"] >= row["J_f_grid"]
        assert row["J_d_cont"] <= row["J_d_grid"]
        assert row["C_RB_cont"] >= row["C_RB_grid"]
        assert row["C_DT_cont"] >= row["C_DT_grid"]
        assert row["J_th"] == pytest.approx((1 + scenario.requirements.eps) * row["J_f_grid"])
    # the search covered the continuous axis (altitude): not only the 2 grid altitudes
    alts = {p.labels["altitude_ft"] for p in result.archive.points.values()}
    assert len(alts) > 10
    assert all(15000 <= a <= 20500 for a in alts)


def test_real_grid_values_match_fdd_evaluate(tiny):
    from fddflight.fdd.criteria import Eta, TraceSet, evaluate
    from fddflight.store import iter_records, read_trace

    scenario, out, result = tiny
    recs = [r for r in iter_records(out) if r["status"] == "ok"]
    ys, us, on, ids = [], [], [], []
    for rec in recs:
        t = read_trace(out, rec["run_id"])
        ys.append(t.column("y_deg").to_numpy())
        us.append(t.column("u_deg").to_numpy())
        on.append(None if rec["fault_id"] is None else int(round(10.0 / scenario.sim.dt_s)))
        ids.append(rec["run_id"])
    ts = TraceSet.from_runs(ys, us, scenario.sim.dt_s, on, run_ids=ids, k0=15.7, residual=None)
    for row in result.rows:
        eta = Eta(row["alpha"], row["beta"], row["gamma"], 10.0)
        c = evaluate(ts, eta, t_d=scenario.requirements.t_d_s, eps=scenario.requirements.eps)
        assert row["J_f_grid"] == pytest.approx(c.J_f, rel=1e-9)
        assert row["J_d_grid"] == pytest.approx(c.J_d, rel=1e-9)
        assert row["C_RB_grid"] == pytest.approx(c.C_RB, rel=1e-9)
        if math.isfinite(c.C_DT):
            assert row["C_DT_grid"] == pytest.approx(c.C_DT, abs=1e-9)
        else:
            assert row["C_DT_grid"] == math.inf


def test_real_outputs(tiny):
    scenario, out, result = tiny
    wc = out / "worstcase"
    md = (wc / "table2.md").read_text()
    assert "| nominal |" in md and "| min_cdt |" in md and "C_RB(Pi)" in md
    csv = pd.read_csv(wc / "table2.csv")
    assert list(csv["eta"]) == ["nominal", "min_cdt"]
    assert {"C_RB_grid", "C_RB_cont", "C_DT_grid", "C_DT_cont", "worst_J_f_altitude_ft"} <= set(
        csv.columns
    )
    pts = pd.read_parquet(wc / "points.parquet")
    assert tuple(pts.columns) == POINT_COLUMNS
    assert len(pts) == 2 * len(result.archive.points)  # one row per (point, eta)
    assert set(pts["source"]) == {"grid", "search"}
    assert (pts["source"] == "grid").sum() == 2 * 4
    fault = pts[pts["kind"] == "fault"]
    assert fault["window_max"].notna().all()
    free = pts[pts["kind"] == "free"]
    assert free["t_det"].isna().all() and free["max_theta"].notna().all()
    # every search point is a stored run (record + trace) of the worst-case store
    search_ids = set(pts.loc[pts["source"] == "search", "run_id"])
    assert all((wc / "runs" / f"{rid}.json").exists() for rid in search_ids)
    assert all((wc / "traces" / f"{rid}.parquet").exists() for rid in search_ids)
    eta_doc = json.loads((wc / "etas" / "min_cdt.json").read_text())
    assert eta_doc["alpha"] == TUNED["alpha"] and eta_doc["searches"]
    summary = json.loads((wc / "summary.json").read_text())
    assert summary["simulated"] == result.stats.simulated


def test_real_rerun_resumes_without_simulating(tiny):
    scenario, out, first = tiny
    before = (out / "worstcase" / "table2.csv").read_text()
    again = run_worstcase(out, jobs=2, quiet=True)
    assert again.stats.simulated == 0
    assert again.stats.reused > 0
    assert set(again.archive.points) == set(first.archive.points)
    assert (out / "worstcase" / "table2.csv").read_text() == before


def test_cli_worstcase(tiny, capsys, tmp_path):
    from fddflight.cli import main

    scenario, out, first = tiny
    assert main(["worstcase", str(out), "--eta", "nominal", "--jobs", "2"]) == 0
    captured = capsys.readouterr()
    assert "| nominal |" in captured.out
    assert main(["worstcase", str(tmp_path), "--quiet"]) == 2
    assert "not a fddflight results folder" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"eta": {"alpha": 1}}))
    assert main(["worstcase", str(out), "--eta", str(bad), "--quiet"]) == 2


def test_point_metrics_window_pre_onset_and_detection(tiny):
    """A point's window max, pre-onset max and detection time, recomputed by hand."""
    from fddflight.evidence import load_traces, residual_for
    from fddflight.store import iter_records, read_trace
    from fddflight.worstcase import point_metrics

    scenario, out, result = tiny
    rec = next(r for r in iter_records(out) if r["fault_id"])
    t = read_trace(out, rec["run_id"])
    y, u = t.column("y_deg").to_numpy(), t.column("u_deg").to_numpy()
    dt = scenario.sim.dt_s
    res, _ = residual_for(scenario.fdd, dt)
    on = int(round(10.0 / dt))
    spec = LabelledEta("x", Eta(0.5, 0.3, 0.2))
    loaded = load_traces(out, scenario, run_ids=[rec["run_id"]])
    m = point_metrics(loaded, [spec], {"x": 0.05}, t_d=5.0)[rec["run_id"]]["x"]
    from fddflight.fdd.evaluation import Narendra

    theta = Narendra(0.5, 0.3, 0.2, dt).evaluate(np.abs(res.filter(y, u)))
    assert m["window_max"] == pytest.approx(theta[on : on + 601].max(), rel=1e-9)
    assert m["max_theta_pre"] == pytest.approx(theta[:on].max(), rel=1e-9)
    hit = np.flatnonzero(theta[on:] >= 0.05)
    assert m["t_det"] == pytest.approx(hit[0] * dt if hit.size else math.inf)


# --------------------------------------------------------------------------- campaign stage


def test_campaign_stage_with_fake_plant(tmp_path, monkeypatch):
    """``campaign run`` with the worstcase stage (fake plant, LHS grid off the rounding)."""
    from _campaign_common import write_scenario

    from fddflight.execution.fake import FakePlant
    from fddflight.pipeline import run_pipeline

    path = write_scenario(
        tmp_path,
        stages=["simulate", "worstcase"],
        worstcase={"maxiter": 2, "popsize": 2, "refine": False},
    )
    out = tmp_path / "results"
    summary = run_pipeline(path, out_dir=out, jobs=2, quiet=True, simulate=FakePlant())
    assert summary.stages["worstcase"].startswith("done"), summary.stages
    pts = pd.read_parquet(out / "worstcase" / "points.parquet")
    pts = pts[pts["eta"] == "nominal"]
    grid, search = pts[pts["source"] == "grid"], pts[pts["source"] == "search"]
    assert len(grid) == 10 and len(search) > 0
    # the DE's grid seeds (LHS points, not round numbers) are the grid runs themselves:
    # no search point repeats a grid point's inputs
    keys = ["maneuver_id", "disturbance_id", "fault_id"]
    for _, g in grid.iterrows():
        same = search
        for k in keys:
            same = same[same[k].fillna("") == (g[k] or "")]
        for ax in ENVELOPE_AXES:
            same = same[(same[ax] - g[ax]).abs() <= 10.0 ** -DECIMALS[ax]]
        assert same.empty, g["run_id"]
    manifest = json.loads((out / "worstcase" / "manifest.json").read_text())
    assert manifest["last_worstcase"]["simulated"] == len(search)
