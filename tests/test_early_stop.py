"""Early-stopped search runs give the criteria of the full-length runs, exactly.

A search fault run (worst case, C_LF) ends at the last row its criteria read
(:mod:`fddflight.execution.stop`). Checked here with ``==`` on floats (never approx):

- the fake plant, many cases: onsets on and off the sample grid (and ``k/120`` onsets,
  whose ``k * dt`` rounds below them), two time steps, a window not a whole number of
  steps, detectors that cross before the window ends, after it, and never; the kept
  rows are exactly ``[0, max(onset + nw - 1, last crossing)]`` and equal the full run's;
- the worst-case stage (fake plant) with and without early stop: the same Table 2,
  the same per-point window max, pre-onset max and detection times;
- the C_LF bisection (fake plant) with and without: the same C_LF per eta;
- JSBSim, a few runs: the same metrics and bit-identical kept rows.
"""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from fddflight.evidence import load_traces, run_metrics
from fddflight.execution.batch import run_batch
from fddflight.execution.fake import FakePlant
from fddflight.execution.stop import STOP_REASON, RunStop, StopRule
from fddflight.fdd.criteria import Eta, window_samples
from fddflight.scenario import parse_scenario
from fddflight.scenario.timing import onset_row
from fddflight.store import read_trace, trace_metadata

ETAS = (Eta(1.0, 0.0, 0.1), Eta(0.05, 1.0, 0.05), Eta(0.2, 1.5, 0.5, 6.0))


LEVEL = {"id": "level", "kind": "level"}


def _scenario(dt, duration, t_d, onsets, maneuver=LEVEL, **extra):
    faults = [
        {"id": f"jam{i}", "kind": "jam", "onset_s": t, "maneuver": maneuver["id"]}
        for i, t in enumerate(onsets)
    ]
    data = {
        "name": "stop",
        "seed": 3,
        "aircraft": "fdd737",
        "reference": {"altitude_ft": 17750, "cas_kt": 275, "mass_t": 62, "cg_mac": 25},
        "envelope": {
            "altitude_ft": [15000, 20500],
            "cas_kt": [260, 290],
            "mass_t": [62, 62],
            "cg_mac": [25, 25],
        },
        "sampling": {"plan": "lhs", "n": 3},
        "sim": {"duration_s": duration, "dt_s": dt},
        "maneuvers": [maneuver],
        "disturbances": [{"id": "calm", "sensor_noise_deg": 0.01}, {"id": "noisy"}],
        "faults": faults,
        "fdd": {
            "residual": {"kind": "actuator_first_order", "a_1ps": 10},
            "evaluation": {"alpha": 1, "beta": 0, "gamma_1ps": 0.1},
        },
        "requirements": {"t_d_s": t_d, "detection_time_s": 2.0},
        **extra,
    }
    data["disturbances"][1]["sensor_noise_deg"] = 0.05
    return parse_scenario(data)


def _fault_runs(scenario):
    from fddflight.execution.expand import iter_runs

    return [r for r in iter_runs(scenario) if r.fault is not None]


def _metrics(root, scenario, run_ids, eta, thr):
    loaded = load_traces(root, scenario, run_ids=run_ids)
    assert not loaded.excluded, loaded.excluded
    m = run_metrics(loaded.trace_set, eta, scenario.requirements.t_d_s, threshold=thr)
    return loaded, m


CASES = [  # dt, duration, t_d, onsets: on the grid, off it, k/120 below k*dt
    (0.01, 12.0, 1.0, (2.0, 3.004, 4.5)),
    (1 / 120, 10.0, 0.73, (1.0, 2.5 + 1 / 240, 0.7, 29 / 120)),
]


