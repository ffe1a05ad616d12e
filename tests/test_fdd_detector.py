"""OnlineDetector: the monitor protocol, online == offline on long nonlinear traces."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from fddflight.fdd.detector import OnlineDetector
from fddflight.fdd.evaluation import Narendra
from fddflight.fdd.residual import LinearResidual

DT = 1 / 120


def nonlinear_actuator_trace(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A rate- and position-limited actuator with load-dependent gain, noise and a jam."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * DT
    trim = 2.3
    u = trim + 4.0 * np.sin(0.7 * t) * np.sin(0.05 * t) + 0.3 * rng.normal(size=n).cumsum() * 0.02
    u[0] = trim
    x = np.empty(n)
    x[0] = trim
    jam = int(0.8 * n)
    for k in range(n - 1):
        if k >= jam:
            x[k + 1] = x[k]
            continue
        gain = 15.7 * np.sqrt(max(0.2, 1.0 - 0.02 * abs(x[k]) - 0.1 * np.sin(0.01 * k)))
        rate = np.clip(gain * (u[k] - x[k]), -40.0, 40.0)
        x[k + 1] = np.clip(x[k] + rate * DT, -20.0, 15.0)
    y = x + 0.01 * rng.normal(size=n)
    return y, u


def run_online(det: OnlineDetector, y: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, ...]:
    det.reset(float(y[0]), float(u[0]))
    out = [det.step(yy, uu) for yy, uu in zip(y.tolist(), u.tolist(), strict=True)]
    r, theta, alarm = zip(*out, strict=True)
    return np.array(r), np.array(theta), np.array(alarm)


@pytest.mark.parametrize("gamma", [0.0, 0.18, 3.0])
def test_online_equals_offline_on_long_nonlinear_trace(gamma: float) -> None:
    y, u = nonlinear_actuator_trace(60_000, seed=5)
    res = LinearResidual.actuator_first_order(10.0, 15.7, DT)
    det = OnlineDetector(res, Narendra(0.05, 0.8, gamma, DT), threshold=0.5)
    r_on, th_on, al_on = run_online(det, y, u)
    r_off, th_off, al_off = det.offline(y, u)
    assert np.max(np.abs(r_off)) > 0.1  # the trace does exercise the detector
    np.testing.assert_allclose(r_on, r_off, rtol=0, atol=1e-12 * np.max(np.abs(r_off)))
    np.testing.assert_allclose(th_on, th_off, rtol=1e-12, atol=0)
    near = np.abs(th_off - det.threshold) <= 1e-12 * det.threshold
    np.testing.assert_array_equal(al_on[~near], al_off[~near])
    assert al_off.any() and not al_off.all()


def test_online_equals_offline_higher_order_residual() -> None:
    y, u = nonlinear_actuator_trace(20_000, seed=6)
    res = LinearResidual.from_continuous(
        [20.0 / 15.7, 20.0], [1.0, 20.0], [-20.0, 0.0, 0.0], [1.0, 30.0, 200.0], DT
    )
    assert res.order > 1
    det = OnlineDetector(res, Narendra(1.0, 0.2, 0.5, DT), threshold=1.0)
    r_on, th_on, _ = run_online(det, y, u)
    r_off, th_off, _ = det.offline(y, u)
    np.testing.assert_allclose(r_on, r_off, rtol=0, atol=1e-12 * np.max(np.abs(r_off)))
    np.testing.assert_allclose(th_on, th_off, rtol=1e-12, atol=1e-12 * np.max(th_off))


def test_reset_starts_a_new_trace_and_returns_python_types() -> None:
    y, u = nonlinear_actuator_trace(2_000, seed=7)
    det = OnlineDetector(
        LinearResidual.actuator_first_order(5.0, 15.7, DT), Narendra(0.1, 1.0, 0.2, DT), 0.05
    )
    first = run_online(det, y, u)
    second = run_online(det, y, u)
    for a, b in zip(first, second, strict=True):
        np.testing.assert_array_equal(a, b)
    det.reset(1.0, 1.0)
    r, theta, alarm = det.step(1.0, 1.0)
    assert type(r) is float and type(theta) is float and type(alarm) is bool
    assert abs(r) < 1e-12 and theta < 1e-12 and alarm is False


def test_a_state_handed_over_continues_bit_for_bit() -> None:
    """state() / set_state() (what the compiled loop takes over and hands back) continue
    a trace exactly where its own steps would; folded() gives step's constants."""
    y, u = nonlinear_actuator_trace(3_000, seed=8)
    make = lambda: OnlineDetector(  # noqa: E731
        LinearResidual.actuator_first_order(5.0, 15.7, DT), Narendra(0.1, 1.0, 0.2, DT), 0.05
    )
    whole = run_online(make(), y, u)
    first, second = make(), make()
    first.reset(float(y[0]), float(u[0]))
    head = [first.step(a, b) for a, b in zip(y[:1700].tolist(), u[:1700].tolist(), strict=True)]
    second.set_state(first.state())
    tail = [second.step(a, b) for a, b in zip(y[1700:].tolist(), u[1700:].tolist(), strict=True)]
    for col, (want, got) in enumerate(zip(whole, zip(*head, strict=True), strict=False)):
        assert np.array_equal(want[:1700], np.array(got)), col
    for col, got in enumerate(zip(*tail, strict=True)):
        assert np.array_equal(whole[col][1700:], np.array(got)), col
    assert whole[2].any()  # the jam rings the alarm in the tail
    folded = make().folded()
    assert folded is not None and set(folded) == {
        "by0", "by1", "bu1", "na1", "alpha", "beta", "e", "g", "threshold"
    }  # fmt: skip
    assert folded["threshold"] == 0.05 and folded["alpha"] == 0.1


def test_a_higher_order_detector_folds_nothing() -> None:
    res = LinearResidual.from_continuous(
        [20.0 / 15.7, 20.0], [1.0, 20.0], [-20.0, 0.0, 0.0], [1.0, 30.0, 200.0], DT
    )
    det = OnlineDetector(res, Narendra(1.0, 0.2, 0.5, DT), threshold=1.0)
    assert det.folded() is None
    with pytest.raises(ValueError, match="first-order"):
        det.set_state((0.0, 0.0, 0.0, 0.0))


def test_validation() -> None:
    res = LinearResidual.actuator_first_order(5.0, 15.7, DT)
    with pytest.raises(ValueError, match="differs"):
        OnlineDetector(res, Narendra(1.0, 0.0, 0.0, 0.01), 1.0)
    with pytest.raises(ValueError, match="NaN"):
        OnlineDetector(res, Narendra(1.0, 0.0, 0.0, DT), float("nan"))
    with pytest.raises(TypeError, match="LinearResidual"):
        OnlineDetector("eq26", Narendra(1.0, 0.0, 0.0, DT), 1.0)  # type: ignore[arg-type]


def test_fdd_imports_no_jsbsim_and_no_other_subpackage() -> None:
    # but fddflight.compiled: the compiled parts' stale-build rule (standard library only,
    # layer 0), which fdd.iir shares with the plant loop
    code = (
        "import sys, fddflight.fdd\n"
        "bad = [m for m in sys.modules if m.split('.')[0] == 'jsbsim' or "
        "(m.startswith('fddflight.') and not (m == 'fddflight.fdd' or "
        "m.startswith('fddflight.fdd.') or m == 'fddflight.compiled'))]\n"
        "print(','.join(bad))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
