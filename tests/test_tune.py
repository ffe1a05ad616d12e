"""Tuning: exact fast criteria, the problems, the optimiser, determinism, outputs.

Synthetic traces (``test_tune_support``): a linear actuator the residual inverts
exactly, with a noise floor, rate-limit spikes, jams and biases, so that the
C_RB-minimising ``(beta/alpha, gamma)`` is interior and found here by brute force.
"""

from __future__ import annotations

import csv
import json
import math
from types import SimpleNamespace

import numpy as np
import pytest
from test_tune_support import make_scenario, synthetic_store, synthetic_trace_set

from fddflight.cli import main
from fddflight.evidence import load_traces
from fddflight.fdd.criteria import Eta, TraceSet, evaluate
from fddflight.fdd.residual import LinearResidual
from fddflight.tune import (
    PROBLEMS,
    Archive,
    EvalPool,
    GridEvaluator,
    ParameterSpace,
    energy,
    non_dominated,
    run_tuning,
    solve,
)
from fddflight.tune.output import PARETO_COLUMNS, TABLE_COLUMNS
from fddflight.tune.stage import run_stage

T_D, EPS = 3.0, 0.05
SPACE = ParameterSpace.from_ranges(
    {"alpha": (0.001, 1.0), "beta": (0.0, 2.0), "gamma": (0.001, 1.0)}
)


@pytest.fixture(scope="module")
def ts() -> TraceSet:
    return synthetic_trace_set()


@pytest.fixture(scope="module")
def grid(ts) -> GridEvaluator:
    return GridEvaluator(ts, T_D, EPS, gamma_range=SPACE.gamma_range())


@pytest.fixture(scope="module")
def brute(ts):
    """C_RB and C_DT on a log grid of (beta/alpha, gamma) with alpha = 1."""
    ratios = np.geomspace(0.05, 2000.0, 49)
    gammas = np.geomspace(0.001, 1.0, 31)
    crb = np.empty((ratios.size, gammas.size))
    cdt = np.empty_like(crb)
    for i, r in enumerate(ratios):
        for j, g in enumerate(gammas):
            c = evaluate(ts, (1.0, r, g), T_D, EPS)
            crb[i, j], cdt[i, j] = c.C_RB, c.C_DT
    return ratios, gammas, crb, cdt


@pytest.fixture(scope="module")
def solutions(grid):
    with EvalPool(grid, 1) as pool:
        out = {
            p: solve(p, SPACE, pool, seed=3, popsize=10, maxiter=60) for p in ("min_crb", "min_cdt")
        }
    return out


# --------------------------------------------------------------------------- fast criteria


def test_fast_criteria_equal_evaluate_bit_for_bit(ts, grid):
    rng = np.random.default_rng(5)
    etas = [
        Eta(1.0, 0.0, 0.1),
        Eta(0.3, 0.0, 0.0 + 0.5),
        Eta(0.001, 2.0, 0.001),
        Eta(1.0, 2.0, 1.0),
    ]
    etas += [
        Eta(10 ** rng.uniform(-3, 0), rng.uniform(0, 2), 10 ** rng.uniform(-3, 0))
        for _ in range(40)
    ]
    for eta in etas:
        m = grid.evaluate(eta)
        c = evaluate(ts, eta, T_D, EPS)
        got = (m.J_f, m.J_d, m.C_RB, m.C_DT, m.J_th, m.missed, m.worst_free, m.worst_fault)
        want = (c.J_f, c.J_d, c.C_RB, c.C_DT, c.J_th, c.missed, c.worst_free, c.worst_fault)
        assert got == want, eta
        if math.isfinite(c.C_DT):
            assert m.slowest_fault == c.slowest_fault


