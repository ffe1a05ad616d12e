"""Hydraulic elevator actuator (paper eq. 21-22): gain, exact ZOH integration, limits,
load, stall, pressure, data loading."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from fddflight.plant.actuator import (
    ActuatorDataError,
    HydraulicActuator,
    LinearActuator,
    load_actuator_params,
    make_actuator,
)
from fddflight.scenario.aircraft import aircraft_dir

DT = 1.0 / 120.0  # the default simulation step

DEFAULT_DATA_PATH = aircraft_dir("fdd737") / "actuator.yaml"
P = load_actuator_params(DEFAULT_DATA_PATH)


def step_response(act, u: float, n: int, load: float = 0.0, dt: float = DT) -> np.ndarray:
    """x_0 .. x_n for a command step to ``u`` held from row 0."""
    xs = [act.x]
    for _ in range(n):
        xs.append(act.step(u, load, dt))
    return np.array(xs)


def crossing_time(x: np.ndarray, level: float, dt: float) -> float:
    """First time the sampled trace reaches ``level``, linear interpolation."""
    i = int(np.argmax(x >= level))
    assert x[i] >= level > x[i - 1], "level never crossed"
    return (i - 1 + (level - x[i - 1]) / (x[i] - x[i - 1])) * dt


def test_nominal_gain_is_paper_k0():
    act = HydraulicActuator(P)
    assert abs(act.gain_1ps - 15.7) <= 1e-12
    act.step(1.0, 0.0, DT)  # from rest, no load: the gain of the first step is k0
    assert abs(act.gain_1ps - 15.7) <= 1e-12
    assert abs(P.k_ci_kp * math.sqrt(P.dP0_Pa / P.dP_ref_Pa) - 15.7) <= 1e-12  # eq. 24
    assert abs(P.time_constant_s - 0.0637) < 1e-4


@pytest.mark.parametrize("cls", [HydraulicActuator, LinearActuator])
def test_unit_step_time_constant_63ms(cls):
    """No load, nominal pressure: 63.2 % crossing and a log-linear fit both give 63 ms
    within 1 % (the full model includes the small damping load of the adjacent actuator)."""
    tau0 = 1.0 / 15.7
    for dt in (DT, 1e-3):
        act = cls(P)
        x = step_response(act, 1.0, int(0.5 / dt), dt=dt)
        t63 = crossing_time(x, 1.0 - math.exp(-1.0), dt)
        assert abs(t63 - tau0) / tau0 < 0.01, (dt, t63)
        t = np.arange(len(x)) * dt
        sel = (t > 0) & (t < 4 * tau0)
        slope = np.polyfit(t[sel], np.log(1.0 - x[sel]), 1)[0]
        assert abs(-1.0 / slope - tau0) / tau0 < 0.01, (dt, -1.0 / slope)


def closed_form_zoh(u: np.ndarray, x0: float, k: float, dt: float) -> np.ndarray:
    p = math.exp(-k * dt)
    y = np.empty(len(u) + 1)
    y[0] = x0
    for n, un in enumerate(u):
        y[n + 1] = p * y[n] + (1.0 - p) * un
    return y


@pytest.mark.parametrize("which", ["linear", "hydraulic_kd0"])
def test_constant_gain_equals_closed_form_zoh(which):
    """Linear model (and the full model with k_d = 0, no load, nominal pressure) is the
    ZOH-sampled first-order system the residual filter assumes, within 1e-12."""
    rng = np.random.default_rng(3)
    u = rng.uniform(-1.5, 1.5, 3000)  # |u - x| <= 3 deg: 47 deg/s < rate limit
    if which == "linear":
        act = LinearActuator(P, x0_deg=0.3)
        load = 12345.0  # ignored by the linear model
    else:
        act = HydraulicActuator(dataclasses.replace(P, k_d_N_s2_per_m2=0.0), x0_deg=0.3)
        load = 0.0
    xs = [act.x]
    for un in u:
        xs.append(act.step(float(un), load, DT))
        assert not act.rate_limited and not act.pos_limited
        assert act.gain_1ps == pytest.approx(15.7, abs=1e-12)
    ref = closed_form_zoh(u, 0.3, 15.7, DT)
    assert np.max(np.abs(np.array(xs) - ref)) <= 1e-12


@pytest.mark.parametrize("cls", [HydraulicActuator, LinearActuator])
def test_rate_limit_on_large_step(cls):
    act = cls(P)
    x = step_response(act, 15.0, 240)
    rate = np.abs(np.diff(x)) / DT
    assert rate.max() <= P.rate_max_dps + 1e-9
    # the limit really clamps: the exact first step would be ~220 deg/s
    assert rate.max() > 0.9 * P.rate_max_dps
    assert act.x == pytest.approx(15.0, abs=1e-6)


def test_rate_flag_and_recovery():
    act = HydraulicActuator(P)
    act.step(15.0, 0.0, DT)
    assert act.rate_limited
    for _ in range(240):
        act.step(15.0, 0.0, DT)
    assert not act.rate_limited


@pytest.mark.parametrize("cls", [HydraulicActuator, LinearActuator])
@pytest.mark.parametrize("u", [30.0, -30.0])
def test_position_limits_hold_beyond_the_stop(cls, u):
    act = cls(P)
    x = step_response(act, u, 360)
    assert x.max() <= P.x_max_deg and x.min() >= P.x_min_deg
    assert act.x == (P.x_max_deg if u > 0 else P.x_min_deg)
    assert act.pos_limited
    assert abs(P.x_max_deg - math.degrees(0.3)) < 1e-12  # the JSBSim 737 range


def test_opposing_load_slower_aiding_load_faster():
    """Positive load opposes positive motion: t63 grows ~ 1/sqrt(1 - F/(S dP0))."""
    tau0 = 1.0 / 15.7
    t63 = {}
    for F in (0.0, 15000.0, -15000.0):
        x = step_response(HydraulicActuator(P), 1.0, 120, load=F)
        t63[F] = crossing_time(x, 1.0 - math.exp(-1.0), DT)
        expected = tau0 / math.sqrt(1.0 - F / P.stall_force_N)
        assert t63[F] == pytest.approx(expected, rel=0.015), F
    assert t63[15000.0] > 1.1 * t63[0.0]
    assert t63[-15000.0] < 0.95 * t63[0.0]
    # the same load aids a negative step
    x = -step_response(HydraulicActuator(P), -1.0, 120, load=15000.0)
    assert crossing_time(x, 1.0 - math.exp(-1.0), DT) < 0.95 * t63[0.0]


def test_load_above_capacity_stalls_without_nan():
    act = HydraulicActuator(P, x0_deg=2.0)
    F = 1.2 * P.stall_force_N
    for _ in range(120):
        x = act.step(5.0, F, DT)
        assert math.isfinite(x) and x == 2.0
        assert act.gain_1ps == 0.0 and act.rate_dps == 0.0
    # the same load aids motion the other way: the rod moves, faster than nominal
    act.step(0.0, F, DT)
    assert act.x < 2.0 and act.gain_1ps > 15.7


def test_lower_pressure_lowers_gain_as_sqrt():
    for frac in (0.8, 0.5, 0.1):
        act = HydraulicActuator(P, pressure_Pa=frac * P.dP0_Pa)
        assert act.gain_1ps == pytest.approx(15.7 * math.sqrt(frac), rel=1e-12)
        act.step(0.5, 0.0, DT)
        assert act.gain_1ps == pytest.approx(15.7 * math.sqrt(frac), rel=1e-12)
        x = step_response(HydraulicActuator(P, pressure_Pa=frac * P.dP0_Pa), 1.0, 600)
        t63 = crossing_time(x, 1.0 - math.exp(-1.0), DT)
        assert t63 == pytest.approx(1.0 / (15.7 * math.sqrt(frac)), rel=0.015)
    # a pressure loss mid-run: no pressure, no motion
    act = HydraulicActuator(P)
    act.step(1.0, 0.0, DT)
    act.pressure_Pa = 0.0
    x = act.x
    act.step(1.0, 0.0, DT)
    assert act.x == x and act.gain_1ps == 0.0


def test_damping_load_slows_a_moving_rod():
    act = HydraulicActuator(P)
    act.step(10.0, 0.0, DT)  # rate-limited step at ~50 deg/s
    assert act.rate_limited and act.rate_dps > 45.0
    v = act.rate_dps * P.rod_mps_per_dps
    expected = 15.7 * math.sqrt(1.0 - P.k_d_N_s2_per_m2 * v * v / P.stall_force_N)
    # the gain of the next step uses this step's rate (explicit treatment)
    act.step(10.0, 0.0, DT)
    assert act.gain_1ps == pytest.approx(expected, rel=1e-12)
    assert act.gain_1ps < 0.99 * 15.7


def test_sampling_convention_and_reset():
    act = make_actuator(P)
    assert isinstance(act, HydraulicActuator) and not isinstance(act, LinearActuator)
    assert isinstance(make_actuator(P, linear=True), LinearActuator)
    act.reset(1.25)
    assert (act.x, act.rate_dps, act.n) == (1.25, 0.0, 0)
    x1 = act.step(1.25, 0.0, DT)  # u_0 = x_0: steady state stays put exactly
    assert x1 == 1.25 and act.n == 1 and act.t == pytest.approx(DT)
    with pytest.raises(ValueError, match="outside"):
        act.reset(20.0)


def test_default_data_file_loads_with_sources():
    assert DEFAULT_DATA_PATH.is_file()
    assert P.k0_1ps == 15.7 and P.rate_max_dps == 50.0
    assert 40.0 <= P.rate_max_dps <= 60.0
    assert P.dP0_Pa == pytest.approx(3000 * 6894.757, rel=1e-6)


def _variant(tmp_path: Path, old: str, new: str) -> Path:
    text = DEFAULT_DATA_PATH.read_text()
    assert old in text
    p = tmp_path / "act.yaml"
    p.write_text(text.replace(old, new, 1))
    return p


@pytest.mark.parametrize(
    "old,new,match",
    [
        (
            "  rate_max_dps: 50.0",
            "  rate_max_dps: 50.0\n  rate_min_dps: 1.0",
            r"act\.yaml: actuator\.rate_min_dps: unknown key",
        ),
        ("  lever_arm_m: 0.12\n", "", r"act\.yaml: actuator\.lever_arm_m: missing key"),
        ("  k0_1ps: 15.7", "  k0_1ps: fast", r"act\.yaml: actuator\.k0_1ps: expected a number"),
        ("actuator:\n", "actuators:\n", r"act\.yaml: actuators: unknown section"),
        ("  piston_area_m2: 3.0e-3", "  piston_area_m2: -3.0e-3", r"act\.yaml: actuator: .*> 0"),
    ],
)
def test_data_errors_name_file_and_key(tmp_path, old, new, match):
    with pytest.raises(ActuatorDataError, match=match):
        load_actuator_params(_variant(tmp_path, old, new))


def test_missing_file_is_a_data_error(tmp_path):
    with pytest.raises(ActuatorDataError, match="nope.yaml: cannot read"):
        load_actuator_params(tmp_path / "nope.yaml")


@pytest.mark.parametrize("cls", [HydraulicActuator, LinearActuator])
def test_advance_returns_the_step_and_its_flags(cls):
    """``advance`` (the loop's form of ``step``) returns what the attributes then hold."""
    act = cls(P, x0_deg=0.0)
    for u, load in ((1.0, 0.0), (12.0, 3000.0), (30.0, -2000.0), (-30.0, 0.0)):
        x, pos_limited, rate_limited, gain = act.advance(u, load, DT)
        assert (x, pos_limited, rate_limited, gain) == (
            act.x,
            act.pos_limited,
            act.rate_limited,
            act.gain_1ps,
        )
    assert act.n == 4 and act.t == pytest.approx(4 * DT, abs=1e-15)


@pytest.mark.parametrize("name", ["actuator", "control"])
def test_docstring_examples(name):
    import doctest
    import importlib

    result = doctest.testmod(importlib.import_module(f"fddflight.plant.{name}"))
    assert result.attempted > 0 and result.failed == 0