@pytest.mark.parametrize("dt, duration, t_d, onsets", CASES)
def test_fake_plant_stopped_runs_equal_full_runs(tmp_path, dt, duration, t_d, onsets):
    sc = _scenario(dt, duration, t_d, onsets)
    runs = _fault_runs(sc)
    ids = [r.run_id for r in runs]
    full = tmp_path / "full"
    run_batch(runs, sc.fdd, full, jobs=1, simulate=FakePlant())
    # thresholds from the full runs: per eta one crossed inside the window, one crossed
    # only after it (between the window max and the later max), one never crossed
    loaded_full = load_traces(full, sc, run_ids=ids)
    ts = loaded_full.trace_set
    nw = window_samples(t_d, dt)
    detectors = {"early": [], "late": [], "never": []}
    for eta in ETAS:
        m = run_metrics(ts, eta, t_d, threshold=math.inf)
        wmax = float(np.min(m.window_max))
        top = float(np.max(m.max_theta))
        assert top > float(np.max(m.window_max)), "the fake jam's theta must grow after t_d"
        detectors["early"].append((eta, 0.5 * wmax))
        detectors["late"].append((eta, 0.5 * (float(np.max(m.window_max)) + top)))
        detectors["never"].append((eta, 2.0 * top))
    rules = {
        "window": StopRule.of(t_d),  # C_LF: the window only
        "early": StopRule.of(t_d, detectors["early"]),
        "late": StopRule.of(t_d, detectors["early"] + detectors["late"]),
        "never": StopRule.of(t_d, detectors["early"] + detectors["never"]),
    }
    u_full = {rid: read_trace(full, rid).column("u_deg").to_numpy() for rid in ids}
    lengths = {}
    for name, rule in rules.items():
        root = tmp_path / name
        recs = run_batch(runs, sc.fdd, root, jobs=1, simulate=FakePlant(), stop=rule)
        assert {r["status"] for r in recs} == {"ok"}
        # window and pre-onset max for any eta; detection times for the rule's detectors
        for alpha, beta, gamma, a, thr in rule.detectors or ((1.0, 0.0, 0.1, None, math.inf),):
            eta = Eta(alpha, beta, gamma, a)
            _, mf = _metrics(full, sc, ids, eta, thr)
            _, ms = _metrics(root, sc, ids, eta, thr)
            np.testing.assert_array_equal(ms.window_max, mf.window_max)
            np.testing.assert_array_equal(ms.max_theta_pre, mf.max_theta_pre)
            np.testing.assert_array_equal(ms.detection_time, mf.detection_time)
        # the exact rows kept: [0, max(onset + nw - 1, every detector's first crossing)]
        for rec, run in zip(recs, runs, strict=True):
            on = onset_row(run.fault.onset_s, dt)
            keep = on + nw - 1
            i = ts.run_ids.index(run.run_id)
            for det in rule.detectors:
                eta = Eta(det[0], det[1], det[2], det[3])
                mm = run_metrics(ts, eta, t_d, threshold=det[4])
                t = float(mm.detection_time[i])
                keep = max(keep, on + round(t / dt)) if math.isfinite(t) else ts.n_samples
            n = rec["trace_rows"]
            u = read_trace(root, run.run_id).column("u_deg").to_numpy()
            np.testing.assert_array_equal(u, u_full[run.run_id][:n])  # a prefix, bit for bit
            if keep >= ts.n_samples - 1:
                assert n == ts.n_samples and rec["stopped_at_s"] is None, name
            else:
                assert n == keep + 1, (name, run.run_id, n, keep)
                assert rec["stopped_at_s"] == keep * dt and rec["stop_reason"] == STOP_REASON
                meta = trace_metadata(root / rec["trace_file"])
                assert meta["stop"]["stopped_at_s"] == keep * dt
                assert meta["stop"]["stop_rule"] == rule.digest
            lengths.setdefault(name, []).append(n)
    assert max(lengths["window"]) < ts.n_samples  # the stop saves rows ...
    assert max(lengths["early"]) == max(lengths["window"])  # ... crossings inside: window end
    end = max(lengths["window"])
    assert any(end < n < ts.n_samples for n in lengths["late"])  # crossed after the window
    assert set(lengths["never"]) == {ts.n_samples}  # a miss needs the whole run