def test_fast_criteria_with_short_runs_several_onsets_and_out_of_grid_gamma():
    base = synthetic_trace_set()
    rng = np.random.default_rng(1)
    y = [base.y[i, : base.lengths[i]] for i in range(base.n_runs)]
    u = [base.u[i, : base.lengths[i]] for i in range(base.n_runs)]
    y[0], u[0] = y[0][:900], u[0][:900]  # a shorter fault-free run
    y[-1], u[-1] = y[-1][:560], u[-1][:560]  # a fault run cut 1.2 s after its onset
    onset = [None if o < 0 else int(o) + int(rng.integers(-50, 50)) for o in base.onset]
    res = LinearResidual.actuator_first_order(10.0, 15.7, base.dt)
    ts = TraceSet.from_runs(y, u, base.dt, onset, k0=15.7, residual=res)
    grid = GridEvaluator(ts, T_D, EPS, gamma_range=(0.01, 0.5))
    for eta in [Eta(0.01, 1.0, 0.02), Eta(0.5, 0.3, 0.3), Eta(0.1, 1.0, 0.001), Eta(0.1, 1.0, 2.0)]:
        m, c = grid.evaluate(eta), evaluate(ts, eta, T_D, EPS)
        assert (m.J_f, m.J_d, m.C_DT, m.missed) == (c.J_f, c.J_d, c.C_DT, c.missed)


def test_bounds_prune_most_fault_free_runs():
    ts = synthetic_trace_set()
    grid = GridEvaluator(ts, T_D, EPS, gamma_range=(0.001, 1.0))
    _, _, filtered = grid.false_alarm_bound(0.01, 1.0, 0.05)
    assert filtered < ts.n_free  # some runs never filtered: their bound is below J_f


# --------------------------------------------------------------------------- problems


def test_energy_is_feasibility_first_and_finite():
    crb = np.array([0.2, 0.9, 1.0, 1.01, 5.0, np.inf])
    cdt = np.array([40.0, 3.0, np.inf, 0.1, 0.0, 0.0])
    missed = np.array([0, 0, 2, 0, 0, 0])
    e = energy("min_cdt", crb, c_dt=cdt, missed=missed, n_fault=4, horizon=50.0)
    assert np.all(np.isfinite(e))
    feas = crb <= 1.0
    assert e[feas].max() < e[~feas].min()  # any feasible point beats any infeasible one
    assert e[2] == pytest.approx(50.0 * 1.5)  # a miss ranks below every detection time
    assert list(np.argsort(e[~feas])) == [0, 1, 2]  # infeasible ones rank by C_RB
    e = energy("min_crb", crb)
    assert np.all(np.isfinite(e)) and list(np.argsort(e)) == list(range(6))
    e = energy(
        "weighted",
        crb,
        c_dt=cdt,
        missed=missed,
        c_lf=[0.1, 0.2, np.nan, 1, 1, 1],
        n_fault=4,
        horizon=50.0,
        bracket_hi=2.0,
        weights=(1.0, 10.0),
    )
    assert e[1] == pytest.approx(3.0 + 10 * 0.2) and e[2] == pytest.approx(75.0 + 10 * 4.0)


def test_non_dominated_matches_brute_force():
    rng = np.random.default_rng(2)
    for k in (2, 3):
        p = rng.integers(0, 12, size=(300, k)).astype(float)
        p[:5, 0] = np.inf
        mask = non_dominated(p)
        for i in range(len(p)):
            if not np.all(np.isfinite(p[i])):
                assert not mask[i]
                continue
            fin = np.all(np.isfinite(p), axis=1)
            dom = fin & np.all(p <= p[i], axis=1) & np.any(p < p[i], axis=1)
            assert mask[i] == (not dom.any())


def test_parameter_space_from_scenario_and_coordinates():
    sc = make_scenario(tuning={"parameters": {"alpha": 0.5, "beta": [0, 3], "gamma": [0.01, 10]}})
    sp = ParameterSpace.from_scenario(sc)
    assert sp.free == ("beta", "gamma") and sp.log == (False, True) and sp.fixed == {"alpha": 0.5}
    assert sp.bounds() == [(0.0, 3.0), (-2.0, 1.0)]
    eta = sp.to_eta([1.5, 0.0])
    assert (eta.alpha, eta.beta, eta.gamma, eta.a) == (0.5, 1.5, 1.0, None)
    dflt = {"alpha": 1.0, "beta": 1.0}
    assert ParameterSpace.from_ranges({"gamma": (0.1, 10)}, dflt, log_scale=False).log == (False,)
    assert ParameterSpace.from_ranges({"gamma": (0.1, 10)}, dflt).log == (True,)
    with pytest.raises(ValueError, match="neither searched nor given"):
        ParameterSpace.from_ranges({"gamma": (0.1, 1)})
    with pytest.raises(ValueError, match="no free parameter"):
        ParameterSpace.from_ranges({"alpha": 1.0, "beta": 1.0, "gamma": (0.1, 0.1)})


