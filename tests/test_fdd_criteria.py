"""Criteria J_f, J_d, C_RB, C_DT (eq. 10-13, 15) and C_LF (eq. 16) on trace sets."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from fddflight.fdd.criteria import (
    Eta,
    TraceSet,
    detectability_bound,
    detection_time_criterion,
    evaluate,
    false_alarm_bound,
    least_detectable_fault,
    robustness,
    window_samples,
)
from fddflight.fdd.decision import detection_times
from fddflight.fdd.detector import OnlineDetector
from fddflight.fdd.evaluation import Narendra
from fddflight.fdd.residual import LinearResidual

K0 = 15.7
DT = 0.25  # binary fraction: hand-built values and times are exact
N = 40
IDENTITY = LinearResidual([1.0], [1.0], [0.0], [1.0], DT)  # r = y
ALPHA_ONLY = (1.0, 0.0, 1.0)  # theta = |r|


def hand_built() -> TraceSet:
    """Fault-free and fault runs interleaved (the TraceSet reorders them)."""
    rows, onset, lengths, ids = [], [], [], []

    def add(run_id: str, y: np.ndarray, k: int, length: int = N) -> None:
        rows.append(y)
        onset.append(k)
        lengths.append(length)
        ids.append(run_id)

    add("free_const", np.full(N, 0.25), -1)
    d0 = np.zeros(N)
    d0[10:] = 0.25 * np.arange(N - 10)  # ramp from onset 10: window max 2.0
    add("fault_ramp", d0, 10)
    f1 = np.full(N, 0.125)
    f1[7] = 0.5  # J_f = 0.5
    add("free_peak", f1, -1)
    d1 = np.zeros(N)
    d1[2] = 5.0  # pre-onset spike: neither J_f nor a detection
    d1[9:] = 1.0  # onset 5, detected at row 9 for J_th <= 1
    add("fault_late", d1, 5)
    f2 = np.full(N, 0.375)
    f2[20:] = 9.0  # beyond the run's valid length: ignored
    add("free_short", f2, -1, length=20)
    d2 = np.zeros(N)
    d2[21:] = 0.5  # weakest fault: J_d = 0.5
    add("fault_weak", d2, 20)
    y = np.vstack(rows)
    return TraceSet(y, np.zeros_like(y), DT, np.array(onset), np.array(lengths), ids,
                    residual=IDENTITY)  # fmt: skip


def test_trace_set_orders_fault_free_first() -> None:
    ts = hand_built()
    assert ts.run_ids == (
        "free_const", "free_peak", "free_short", "fault_ramp", "fault_late", "fault_weak"
    )  # fmt: skip
    assert (ts.n_free, ts.n_fault, ts.free, ts.fault) == (3, 3, slice(0, 3), slice(3, 6))
    np.testing.assert_array_equal(ts.onset, [-1, -1, -1, 10, 5, 20])
    np.testing.assert_array_equal(ts.lengths, [N, N, 20, N, N, N])
    # the stored copy repeats the last valid sample beyond a run's length
    assert np.all(ts.y[2, 20:] == 0.375) and not ts.y.flags.writeable


def test_hand_built_criteria_known_answers() -> None:
    ts = hand_built()
    c = evaluate(ts, ALPHA_ONLY, t_d=2.0, eps=0.5)
    c2 = evaluate(ts, ALPHA_ONLY, t_d=2.0, eps=0.5, workers=2)  # short run in either block
    np.testing.assert_array_equal(c2.free_max, c.free_max)
    assert c.J_f == 0.5  # fault runs (spike 5.0 before onset) and the padded tail excluded
    assert ts.run_ids[c.worst_free] == "free_peak"
    np.testing.assert_array_equal(c.free_max, [0.25, 0.5, 0.375])
    np.testing.assert_array_equal(c.window_max, [2.0, 1.0, 0.5])  # window rows t_f..t_f+2 s
    assert c.J_d == 0.5 and ts.run_ids[c.worst_fault] == "fault_weak"
    assert c.C_RB == 1.0
    assert c.J_th == 0.75  # (1 + eps) J_f
    # ramp: 0.25 (n - 10) >= 0.75 at n = 13; late: row 9; weak (0.5 < 0.75): missed
    np.testing.assert_array_equal(c.detection_times, [0.75, 1.0, np.inf])
    assert c.C_DT == np.inf and c.missed == 1
    assert ts.run_ids[c.slowest_fault] == "fault_weak"


def test_threshold_margin_eps_changes_detection_times() -> None:
    ts = hand_built()
    c = evaluate(ts, Eta(1.0, 0.0, 1.0), t_d=2.0, eps=0.0)
    assert c.J_th == 0.5
    # weak fault now detected at its first 0.5 (row 21), ramp at n = 12
    np.testing.assert_array_equal(c.detection_times, [0.5, 1.0, 0.25])
    assert c.C_DT == 1.0 and ts.run_ids[c.slowest_fault] == "fault_late" and c.missed == 0
    # a margin just above 1 misses the late fault too (J_th = 1.0 + 1e-9 > 1.0)
    c2 = evaluate(ts, ALPHA_ONLY, t_d=2.0, eps=1.0 + 2e-9)
    assert c2.missed == 2 and np.isfinite(c2.detection_times[0])


def test_window_is_cut_at_a_short_fault_run() -> None:
    y = np.zeros((2, N))
    y[0] = 0.125
    y[1, 20:25] = 0.25
    y[1, 25:] = 100.0  # beyond length 25
    ts = TraceSet(y, np.zeros_like(y), DT, np.array([-1, 20]), np.array([N, 25]),
                  residual=IDENTITY)  # fmt: skip
    c = evaluate(ts, ALPHA_ONLY, t_d=5.0)
    assert c.J_d == 0.25 and c.C_RB == 0.5 and c.detection_times[0] == 0.0


def test_array_functions_agree_with_hand_built() -> None:
    ts = hand_built()
    theta = ts.theta(ALPHA_ONLY)
    j_f = false_alarm_bound(theta[ts.free], ts.lengths[ts.free])
    j_d = detectability_bound(theta[ts.fault], ts.onset[ts.fault], 2.0, DT, ts.lengths[ts.fault])
    assert (j_f, j_d, robustness(j_f, j_d)) == (0.5, 0.5, 1.0)
    assert detection_time_criterion(theta[ts.fault], ts.onset[ts.fault], j_f, 0.5, DT) == np.inf
    assert detection_time_criterion(theta[ts.fault], ts.onset[ts.fault], j_f, 0.0, DT) == 1.0
    assert robustness(1.0, 0.0) == np.inf


def zoh_actuator(u: np.ndarray, f: np.ndarray, dt: float) -> np.ndarray:
    p = np.exp(-K0 * dt)
    y = np.empty_like(u)
    y[..., 0] = u[..., 0]
    for n in range(u.shape[-1] - 1):
        y[..., n + 1] = p * y[..., n] + (1.0 - p) * (u[..., n] + f[..., n])
    return y


def maneuvers(m: int, n: int, dt: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    trim = rng.uniform(-3, 3, size=(m, 1))
    freq = rng.uniform(0.05, 1.0, size=(m, 1))
    u = trim + rng.uniform(0.5, 4, size=(m, 1)) * np.sin(2 * np.pi * freq * t) ** 3
    u[:, 0] = trim[:, 0]
    return u


def test_evaluate_matches_online_detector_on_mismatched_plant() -> None:
    """Random traces from a plant != model: evaluate == theta from the detector's arrays."""
    dt, n = 1 / 120, 2400
    u = maneuvers(8, n, dt, seed=8)
    f = np.zeros_like(u)
    onset = np.array([-1] * 4 + [600, 900, 1200, 1500])
    for i, k in enumerate(onset):
        if k >= 0:
            f[i, k:] = 0.3 + 0.1 * i
    y = zoh_actuator(u, f, dt) * 1.03 + 0.002 * np.sin(np.arange(n) * 0.37)  # model mismatch
    ts = TraceSet(y, u, dt, onset, k0=K0)
    eta = Eta(0.05, 0.7, 0.2, a=7.0)
    c = evaluate(ts, eta, t_d=1.5, eps=0.1)
    det = OnlineDetector(LinearResidual.actuator_first_order(7.0, K0, dt),
                         Narendra(0.05, 0.7, 0.2, dt), 1.0)  # fmt: skip
    _, theta, _ = det.offline(y, u)
    j_f = false_alarm_bound(theta[:4])
    j_d = detectability_bound(theta[4:], onset[4:], 1.5, dt)
    assert c.J_f == pytest.approx(j_f, rel=1e-12) and c.J_d == pytest.approx(j_d, rel=1e-12)
    assert c.C_RB == pytest.approx(j_f / j_d, rel=1e-12) and c.C_RB < 1.0
    times = detection_times(theta[4:], onset[4:], 1.1 * j_f, dt)
    np.testing.assert_array_equal(c.detection_times, times)
    assert np.all(np.isfinite(times)) and c.C_DT == np.max(times) > 0
    # a long window (the reduceat path): every window runs to the end of its run
    c_long = evaluate(ts, eta, t_d=15.0, eps=0.1)
    expected = [theta[4 + i, k:].max() for i, k in enumerate(onset[4:])]
    np.testing.assert_allclose(c_long.window_max, expected, rtol=1e-12)
    assert c_long.J_d == pytest.approx(detectability_bound(theta[4:], onset[4:], 15.0, dt))
    # threads over row blocks give the same result
    c3 = evaluate(ts, eta, t_d=1.5, eps=0.1, workers=3)
    assert (c3.J_f, c3.J_d, c3.C_DT) == (c.J_f, c.J_d, c.C_DT)
    np.testing.assert_array_equal(c3.detection_times, c.detection_times)


