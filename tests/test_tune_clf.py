"""C_LF: bisection on a fixed dyadic amplitude tree, cached simulations, analytic answer.

Linear case: with the linear ZOH actuator and no noise, a bias ``A`` from the onset
row gives exactly ``r = A (1 - exp(-a m dt))`` at ``m`` rows after onset and ``r = 0``
before, so ``J_d(eta, A) = A * Theta1(eta)`` with ``Theta1`` the window maximum of
theta for ``A = 1``; eq. 15 gives ``C_LF = (1 + eps) J_f / Theta1``.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from test_tune_support import A_POLE, LinearPlantBatch, make_scenario, synthetic_store

from fddflight.evidence import load_traces
from fddflight.fdd.criteria import Eta, evaluate, least_detectable_fault, window_samples
from fddflight.fdd.evaluation import Narendra
from fddflight.plant.faults import onset_row
from fddflight.tune import ClfSearch, Node, run_tuning
from fddflight.tune.clf import clf_runs

ETAS = [Eta(1.0, 0.0, 0.1), Eta(0.05, 1.0, 0.05), Eta(0.2, 1.5, 0.5)]


def theta1(eta: Eta, sc) -> float:
    dt = sc.sim.dt_s
    ko = onset_row(sc.faults[1].onset_s, dt)
    nw = window_samples(sc.requirements.t_d_s, dt)
    r = np.zeros(ko + nw)
    r[ko:] = 1.0 - np.exp(-A_POLE * np.arange(nw) * dt)
    theta = Narendra(eta.alpha, eta.beta, eta.gamma, dt).evaluate(r)
    return float(theta[ko:].max())


@pytest.fixture()
def setup(tmp_path):
    sc = make_scenario()
    root = tmp_path / "syn"
    synthetic_store(root, sc)
    ts = load_traces(root).trace_set
    batch = LinearPlantBatch()
    search = ClfSearch(sc, root, batch, residual=ts.residual, k0=ts.k0)
    return sc, root, ts, batch, search


def test_node_tree():
    assert Node.mid(Node(0, 0), Node(1, 0)) == Node(1, 1)
    assert Node.mid(Node(1, 1), Node(1, 0)) == Node(3, 2)
    assert Node.of(4, 3) == Node(1, 1) and Node.of(0, 9) == Node(0, 0)
    assert Node(3, 2).amplitude(1.0, 5.0) == 4.0


def test_clf_converges_to_the_analytic_amplitude_and_reuses_the_cache(setup):
    sc, root, ts, batch, search = setup
    j_f = [evaluate(ts, e, sc.requirements.t_d_s, sc.requirements.eps).J_f for e in ETAS]
    res = search.search(ETAS, j_f)
    (lo, hi), tol = sc.tuning.clf_bracket, sc.tuning.clf_rel_tol
    runs_per_node = len(sc.points()) * 1
    for eta, jf, r in zip(ETAS, j_f, res, strict=True):
        exact = (1.0 + sc.requirements.eps) * jf / theta1(eta, sc)
        assert lo < exact < hi
        assert r.status == "converged"
        assert r.lower < exact <= r.C_LF  # the exact amplitude is inside the final bracket
        assert r.C_LF - r.lower <= tol * r.C_LF
        assert r.C_LF == pytest.approx(exact, rel=tol)
        assert r.J_d >= r.J_th
        # same answer as the fdd package's bisection on the analytic J_d(A)
        ref = least_detectable_fault(lambda a, e=eta: a * theta1(e, sc), r.J_th, lo, hi, tol)
        assert r.C_LF == pytest.approx(ref.amplitude, rel=1e-9)
    n_nodes = len(search.nodes)
    assert len(batch.simulated) == n_nodes * runs_per_node
    for amp, key, n in search.nodes:  # every amplitude is a node of the bracket's tree
        k, j = (int(v) for v in key[1:].split("d"))
        assert amp == pytest.approx(lo + (hi - lo) * k / 2**j, rel=1e-15) and n == runs_per_node
    # the same etas again: all from memory; a fresh search (another process): from disk
    again = search.search(ETAS, j_f)
    assert [a.C_LF for a in again] == [r.C_LF for r in res]
    fresh = ClfSearch(sc, root, batch, residual=ts.residual, k0=ts.k0)
    assert [a.C_LF for a in fresh.search(ETAS, j_f)] == [r.C_LF for r in res]
    assert len(batch.simulated) == n_nodes * runs_per_node
    assert sorted((root / "clf" / "traces").glob("clf-bias-calm-q*.parquet"))


def test_runs_of_one_point_share_the_seed_across_amplitudes():
    sc = make_scenario()
    a, b = clf_runs(sc, "bias", 0.1, "q1d3"), clf_runs(sc, "bias", 0.5, "q1d1")
    assert [r.seed for r in a] == [r.seed for r in b]
    assert len({r.run_id for r in a + b}) == len(a) + len(b)
    assert {r.fault.amplitude_deg for r in a} == {0.1}


def test_bracket_ends(setup):
    sc, root, ts, batch, _ = setup
    eta = ETAS[1]
    jf = evaluate(ts, eta, sc.requirements.t_d_s, sc.requirements.eps).J_f
    exact = (1.0 + sc.requirements.eps) * jf / theta1(eta, sc)
    below = ClfSearch(sc, root, batch, residual=ts.residual, bracket=(exact * 2, exact * 4))
    r = below.search([eta], [jf])[0]
    assert r.status == "below_bracket" and r.C_LF == exact * 2
    above = ClfSearch(sc, root, batch, residual=ts.residual, bracket=(exact / 4, exact / 2))
    r = above.search([eta], [jf])[0]
    assert r.status == "above_bracket" and math.isinf(r.C_LF)


def test_min_clf_problem_end_to_end(tmp_path):
    sc = make_scenario(tuning={"problems": ["min_clf", "min_crb"], "popsize": 5, "maxiter": 6})
    root = tmp_path / "syn"
    synthetic_store(root, sc)
    batch = LinearPlantBatch()
    report = run_tuning(root, run_batch=batch)
    doc = json.loads((root / "tuning" / "min_clf.json").read_text())
    assert doc["feasible"] and doc["criteria"]["C_RB"] <= 1.0
    detail = doc["criteria"]["C_LF_detail"]
    assert detail["status"] == "converged" and detail["fault"] == "bias"
    assert doc["criteria"]["C_LF"] == detail["C_LF"] > 0
    # every Table 1 row has its C_LF (the nominal one too), and min_clf is the least
    rows = {r["problem"]: r for r in report.table}
    assert all(r["C_LF"] is not None for r in rows.values())
    assert rows["min_clf"]["C_LF"] <= rows["min_crb"]["C_LF"] * (1 + 0.02) + 1e-12
    assert "C_LF(Pi_N) [amplitude_deg]" in (root / "tuning" / "table1.md").read_text()
    # cached amplitudes are reused: a second tuning simulates nothing new
    n = len(batch.simulated)
    run_tuning(root, run_batch=batch, problems=["min_clf"])
    assert len(batch.simulated) == n
    assert any(r["front"] == "C_RB-C_DT-C_LF" for r in report.pareto)


def test_campaign_run_batch_stores_like_the_campaign_and_resumes(tmp_path):
    from fddflight.execution.fake import FakePlant
    from fddflight.store import read_trace
    from fddflight.tune.batch import CampaignRunBatch

    sc = make_scenario()
    runs = clf_runs(sc, "bias", 0.5, "q1d1")
    with CampaignRunBatch(jobs=1, simulate=FakePlant(), t_d_s=3.0) as batch:
        recs = batch(runs, tmp_path / "clf")
        assert [r["run_id"] for r in recs] == [r.run_id for r in runs]
        assert {r["status"] for r in recs} == {"ok"}
        # C_LF reads the window only: each run ends at its last row (early stop)
        last = onset_row(runs[0].fault.onset_s, sc.sim.dt_s) + window_samples(3.0, sc.sim.dt_s)
        assert read_trace(tmp_path / "clf", runs[0].run_id).num_rows == last < sc.sim.n_steps
        assert recs[0]["stopped_at_s"] == (last - 1) * sc.sim.dt_s
        assert batch.stats.simulated == len(runs)
        batch(runs, tmp_path / "clf")
        assert batch.stats.simulated == len(runs) and batch.stats.reused == len(runs)


def test_cli_clf_bracket_checked_and_used(tmp_path, capsys, monkeypatch):
    from fddflight.cli import main

    monkeypatch.setenv("FDDFLIGHT_FAKE_PLANT", "1")  # the campaign's fake plant, no JSBSim
    root = tmp_path / "syn"
    synthetic_store(root)
    args = ["tune", str(root), "--problem", "min_crb", "--maxiter", "3", "--popsize", "4"]
    assert main([*args, "--clf", "--clf-bracket", "0.1", "99"]) == 2
    assert "no valid amplitude" in capsys.readouterr().err
    assert main([*args, "--clf", "--clf-bracket", "0.01", "4", "--quiet", "--jobs", "1"]) == 0
    doc = json.loads((root / "tuning" / "min_crb.json").read_text())
    assert doc["criteria"]["C_LF_detail"]["bracket"] == [0.01, 4.0]
    # its C_LF runs, compacted when the command was done (records and traces in parts)
    from fddflight.store.records import record_files

    assert [p for p in record_files(root / "clf") if p.stem.startswith("clf-bias-calm-")]
    assert not list((root / "clf" / "traces").glob("*.parquet"))


def test_theta_state_shared_across_amplitudes_gives_the_bits_of_one_pass(setup):
    """detectability filters theta from the onset on, from the state the rows before it
    (the same at every amplitude) left: bit-identical to one pass over each node."""
    from scipy import signal

    sc, root, ts, batch, search = setup
    j_f = [evaluate(ts, e, sc.requirements.t_d_s, sc.requirements.eps).J_f for e in ETAS]
    search.search(ETAS, j_f)  # loads the nodes of three bisections
    nodes = list(search._nodes)
    assert len(nodes) > 5
    rng = np.random.default_rng(7)
    etas = ETAS + [Eta(*rng.uniform([1e-3, 0.0, 1e-3], [1.0, 2.0, 2.0])) for _ in range(12)]
    search._theta_states.clear()
    for eta in etas:
        for node in nodes:
            tr = search._nodes[node]
            abs_r = np.abs(search._residual(eta).filter(tr.y, tr.u))
            b, a = Narendra(eta.alpha, eta.beta, eta.gamma, sc.sim.dt_s).theta_coefficients()
            one_pass = signal.lfilter(b, a, abs_r, axis=-1)
            want = float(one_pass.ravel()[tr.window_flat].max(axis=1).min())
            assert search.detectability(eta, node) == want, (eta, node)
    runs = len(search._nodes[nodes[0]].run_ids)
    # one state per eta and run content, not per node: the prefix really is shared (and
    # so is their stack, under the tuple of the runs' keys: fewer stacks than nodes)
    assert len(search._theta_states) == len(etas)
    for states in search._theta_states.values():
        assert 0 < sum(isinstance(key, bytes) for key in states) <= runs
        assert 1 <= sum(isinstance(key, tuple) for key in states) < len(nodes)
    # every run's window is the same columns here: read as a slice, and the gather
    # (runs of other onsets or lengths) gives the same numbers
    assert all(search._nodes[n].window_cols is not None for n in nodes)
    for node in nodes[:3]:
        sliced = [search.detectability(eta, node) for eta in etas]
        search._nodes[node] = dataclasses.replace(search._nodes[node], window_cols=None)
        assert [search.detectability(eta, node) for eta in etas] == sliced
    assert all(search._nodes[n].prefix == search._nodes[nodes[0]].prefix > 0 for n in nodes)


def test_window_slice_only_where_every_window_is_the_same_columns():
    from fddflight.tune.clf import window_slice

    same = np.array([[1200, 1201, 1202]] * 4)
    assert window_slice(same, 1200) == (0, 3)
    assert window_slice(same, 1000) == (200, 203)
    other_onset = np.array([[1200, 1201, 1202], [1201, 1202, 1203]])
    assert window_slice(other_onset, 1200) is None
    clipped = np.array([[1200, 1201, 1201], [1200, 1201, 1201]])  # runs ended in the window
    assert window_slice(clipped, 1200) is None
    one_column = np.array([[7], [7]])
    assert window_slice(one_column, 7) == (0, 1)