# --------------------------------------------------------------------------- optimiser


def test_min_crb_finds_the_brute_force_optimum(solutions, brute):
    ratios, gammas, crb, _ = brute
    i, j = np.unravel_index(np.argmin(crb), crb.shape)
    best = crb[i, j]
    assert best < 0.7  # an interior optimum well below the nominal C_RB (about 6)
    sol = solutions["min_crb"]
    got = sol.metrics.C_RB
    # at least as good as the 49 x 31 grid, and not implausibly better (2 %)
    assert got <= best * (1 + 1e-3)
    assert got >= best * (1 - 0.02)
    ratio = sol.eta.beta / sol.eta.alpha
    assert ratios[i] / 2.5 <= ratio <= ratios[i] * 2.5  # the ratio is well determined
    # gamma is weakly determined (flat valley): within the grid's near-optimal set
    near = crb <= best * 1.02
    g_near = gammas[np.any(near, axis=0)]
    assert g_near.min() / 1.3 <= sol.eta.gamma <= g_near.max() * 1.3


def test_min_cdt_answer_satisfies_the_constraint_and_is_the_fastest(solutions, brute):
    _, _, crb, cdt = brute
    sol = solutions["min_cdt"]
    assert sol.feasible and sol.metrics.C_RB <= 1.0
    assert math.isfinite(sol.metrics.C_DT)
    best_feasible = cdt[crb <= 1.0].min()
    assert sol.metrics.C_DT <= best_feasible + 1e-9  # not slower than any grid point
    assert sol.metrics.C_DT <= solutions["min_crb"].metrics.C_DT + 1e-9
    assert sol.optimizer["nfev"] > 0 and sol.optimizer["seed"] == 3


def test_infeasible_problem_reports_the_least_c_rb():
    ts = synthetic_trace_set()
    grid = GridEvaluator(ts, T_D, EPS, gamma_range=(0.001, 1.0))
    with EvalPool(grid, 1) as pool:
        sol = solve("min_cdt", SPACE, pool, seed=1, popsize=6, maxiter=15, crb_max=0.3)
    assert not sol.feasible and sol.metrics.C_RB > 0.3
    assert "no feasible point" in sol.optimizer["message"]


def test_same_seed_same_answer_and_workers_do_not_change_it(grid):
    def run(workers, seed):
        arch = Archive()
        with EvalPool(grid, workers) as pool:
            s = solve("min_cdt", SPACE, pool, seed=seed, popsize=6, maxiter=12, archive=arch)
        return s, arch

    a, arch_a = run(1, 42)
    b, _ = run(1, 42)
    c, arch_c = run(2, 42)
    d, _ = run(map, 42)  # any order-preserving map-like
    assert tuple(a.eta.__dict__.values()) == tuple(b.eta.__dict__.values())
    for other in (c, d):
        assert other.eta == a.eta and other.energy == a.energy
        assert other.optimizer["nfev"] == a.optimizer["nfev"]
    assert arch_a.rows == arch_c.rows
    e, _ = run(1, np.random.default_rng(42))
    assert math.isfinite(e.energy)


# --------------------------------------------------------------------------- run + files


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    root = tmp_path_factory.mktemp("tune") / "syn"
    synthetic_store(root, extra_bad=True)
    report = run_tuning(root, workers=1)
    return root, report