def test_reuse_only_under_the_same_rule(tmp_path):
    sc = _scenario(0.01, 6.0, 1.0, (2.0,))
    runs = _fault_runs(sc)
    plant = FakePlant()
    a, b = StopRule.of(1.0), StopRule.of(1.0, [(ETAS[0], 1e9)])
    from fddflight.execution.batch import BatchStats

    stats = BatchStats()
    run_batch(runs, sc.fdd, tmp_path, jobs=1, simulate=plant, stats=stats)  # full, no rule
    run_batch(runs, sc.fdd, tmp_path, jobs=1, simulate=plant, stop=a, stats=stats)
    assert stats.simulated == 2 * len(runs)  # a full run before early stops: flown again
    run_batch(runs, sc.fdd, tmp_path, jobs=1, simulate=plant, stop=a, stats=stats)
    assert stats.simulated == 2 * len(runs) and stats.reused == len(runs)
    recs = run_batch(runs, sc.fdd, tmp_path, jobs=1, simulate=plant, stop=b, stats=stats)
    assert stats.simulated == 3 * len(runs)  # another rule: another result
    assert {r["stop_rule"] for r in recs} == {b.digest}
    assert {r["stopped_at_s"] for r in recs} == {None}  # b never crosses: full length
    run_batch(runs, sc.fdd, tmp_path, jobs=1, simulate=plant, stats=stats)
    assert stats.simulated == 3 * len(runs)  # full-length records serve a full batch


def test_divergence_after_the_stop_is_not_flown(tmp_path):
    """A run that would diverge after its criteria are complete is ok, stopped (an exact
    stop never flies the rows where the health check fails)."""
    sc = _scenario(0.01, 6.0, 1.0, (1.0,))
    runs = _fault_runs(sc)
    plant = FakePlant(diverge_for=("jam0",))  # diverges half way, at 3 s
    full = run_batch(runs, sc.fdd, tmp_path / "full", jobs=1, simulate=plant)
    assert {r["status"] for r in full} == {"diverged"}
    stopped = run_batch(
        runs, sc.fdd, tmp_path / "stop", jobs=1, simulate=plant, stop=StopRule.of(1.0)
    )
    assert {r["status"] for r in stopped} == {"ok"}
    assert {r["trace_rows"] for r in stopped} == {onset_row(1.0, 0.01) + 101}
    loaded = load_traces(tmp_path / "stop", sc, run_ids=[r.run_id for r in runs])
    assert not loaded.excluded and loaded.n_fault == len(runs)  # a full-valued run


# --------------------------------------------------------------------------- worst case


def test_worstcase_same_results_with_and_without_early_stop(tmp_path):
    import shutil

    from _campaign_common import write_scenario

    from fddflight.campaign.runner import run_campaign
    from fddflight.worstcase import run_worstcase

    path = write_scenario(
        tmp_path,
        sim={"duration_s": 4.0, "dt_s": 0.05},
        fdd={
            "residual": {"kind": "actuator_first_order", "a_1ps": 10},
            "evaluation": {"alpha": 1, "beta": 0.5, "gamma_1ps": 0.1},
        },
        worstcase={"maxiter": 3, "popsize": 3, "refine": True},
        stages=["simulate"],
    )
    base = tmp_path / "results"
    summary = run_campaign(path, out_dir=base, jobs=2, quiet=True, simulate=FakePlant())
    assert summary.exit_code() == 0, summary.format()
    (base / "tuning").mkdir()
    (base / "tuning" / "min_cdt.json").write_text(
        json.dumps({"eta": {"alpha": 0.01, "beta": 0.9, "gamma": 0.2}})
    )
    out = {}
    for early in (False, True):
        root = tmp_path / f"early_{early}"
        shutil.copytree(base, root)
        res = run_worstcase(root, jobs=2, quiet=True, simulate=FakePlant(), early_stop=early)
        out[early] = (root, res)
    (rf, full), (rs, stop) = out[False], out[True]
    keys = ("J_f_cont", "J_d_cont", "C_DT_cont", "C_RB_cont", "J_th", "missed_cont")
    assert [[r[k] for k in keys] for r in stop.rows] == [[r[k] for k in keys] for r in full.rows]
    assert [r["worst"] for r in stop.rows] == [r["worst"] for r in full.rows]
    assert (rs / "worstcase" / "table2.md").read_text() == (
        rf / "worstcase" / "table2.md"
    ).read_text()
    pf = pd.read_parquet(rf / "worstcase" / "points.parquet")
    ps = pd.read_parquet(rs / "worstcase" / "points.parquet")
    cols = ["run_id", "eta", "status", "mach", "window_max", "max_theta_pre", "t_det", "detected"]
    pd.testing.assert_frame_equal(ps[cols], pf[cols], check_exact=True)
    free = pf["kind"] == "free"
    np.testing.assert_array_equal(ps["max_theta"][free], pf["max_theta"][free])
    recs = [json.loads(p.read_text()) for p in (rs / "worstcase" / "runs").glob("*.json")]
    stopped = [r for r in recs if r.get("stopped_at_s") is not None]
    assert stopped and all(r["fault_id"] for r in stopped)  # fault runs stop, free ones never
    assert all(r["trace_rows"] < 80 for r in stopped)