def test_abs_residual_is_cached_per_pole() -> None:
    u = maneuvers(3, 500, 0.01, seed=9)
    ts = TraceSet(zoh_actuator(u, np.zeros_like(u), 0.01), u, 0.01, np.array([-1, -1, 100]),
                  k0=K0, cache_size=2)  # fmt: skip
    r10 = ts.abs_residual(10.0)
    assert ts.abs_residual(10.0) is r10 and not r10.flags.writeable
    r20 = ts.abs_residual(20.0)
    assert r20 is not r10
    res = LinearResidual.actuator_first_order(10.0, K0, 0.01)
    assert ts.abs_residual(residual=res) is r10  # same generator, same cache entry
    ts.abs_residual(30.0)  # evicts 20 (least recently used)
    assert ts.abs_residual(10.0) is r10 and ts.abs_residual(20.0) is not r20
    # (alpha, beta, gamma) changes reuse |r|; a decoupled linear plant gives r ~ 0
    assert np.max(r10) < 1e-9


def test_pole_change_via_inverse_model_equals_filter() -> None:
    dt = 1 / 120
    u = maneuvers(4, 3000, dt, seed=11)
    f = np.zeros_like(u)
    f[2:, 900:] = 0.4
    y = zoh_actuator(u, f, dt) * 0.97 + 0.01 * np.cos(np.arange(3000) * 0.11)
    ts = TraceSet(y, u, dt, np.array([-1, -1, 900, 900]), k0=K0)
    for a in (0.7, 10.0, 150.0):
        res = LinearResidual.actuator_first_order(a, K0, dt)
        assert res.actuator_design == (a, K0)
        ref = np.abs(res.filter(y, u))
        np.testing.assert_allclose(ts.abs_residual(a), ref, rtol=0, atol=1e-12 * ref.max())
    # exactly zero on a trimmed (constant, y == u) trace
    trim = np.full((2, 100), 3.7)
    ts0 = TraceSet(trim, trim, dt, np.array([-1, 50]), k0=K0)
    assert np.all(ts0.abs_residual(10.0) == 0.0)


