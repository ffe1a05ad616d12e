"""The tuning's criteria in threads give the bits of one thread (tolerance zero).

``fddflight.evidence.threads.thread_map`` runs the grid criteria of a DE population
(``EvalPool.metrics``) and the C_LF detectabilities of a bisection level
(``ClfSearch.search``) one eta per thread; ``FDDFLIGHT_EVAL_THREADS=1`` is the one-thread
reference.
"""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest
from test_tune_support import LinearPlantBatch, make_scenario, synthetic_store, synthetic_trace_set

from fddflight.evidence import load_traces
from fddflight.evidence.threads import THREADS_ENV, eval_threads, thread_map
from fddflight.fdd.criteria import Eta, evaluate
from fddflight.tune import ClfSearch, EvalPool, GridEvaluator, ParameterSpace, solve

SPACE = ParameterSpace.from_ranges(
    {"alpha": (0.001, 1.0), "beta": (0.0, 2.0), "gamma": (0.001, 1.0)}
)


def _etas(n: int, seed: int) -> list[Eta]:
    rng = np.random.default_rng(seed)
    return [Eta(*rng.uniform([1e-3, 0.0, 1e-3], [1.0, 2.0, 1.0])) for _ in range(n)]


def test_thread_map_keeps_the_order_and_raises_the_first_error(monkeypatch):
    monkeypatch.setenv(THREADS_ENV, "4")
    names: set[str] = set()

    def square(x: int) -> int:
        names.add(threading.current_thread().name)
        return x * x

    assert thread_map(square, range(200)) == [x * x for x in range(200)]
    assert any(n.startswith("fddflight-eval") for n in names)

    def bad(x: int) -> int:
        if x == 3:
            raise ZeroDivisionError("row 3")
        return x

    with pytest.raises(ZeroDivisionError, match="row 3"):
        thread_map(bad, range(8))


def test_eval_threads_reads_the_environment(monkeypatch):
    monkeypatch.setenv(THREADS_ENV, "3")
    assert eval_threads() == 3
    monkeypatch.setenv(THREADS_ENV, "three")
    with pytest.raises(ValueError, match=r"FDDFLIGHT_EVAL_THREADS='three': expected"):
        eval_threads()
    monkeypatch.delenv(THREADS_ENV)
    assert eval_threads() == 1  # the default: the compiled criteria are GIL-bound


def test_the_evaluators_bounds_built_in_threads_are_the_bits_of_one_thread(monkeypatch):
    ts = synthetic_trace_set()
    built = {}
    for threads in ("1", "4"):
        monkeypatch.setenv(THREADS_ENV, threads)
        built[threads] = GridEvaluator(ts, 3.0, 0.05, gamma_range=SPACE.gamma_range())
    one, many = built["1"], built["4"]
    assert one.grid.size > 10
    np.testing.assert_array_equal(many.grid, one.grid)
    assert many._M.tobytes() == one._M.tobytes() and many._P.tobytes() == one._P.tobytes()


def test_grid_criteria_in_threads_are_the_bits_of_one_thread(monkeypatch):
    ts = synthetic_trace_set()
    grid = GridEvaluator(ts, 3.0, 0.05, gamma_range=SPACE.gamma_range())
    etas = _etas(64, 11)
    monkeypatch.setenv(THREADS_ENV, "1")
    with EvalPool(grid, 1) as pool:
        one = pool.metrics(etas)
        ref = solve("min_cdt", SPACE, pool, seed=5, popsize=6, maxiter=10)
    monkeypatch.setenv(THREADS_ENV, "4")
    with EvalPool(grid, 1) as pool:
        many = pool.metrics(etas)
        got = solve("min_cdt", SPACE, pool, seed=5, popsize=6, maxiter=10)
    assert many == one  # GridMetrics: every float equal, bit for bit
    assert got.eta == ref.eta and got.energy == ref.energy
    assert got.optimizer["nfev"] == ref.optimizer["nfev"]
    # and the same as the reference criteria of fdd.criteria
    c = evaluate(ts, etas[0], 3.0, 0.05)
    assert (many[0].J_f, many[0].J_d, many[0].C_DT) == (c.J_f, c.J_d, c.C_DT)