# --------------------------------------------------------------------------- C_LF


def test_clf_same_results_with_and_without_early_stop(tmp_path):
    from test_tune_support import make_scenario, synthetic_store

    from fddflight.tune import ClfSearch
    from fddflight.tune.batch import CampaignRunBatch

    sc = make_scenario()
    ts0 = None
    results = {}
    for early in (False, True):
        root = tmp_path / f"early_{early}"
        synthetic_store(root, sc)
        ts0 = load_traces(root).trace_set
        with CampaignRunBatch(
            jobs=1, simulate=FakePlant(), t_d_s=sc.requirements.t_d_s, early_stop=early
        ) as batch:
            search = ClfSearch(sc, root, batch, residual=ts0.residual, k0=ts0.k0)
            j_f = [0.02, 0.05, 0.1]
            res = search.search(list(ETAS), j_f)
            nodes = sorted(search._nodes)
            results[early] = (
                [r.as_dict() for r in res],
                [search.detectability(e, n) for e in ETAS for n in nodes],
                [json.loads(p.read_text()) for p in (root / "clf" / "runs").glob("*.json")],
            )
    assert results[True][0] == results[False][0]
    assert results[True][1] == results[False][1]
    rows = {r["trace_rows"] for r in results[True][2]}
    full_rows = {r["trace_rows"] for r in results[False][2]}
    assert max(rows) < min(full_rows)
    assert {r["stop_reason"] for r in results[True][2]} == {STOP_REASON}


# --------------------------------------------------------------------------- JSBSim


TURN = {"id": "turn", "kind": "turn", "bank_deg": 30, "direction": "left", "start_s": 3.5}


@pytest.mark.parametrize("onset", [3.0, 3.0 + 1 / 240])
def test_jsbsim_stopped_runs_equal_full_runs(tmp_path, onset):
    from fddflight.execution.worker import execute_run

    sc = _scenario(1 / 120, 8.0, 1.5, (onset,), maneuver=TURN)
    runs = [r for r in _fault_runs(sc) if r.disturbance.id == "calm"][:2]
    ids = [r.run_id for r in runs]
    eta = ETAS[1]
    for r in runs:
        execute_run(r, sc.fdd, tmp_path / "full", t_d_s=1.5)
    _, mf = _metrics(tmp_path / "full", sc, ids, eta, math.inf)
    thr = 0.5 * (float(np.max(mf.window_max)) + float(np.max(mf.max_theta)))
    _, mf = _metrics(tmp_path / "full", sc, ids, eta, thr)
    assert np.isfinite(mf.detection_time).any()
    for rule in (StopRule.of(1.5), StopRule.of(1.5, [(eta, thr)])):
        root = tmp_path / rule.digest
        recs = [execute_run(r, sc.fdd, root, t_d_s=1.5, stop_rule=rule) for r in runs]
        assert {r["status"] for r in recs} == {"ok"}
        assert any(r["stopped_at_s"] is not None for r in recs)
        _, ms = _metrics(root, sc, ids, eta, thr)
        np.testing.assert_array_equal(ms.window_max, mf.window_max)
        np.testing.assert_array_equal(ms.max_theta_pre, mf.max_theta_pre)
        if rule.detectors:
            np.testing.assert_array_equal(ms.detection_time, mf.detection_time)
        for r in runs:
            a = read_trace(root, r.run_id).to_pandas()
            b = read_trace(tmp_path / "full", r.run_id).to_pandas().iloc[: len(a)]
            pd.testing.assert_frame_equal(a, b, check_exact=True)


def test_a_stop_with_detectors_needs_the_fdd_config():
    run = SimpleNamespace(sim=SimpleNamespace(dt_s=0.01), fault=SimpleNamespace(onset_s=1.0))
    rule = StopRule.of(0.5, [((1.0, 0.5, 0.1), 0.3)])
    with pytest.raises(ValueError, match="needs the run's FDD config"):
        RunStop(rule, run, None)
    stop = RunStop(StopRule.of(0.5), run, None)  # the window only: no detector to build
    assert stop.keep_row(stop.first_row) == stop.first_row