def test_trace_set_pickles_without_its_caches() -> None:
    base = hand_built()
    labels = [{"point": i, "maneuver": "turn"} for i in range(base.n_runs)]
    ts = TraceSet(base.y, base.u, DT, base.onset, base.lengths, base.run_ids, labels,
                  residual=IDENTITY)  # fmt: skip
    c = evaluate(ts, ALPHA_ONLY, t_d=2.0, eps=0.5)
    ts2 = pickle.loads(pickle.dumps(ts))
    assert ts2.labels == ts.labels and ts2.labels[0]["point"] == 0
    with pytest.raises(TypeError):
        ts2.labels[0]["point"] = 1  # type: ignore[index]
    assert not ts2.y.flags.writeable and ts2.run_ids == ts.run_ids
    c2 = evaluate(ts2, ALPHA_ONLY, t_d=2.0, eps=0.5)
    assert (c2.J_f, c2.J_d) == (c.J_f, c.J_d)
    np.testing.assert_array_equal(c2.detection_times, c.detection_times)
    # the |r| cache is not part of the pickle
    assert len(pickle.dumps(ts)) < ts.y.nbytes * 3


def linear_bias_case(amplitude: float) -> TraceSet:
    """Linear ZOH actuator, three maneuvers, a bias of `amplitude` from row 240."""
    dt, n, k = 1 / 120, 1200, 240
    u = maneuvers(6, n, dt, seed=10)
    f = np.zeros_like(u)
    f[3:, k:] = amplitude
    onset = np.array([-1, -1, -1, k, k, k])
    return TraceSet(zoh_actuator(u, f, dt), u, dt, onset, k0=K0)


