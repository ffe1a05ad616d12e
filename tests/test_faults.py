"""The fault set F applied in the actuator: jam, bias, runaway, oscillation, loss of
effectiveness, and the factory's checks."""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest

from fddflight.plant.actuator import HydraulicActuator, LinearActuator, load_actuator_params
from fddflight.plant.faults import FAULT_KINDS, NEVER_ROW, NO_FAULT, make_fault, onset_row
from fddflight.scenario.aircraft import aircraft_dir

DT = 1.0 / 120.0

DEFAULT_DATA_PATH = aircraft_dir("fdd737") / "actuator.yaml"
P = load_actuator_params(DEFAULT_DATA_PATH)


def run(act, u_of_t, n: int, load: float = 0.0):
    """Rows 0..n-1: (t, u, x, u_applied) with the sampling convention of the plant."""
    rows = []
    for i in range(n):
        t = i * DT
        u = u_of_t(t)
        x = act.x
        act.step(u, load, DT)
        rows.append((t, u, x, act.u_applied))
    return np.array(rows)


@pytest.mark.parametrize("cls", [HydraulicActuator, LinearActuator])
def test_jam_freezes_rod_exactly_while_command_departs(cls):
    act = cls(P, fault=make_fault("jam", 1.0))
    rows = run(act, lambda t: 3.0 * math.sin(2.0 * math.pi * 0.5 * t), 480, load=4000.0)
    t, u, x = rows[:, 0], rows[:, 1], rows[:, 2]
    i0 = int(np.argmax(t >= 1.0 - 1e-9))  # first faulty row
    assert i0 == 120
    x_f = x[i0]
    assert act.fault.x_onset == x_f
    assert np.all(x[i0:] == x_f)  # bit for bit, whatever the load and the command
    assert act.x == x_f and act.rate_dps == 0.0
    assert np.ptp(x[:i0]) > 1.0  # it was moving before
    assert np.max(np.abs(u[i0:] - x_f)) > 2.0  # the command departs


def test_bias_shifts_steady_state_by_amplitude():
    act = LinearActuator(P, x0_deg=2.0, fault=make_fault("bias", 0.5, amplitude=1.5))
    rows = run(act, lambda t: 2.0, 360)
    assert np.all(rows[:60, 2] == 2.0)  # before onset: steady
    assert rows[59, 3] == 2.0 and rows[60, 3] == 3.5  # active from the row t_n >= onset
    assert act.x == pytest.approx(3.5, abs=1e-9)
    act = HydraulicActuator(P, x0_deg=2.0, fault=make_fault("bias", 0.5, amplitude=-1.5))
    run(act, lambda t: 2.0, 360)
    assert act.x == pytest.approx(0.5, abs=1e-9)


@pytest.mark.parametrize("rate", [10.0, -10.0])
def test_runaway_reaches_the_stop(rate):
    act = HydraulicActuator(P, fault=make_fault("runaway", 0.5, amplitude=rate))
    rows = run(act, lambda t: 0.0, 360)  # 3 s: the ramp reaches 25 deg
    stop = P.x_max_deg if rate > 0 else P.x_min_deg
    assert act.x == stop and act.pos_limited
    t, ua = rows[:, 0], rows[:, 3]
    np.testing.assert_allclose(ua[t >= 0.5], rate * (t[t >= 0.5] - 0.5), atol=1e-12)
    # the rod follows the ramp with the first-order lag, then sits on the stop
    hit = t[np.argmax(np.abs(rows[:, 2]) >= abs(stop))]
    assert 0.5 + abs(stop) / abs(rate) < hit < 0.5 + abs(stop) / abs(rate) + 0.2


def test_oscillation_amplitude():
    A, f = 0.8, 1.5
    fault = make_fault("oscillation", 0.25, amplitude=A, frequency_hz=f)
    w = 2 * math.pi * f
    for t in (0.25, 0.4, 1.0):
        assert fault.command(t, 1.0, 0.0) == pytest.approx(
            1.0 + A * math.sin(w * (t - 0.25)), abs=1e-15
        )
    assert fault.command(0.2, 1.0, 0.0) == 1.0
    # rod amplitude: exact discrete response of the ZOH first-order actuator
    p = math.exp(-15.7 * DT)
    gain = (1 - p) / abs(cmath.exp(1j * w * DT) - p)
    for cls, tol in ((LinearActuator, 1e-6), (HydraulicActuator, 0.01)):
        act = cls(P, fault=make_fault("oscillation", 0.25, amplitude=A, frequency_hz=f))
        rows = run(act, lambda t: 0.0, 720)
        t, x = rows[:, 0], rows[:, 2]
        sel = t > 3.0  # transient e^{-15.7 * 2.75} gone
        basis = np.column_stack([np.sin(w * t[sel]), np.cos(w * t[sel]), np.ones(sel.sum())])
        coef = np.linalg.lstsq(basis, x[sel], rcond=None)[0]
        amp = math.hypot(coef[0], coef[1])
        assert amp == pytest.approx(A * gain, rel=tol), cls
        # continuous first-order attenuation 1/sqrt(1 + (w/k0)^2) = 0.857 at 1.5 Hz
        assert amp == pytest.approx(A / math.hypot(1.0, w / 15.7), rel=0.01)