def test_clf_bisection_in_threads_is_the_bits_of_one_thread(tmp_path, monkeypatch):
    sc = make_scenario()
    root = tmp_path / "syn"
    synthetic_store(root, sc)
    ts = load_traces(root).trace_set
    etas = _etas(24, 3)
    j_f = [evaluate(ts, e, sc.requirements.t_d_s, sc.requirements.eps).J_f for e in etas]
    results = {}
    for threads in ("1", "4"):
        monkeypatch.setenv(THREADS_ENV, threads)
        # a fresh search each time (the runs come from the clf/ cache after the first)
        search = ClfSearch(sc, root, LinearPlantBatch(), residual=ts.residual, k0=ts.k0)
        results[threads] = search.search(etas, j_f)
    assert results["4"] == results["1"]  # ClfResult: amplitudes, J_d, evaluations
    assert any(r.status == "converged" for r in results["1"])


def test_worst_case_point_metrics_in_threads_are_the_bits_of_one_thread(tmp_path, monkeypatch):
    from fddflight.evidence import LabelledEta
    from fddflight.worstcase.backend import point_metrics

    sc = make_scenario()
    root = tmp_path / "syn"
    synthetic_store(root, sc)
    etas = [LabelledEta(f"e{i}", e, "test") for i, e in enumerate(_etas(6, 9))]
    jth = {s.label: 0.05 * (i + 1) for i, s in enumerate(etas)}
    got = {}
    for threads in ("1", "4"):
        monkeypatch.setenv(THREADS_ENV, threads)
        traces = load_traces(root)  # a fresh trace set: its |r| cache empty
        got[threads] = point_metrics(traces, etas, jth, sc.requirements.t_d_s)
    assert got["4"] == got["1"]
    some = next(iter(got["1"].values()))
    assert set(some) == {s.label for s in etas}
    assert any(
        math.isfinite(m.get("t_det", math.nan)) for r in got["1"].values() for m in r.values()
    )


def test_the_trace_sets_caches_filled_from_many_threads_give_the_one_thread_arrays(
    monkeypatch,
):
    """|r| for more poles than the cache holds, from many threads at once: every array is
    the one-thread array (the cache's get + move_to_end and an eviction by another thread
    can interleave: the lock orders them; not seen to fail without it in 20 tries)."""
    ts = synthetic_trace_set()
    poles = np.linspace(2.0, 40.0, 37).tolist()  # cache_size is far smaller
    want = [synthetic_trace_set().abs_residual(a).copy() for a in poles]
    monkeypatch.setenv(THREADS_ENV, "8")
    for _ in range(3):
        got = thread_map(lambda a: ts.abs_residual(a).copy(), poles * 4)
        for i, arr in enumerate(got):
            assert arr.tobytes() == want[i % len(poles)].tobytes()


def test_tuned_pole_criteria_in_threads_are_the_bits_of_one_thread(monkeypatch):
    ts = synthetic_trace_set()
    grid = GridEvaluator(ts, 3.0, 0.05, tune_a=True)
    rng = np.random.default_rng(4)
    etas = [Eta(*rng.uniform([1e-3, 0.0, 1e-3, 2.0], [1.0, 2.0, 1.0, 40.0])) for _ in range(24)]
    monkeypatch.setenv(THREADS_ENV, "1")
    with EvalPool(grid, 1) as pool:
        one = pool.metrics(etas)
    monkeypatch.setenv(THREADS_ENV, "4")
    with EvalPool(GridEvaluator(synthetic_trace_set(), 3.0, 0.05, tune_a=True), 1) as pool:
        many = pool.metrics(etas)
    assert many == one