def test_least_detectable_fault_linear_bias_known_answer() -> None:
    a, t_d, dt = 4.0, 1.0, 1 / 120
    alpha, beta, gamma = 0.3, 1.5, 0.5
    nw = window_samples(t_d, dt)
    # analytic max theta in the window for amplitude 1: at the window end (theta increases)
    j = np.arange(nw)
    r = 1.0 - np.exp(-a * dt * j)  # r_{k+j} = A (1 - q^j)
    nar = Narendra(alpha, beta, gamma, dt)
    integral = sum(nar.decay ** (nw - 2 - i) * nar.gain * r[i] for i in range(nw - 1))
    per_unit = alpha * r[-1] + beta * integral
    threshold = 0.2
    expected = threshold / per_unit

    calls = []

    def simulate_max_theta(amplitude: float) -> float:
        calls.append(amplitude)
        return evaluate(linear_bias_case(amplitude), (alpha, beta, gamma, a), t_d=t_d).J_d

    assert simulate_max_theta(1.0) == pytest.approx(per_unit, rel=1e-9)
    res = least_detectable_fault(simulate_max_theta, threshold, lo=0.0, hi=5.0, rel_tol=1e-6)
    assert res.lower < expected <= res.amplitude  # the returned amplitude is detected
    assert res.amplitude - expected <= 1e-6 * res.amplitude
    # bisection: 2 bracket checks + about log2(bracket / tolerance) halvings
    assert res.evaluations == len(calls) - 1
    assert res.evaluations <= 3 + np.ceil(np.log2(5.0 / (1e-6 * expected)))
    assert res.max_theta >= threshold


def test_least_detectable_fault_validation() -> None:
    g = lambda amp: 2.0 * amp  # noqa: E731
    with pytest.raises(ValueError, match="lower bracket"):
        least_detectable_fault(g, 1.0, lo=1.0, hi=2.0)
    with pytest.raises(ValueError, match="upper bracket"):
        least_detectable_fault(g, 1.0, lo=0.0, hi=0.4)
    with pytest.raises(ValueError, match="lo < hi"):
        least_detectable_fault(g, 1.0, lo=2.0, hi=1.0)
    with pytest.raises(ValueError, match="rel_tol"):
        least_detectable_fault(g, 1.0, lo=0.0, hi=1.0, rel_tol=0.0)
    with pytest.raises(RuntimeError, match="did not reach"):
        least_detectable_fault(g, 1.0, lo=0.0, hi=1.0, rel_tol=1e-12, max_evaluations=10)


def test_window_samples() -> None:
    assert window_samples(1.0, 1 / 120) == 121
    assert window_samples(0.0, 0.1) == 1
    assert window_samples(0.5, 0.3) == 2
    assert window_samples(0.3, 0.1) == 4  # 0.3 / 0.1 = 2.9999999999999996 counts as 3
    with pytest.raises(ValueError, match="t_d"):
        window_samples(-1.0, 0.1)


def test_validation() -> None:
    y = np.zeros((2, 10))
    with pytest.raises(ValueError, match="2-D"):
        TraceSet(np.zeros(10), np.zeros(10), 0.1, np.array([0]))
    with pytest.raises(ValueError, match="onset must be 2 integers"):
        TraceSet(y, y, 0.1, np.array([0.5, 1.0]))
    with pytest.raises(ValueError, match="end at or before their onset"):
        TraceSet(y, y, 0.1, np.array([-1, 5]), lengths=np.array([10, 5]))
    with pytest.raises(ValueError, match="lengths must be in"):
        TraceSet(y, y, 0.1, np.array([-1, 5]), lengths=np.array([0, 10]))
    with pytest.raises(ValueError, match="finite"):
        TraceSet(np.full((2, 10), np.nan), y, 0.1, np.array([-1, 5]))
    ts = TraceSet(y, y, 0.1, np.array([-1, 5]))
    with pytest.raises(ValueError, match="k0"):
        evaluate(ts, (1.0, 0.0, 0.0, 10.0), t_d=1.0)
    with pytest.raises(ValueError, match="no residual generator"):
        evaluate(ts, (1.0, 0.0, 0.0), t_d=1.0)
    ts = TraceSet(y, y, 0.1, np.array([-1, 5]), k0=K0)
    with pytest.raises(ValueError, match="eps"):
        evaluate(ts, (1.0, 0.0, 0.0, 10.0), t_d=1.0, eps=-0.1)
    with pytest.raises(ValueError, match="^gamma"):
        evaluate(ts, (1.0, 0.0, -1.0, 10.0), t_d=1.0)
    with pytest.raises(ValueError, match="^a must"):
        evaluate(ts, (1.0, 0.0, 0.0, -10.0), t_d=1.0)
    with pytest.raises(ValueError, match="eta must be"):
        evaluate(ts, (1.0, 0.0), t_d=1.0)
    with pytest.raises(ValueError, match="unknown"):
        evaluate(ts, {"alpha": 1.0, "beta": 0.0, "gamma": 0.0, "delta": 1.0}, t_d=1.0)
    free_only = TraceSet(y, y, 0.1, np.array([-1, -1]), k0=K0)
    with pytest.raises(ValueError, match="fault-free and fault runs"):
        evaluate(free_only, (1.0, 0.0, 0.0, 10.0), t_d=1.0)