def test_diverged_and_failed_runs_are_excluded_and_reported(tuned):
    root, report = tuned
    loaded = report.loaded
    assert loaded.trace_set.n_runs == 9
    assert "ff-diverged-0" not in loaded.trace_set.run_ids
    status = {e.run_id: e.status for e in loaded.excluded}
    assert status == {
        "ff-diverged-0": "diverged",
        "f-jam-error": "error",
        "ff-trim-0": "trim_failed",
        "ff-missing-0": "missing",
    }
    assert "excluded 4 (diverged 1, error 1, missing 1, trim_failed 1)" in loaded.describe()
    doc = json.loads((root / "tuning" / "min_crb.json").read_text())
    assert {e["run_id"] for e in doc["traces"]["excluded"]} == set(status)
    assert "excluded 4" in (root / "tuning" / "table1.md").read_text()
    # the diverged run's residual (50x) would have set J_f: it did not
    full = load_traces(root).trace_set
    assert report.nominal["criteria"]["J_f"] == evaluate(full, (1.0, 0.0, 0.1), T_D, EPS).J_f


def test_output_files_are_written_and_parse(tuned):
    root, report = tuned
    out = root / "tuning"
    names = {p.name for p in out.iterdir()}
    assert {
        "nominal.json",
        "min_crb.json",
        "min_cdt.json",
        "table1.md",
        "table1.csv",
        "pareto.csv",
    } <= names
    assert not [n for n in names if n.startswith(".")]  # no temporary files left
    for name in ("nominal", "min_crb", "min_cdt"):
        doc = json.loads((out / f"{name}.json").read_text())
        assert doc["format"] == "fddflight-tuning" and doc["problem"] == name
        for key in (
            "eta",
            "criteria",
            "worst_runs",
            "optimizer",
            "traces",
            "feasible",
            "by_maneuver",
            "by_fault",
            "missed_runs",
            "beta_over_alpha",
        ):
            assert key in doc
        for key in ("J_f", "J_d", "J_th", "C_RB", "C_DT", "missed", "C_LF"):
            assert key in doc["criteria"]
        eta = Eta.coerce(doc["eta"])
        c = evaluate(load_traces(root).trace_set, eta, T_D, EPS)
        assert doc["criteria"]["C_RB"] == pytest.approx(c.C_RB, rel=1e-12)
    nominal = json.loads((out / "nominal.json").read_text())
    assert nominal["eta"] == {"alpha": 1.0, "beta": 0.0, "gamma": 0.1, "a": None}
    assert nominal["optimizer"] is None
    opt = json.loads((out / "min_cdt.json").read_text())["optimizer"]
    for key in ("nfev", "nit", "success", "message", "seed", "wall_time_s"):
        assert key in opt
    rows = list(csv.DictReader((out / "table1.csv").open()))
    assert [r["problem"] for r in rows] == ["nominal", "min_crb", "min_cdt"]
    assert list(rows[0]) == list(TABLE_COLUMNS)
    assert rows[0]["opt"] == "-" and rows[0]["alpha_beta_gamma"] == "1;0;-"
    assert float(rows[1]["C_RB"]) < 1.0 < float(rows[0]["C_RB"])
    md = (out / "table1.md").read_text()
    assert md.count("\n| ") >= 4 and "min_cdt" in md
    pareto = list(csv.DictReader((out / "pareto.csv").open()))
    assert pareto and list(pareto[0]) == list(PARETO_COLUMNS)
    pts = np.array([[float(r["C_RB"]), float(r["C_DT_s"])] for r in pareto])
    assert non_dominated(pts).all()
    assert "min_crb C_RB" in report.summary() and "Table 1" in report.format()


def test_stage_entry_point(tmp_path):
    root = tmp_path / "syn"
    store = synthetic_store(root)
    sc = make_scenario(tuning={"maxiter": 5, "popsize": 5, "problems": ["min_crb"]})
    ctx = SimpleNamespace(scenario=sc, store=store, jobs=1, scheduler=None, quiet=True)
    text = run_stage(ctx)
    assert text.startswith("min_crb C_RB") and (root / "tuning" / "table1.csv").exists()


def test_cli_tune(tmp_path, capsys):
    root = tmp_path / "syn"
    synthetic_store(root)
    code = main(["tune", str(root), "--problem", "min_crb", "--maxiter", "4", "--popsize", "5"])
    assert code == 0
    outerr = capsys.readouterr()
    assert "| 1 | min_crb | C_RB |" in outerr.out and "tune syn" in outerr.err
    assert main(["tune", str(tmp_path / "nope")]) == 2
    assert "not a fddflight results folder" in capsys.readouterr().err
    assert set(PROBLEMS) == {"min_crb", "min_cdt", "min_clf", "weighted"}