@pytest.mark.parametrize("fraction", [0.0, 0.4, 1.0])
def test_loss_of_effectiveness_scales_response(fraction):
    act = HydraulicActuator(
        P, x0_deg=1.0, fault=make_fault("loss_of_effectiveness", 0.5, amplitude=fraction)
    )
    run(act, lambda t: 1.0 if t < 1.0 else 3.0, 480)
    assert act.fault.x_onset == 1.0
    assert act.x == pytest.approx(1.0 + (1.0 - fraction) * 2.0, abs=1e-9)


def test_no_fault_is_free_and_identical():
    u = lambda t: 2.0 * math.sin(3.0 * t)  # noqa: E731
    ref = run(HydraulicActuator(P), u, 300, load=3000.0)
    for fault in (None, NO_FAULT, make_fault("none", 0.0)):
        got = run(HydraulicActuator(P, fault=fault), u, 300, load=3000.0)
        assert np.array_equal(got, ref)
    assert make_fault("none", 0.0) is NO_FAULT and NO_FAULT.onset_s == math.inf


def test_external_command_matches_internal_application():
    def u(t):
        return 1.5 * math.sin(2.0 * t)

    for spec in (
        ("jam", 0.7, None, None),
        ("bias", 0.7, 0.9, None),
        ("oscillation", 0.7, 0.5, 2.0),
        ("loss_of_effectiveness", 0.7, 0.5, None),
    ):
        inside = HydraulicActuator(P, fault=make_fault(*spec))
        a = run(inside, u, 300, load=2000.0)
        fault = make_fault(*spec)
        outside = HydraulicActuator(P)
        xs = []
        for i in range(300):
            t = i * DT
            xs.append(outside.x)
            outside.step(fault.command(t, u(t), outside.x), 2000.0, DT)
        assert np.array_equal(a[:, 2], np.array(xs)), spec


def test_reset_clears_captured_onset_state():
    act = LinearActuator(P, x0_deg=1.0, fault=make_fault("jam", 0.1))
    run(act, lambda t: 1.0, 50)
    assert act.x == 1.0
    act.reset(-2.0)
    assert act.fault.x_onset is None
    rows = run(act, lambda t: 5.0, 50)
    assert rows[11, 2] < rows[12, 2] < 5.0  # moving when it jams at row 12 (t = 0.1 s)
    assert act.fault.x_onset == rows[12, 2] and act.x == rows[12, 2]


@pytest.mark.parametrize(
    "args,match",
    [
        (("stuck", 1.0), "unknown fault kind"),
        (("jam", 1.0, 2.0), "jam: takes no amplitude"),
        (("bias", 1.0), "bias: amplitude is required"),
        (("bias", -1.0, 1.0), "onset_s must be >= 0"),
        (("bias", math.nan, 1.0), "onset_s must be a finite"),
        (("runaway", 1.0, math.inf), "amplitude must be a finite"),
        (("oscillation", 1.0, 1.0), "frequency_hz is required"),
        (("oscillation", 1.0, 1.0, 0.0), "frequency_hz must be > 0"),
        (("bias", 1.0, 1.0, 2.0), "frequency_hz applies to oscillation only"),
        (("loss_of_effectiveness", 1.0, 1.5), r"lost fraction in \[0, 1\]"),
    ],
)
def test_factory_rejects_bad_specs(args, match):
    with pytest.raises(ValueError, match=match):
        make_fault(*args)


def test_kinds_and_spec():
    assert set(FAULT_KINDS) == {
        "none",
        "jam",
        "bias",
        "runaway",
        "oscillation",
        "loss_of_effectiveness",
    }
    f = make_fault("oscillation", 2.0, amplitude=0.5, frequency_hz=3.0)
    assert f.kind == "oscillation"
    assert f.spec() == {
        "kind": "oscillation",
        "onset_s": 2.0,
        "amplitude": 0.5,
        "frequency_hz": 3.0,
    }


def test_first_faulty_row_matches_the_float_time_comparison():
    """onset_row (the actuator's, the tuning's and the worst case's) is the first n with
    n * dt >= onset - 1e-9, exactly as the float product rounds (onsets on and next to
    the sample times)."""
    rng = np.random.default_rng(11)
    for dt in (1 / 120, 1 / 100, 1e-3, 0.01 * 3):
        onsets = np.r_[rng.uniform(0, 30, 200), np.arange(0, 400) * dt, 0.0, -1.0]
        for onset in onsets:
            n = onset_row(float(onset), dt)
            assert n * dt >= onset - 1e-9 and (n == 0 or (n - 1) * dt < onset - 1e-9)
    assert onset_row(math.inf, DT) == onset_row(math.nan, DT) == NEVER_ROW > 10**15
    assert onset_row(-math.inf, DT) == 0 and onset_row(-3.0, DT) == 0
    with pytest.raises(ValueError, match="dt must be > 0"):
        onset_row(1.0, -0.01)
