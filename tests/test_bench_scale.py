"""The scale benchmark's own arithmetic: its scenario has the number of runs it claims
and its fits recover known lines (the benchmark itself is run by hand)."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import pytest

from fddflight.execution.expand import iter_runs
from fddflight.scenario.loader import load_scenario

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_scale.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_scale", BENCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("n", [5, 1000])
def test_scenario_has_the_runs_and_rows_it_claims(tmp_path, bench, n):
    path = tmp_path / "scale.yaml"
    path.write_text(json.dumps(bench.scenario_data(n, rows=12)))
    scenario = load_scenario(path)
    runs = list(iter_runs(scenario))
    assert len(runs) == n
    assert {r.sim.n_steps for r in runs} == {12}
    assert sum(r.fault is not None for r in runs) == n // 5


def test_fits_recover_a_line_and_an_n_log_n(bench):
    ns = [1e3, 3e3, 1e4, 3e4]
    cases = [
        {"runs": n, **dict.fromkeys(bench.FIT_KEYS, 2.0 + 0.5 * n)} | {"verify_s": n * math.log2(n)}
        for n in ns
    ]
    f = bench.fits(cases)
    assert f["wall_s"]["per_run"] == pytest.approx(0.5, rel=1e-12)
    assert f["wall_s"]["a"] == pytest.approx(2.0, abs=1e-6)
    assert f["wall_s"]["res"] < 1e-12
    assert f["verify_s"]["per_nlogn"] == pytest.approx(1.0, rel=1e-12)
    assert f["verify_s"]["res_nlogn"] < 1e-12
    assert f["verify_s"]["res"] > 1e-3  # a line does not fit an n log n exactly