@pytest.mark.parametrize("name", ["problems", "fast", "clf"])
def test_docstring_examples(name):
    import doctest
    import importlib

    module = importlib.import_module(f"fddflight.tune.{name}")
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0


def test_epsilon_constraint_sweep_joins_the_pareto_archive(tmp_path):
    root = tmp_path / "syn"
    synthetic_store(root)
    report = run_tuning(root, problems=["min_crb"], pareto_levels=2, maxiter=8, popsize=5)
    # the sweep's evaluations are in the archive the front is taken from
    assert report.evaluations > report.solutions["min_crb"].optimizer["nfev"] + 2 * 10
    assert "2 epsilon-constraint solves" in report.format()
    pts = np.array([[r["C_RB"], r["C_DT_s"]] for r in report.pareto if r["front"] == "C_RB-C_DT"])
    assert len(pts) and non_dominated(pts).all()


def test_answer_on_a_bound_is_flagged(tmp_path):
    sc = make_scenario(
        tuning={
            "parameters": {"alpha": 1.0, "beta": [0, 2], "gamma": [0.3, 1]},
            "problems": ["min_crb"],
            "maxiter": 10,
            "popsize": 5,
        }
    )
    root = tmp_path / "syn"
    synthetic_store(root, sc)
    run_tuning(root)
    doc = json.loads((root / "tuning" / "min_crb.json").read_text())
    assert doc["at_bounds"].get("gamma") == "lo"  # the optimum (~0.003) is below the range
    assert "on a bound of the searched range" in (root / "tuning" / "table1.md").read_text()


def test_ties_in_c_dt_go_to_the_more_robust_point_and_never_reorder_times():
    dt = 1 / 120
    e = energy("min_cdt", [0.9, 0.5], c_dt=[2.0, 2.0], missed=[0, 0], horizon=50.0, tie_dt=dt / 4)
    assert e[1] < e[0]
    e = energy(
        "min_cdt", [1.0, 0.0], c_dt=[2.0, 2.0 + dt], missed=[0, 0], horizon=50.0, tie_dt=dt / 4
    )
    assert e[0] < e[1]
    e = energy("min_clf", [0.9, 0.1], c_lf=[0.3, 0.3], tie_rel=0.002, bracket_hi=2.0)
    assert e[1] < e[0] and e[0] <= 0.3 * 1.002


def test_tuning_the_residual_pole(ts):
    space = ParameterSpace.from_ranges(
        {"alpha": 1.0, "beta": (0.0, 2.0), "gamma": 0.05, "a": (2.0, 30.0)}
    )
    assert space.free == ("beta", "a") and space.tunes_a
    grid = GridEvaluator(ts, T_D, EPS, tune_a=True)
    with EvalPool(grid, 1) as pool:
        sol = solve("min_crb", space, pool, seed=0, popsize=5, maxiter=6, polish=False)
    assert 2.0 <= sol.eta.a <= 30.0
    c = evaluate(ts, sol.eta, T_D, EPS)
    assert sol.metrics.C_RB == c.C_RB and sol.metrics.C_DT == c.C_DT
    # a fixed pole other than the trace set's: the evaluator uses it
    g10 = GridEvaluator(ts, T_D, EPS, gamma_range=(0.01, 1.0), a=20.0)
    eta = Eta(0.5, 1.0, 0.1, 20.0)
    assert g10.evaluate(eta).J_f == evaluate(ts, eta, T_D, EPS).J_f


def test_an_eval_pool_of_processes_gives_the_threads_numbers(grid):
    """workers > 1: a process pool, proved to start (execution.prove_started), same bits."""
    etas = [Eta(1.0, 0.0, 0.1), Eta(0.3, 0.2, 0.5), Eta(0.01, 1.5, 0.01)]
    with EvalPool(grid, 1) as threads, EvalPool(grid, 2) as procs:
        assert procs.metrics(etas) == threads.metrics(etas)
        assert procs._pool is not None  # the process path ran