@pytest.mark.parametrize("block_rows", [2, 256])
def test_run_metrics_in_threads_over_many_blocks_are_the_bits_of_one_thread(
    monkeypatch, block_rows
) -> None:
    """The threaded block path (rows split every ``BLOCK_ROWS``), with short runs on the
    blocks' edges, gives the serial path's bits for every per-run metric and criterion."""
    import fddflight.fdd.criteria as criteria_mod
    from fddflight.fdd.criteria import run_metrics

    monkeypatch.setattr(criteria_mod, "BLOCK_ROWS", block_rows)
    rng = np.random.default_rng(7)
    n_free, n_fault, n = 300, 300, 60
    y = np.abs(rng.standard_normal((n_free + n_fault, n))) * 0.1
    onset = np.r_[np.full(n_free, -1), rng.integers(5, 30, n_fault)]
    y[n_free:] += (np.arange(n) >= onset[n_free:, None]) * rng.uniform(0, 1, (n_fault, 1))
    lengths = np.full(n_free + n_fault, n)
    for row in (1, 2, 255, 256, 257, n_free + 1, n_free + 255, n_free + 256):
        lengths[row] = int(rng.integers(10, n))  # short runs where the blocks meet
    ids = [f"run{i:03d}" for i in range(n_free + n_fault)]
    ts = TraceSet(y, np.zeros_like(y), DT, onset, lengths, ids, residual=IDENTITY)
    assert len(criteria_mod._blocks(0, ts.n_free)) > 1  # the threads do get several blocks
    one = run_metrics(ts, (0.7, 0.4, 0.5), t_d=2.0, eps=0.3)
    many = run_metrics(ts, (0.7, 0.4, 0.5), t_d=2.0, eps=0.3, workers=2)
    for name in ("max_theta", "max_theta_pre", "window_max", "detection_time"):
        np.testing.assert_array_equal(getattr(many, name), getattr(one, name), err_msg=name)
    assert many.threshold == one.threshold
    c1, c2 = (
        evaluate(ts, (0.7, 0.4, 0.5), 2.0, 0.3),
        evaluate(ts, (0.7, 0.4, 0.5), 2.0, 0.3, workers=2),
    )
    assert (c2.J_f, c2.J_d, c2.C_RB, c2.C_DT, c2.missed) == (
        c1.J_f,
        c1.J_d,
        c1.C_RB,
        c1.C_DT,
        c1.missed,
    )


def test_run_metrics_without_fault_maxima_change_nothing_the_criteria_read() -> None:
    from fddflight.fdd.criteria import criteria_of, run_metrics

    ts = hand_built()
    full = run_metrics(ts, ALPHA_ONLY, t_d=2.0, eps=0.5)
    lean = run_metrics(ts, ALPHA_ONLY, t_d=2.0, eps=0.5, fault_maxima=False)
    nf = ts.n_free
    assert np.all(np.isnan(lean.max_theta[nf:])) and np.all(np.isnan(lean.max_theta_pre[nf:]))
    assert not np.any(np.isnan(full.max_theta[nf:]))
    for name in ("window_max", "detection_time"):
        np.testing.assert_array_equal(getattr(lean, name), getattr(full, name))
    np.testing.assert_array_equal(lean.max_theta[:nf], full.max_theta[:nf])
    a, b = criteria_of(lean, 0.5), criteria_of(full, 0.5)
    assert (a.J_f, a.J_d, a.C_RB, a.C_DT, a.J_th) == (b.J_f, b.J_d, b.C_RB, b.C_DT, b.J_th)
