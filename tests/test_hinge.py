"""Elevator hinge moment and rod load: Ch0 term, linearity in qbar, sign convention,
tail angle of attack, magnitude at the reference condition, data loading."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from fddflight.plant.actuator import (
    ActuatorDataError,
    HydraulicActuator,
    load_actuator_params,
)
from fddflight.plant.hinge import (
    FT_TO_M,
    PSF_TO_PA,
    HingeModel,
    load_hinge_model,
    load_hinge_params,
)
from fddflight.scenario.aircraft import aircraft_dir

DEFAULT_DATA_PATH = aircraft_dir("fdd737") / "actuator.yaml"
P = load_actuator_params(DEFAULT_DATA_PATH)
H = load_hinge_model(DEFAULT_DATA_PATH)
HP = H.params


def test_zero_deflection_zero_tail_alpha_gives_ch0_only():
    hp = dataclasses.replace(HP, Ch0=0.02, i_h_rad=0.01, eps0_rad=0.004)
    h = HingeModel.from_params(hp, P.lever_arm_m)
    alpha = -(hp.i_h_rad - hp.eps0_rad) / (1.0 - hp.deps_dalpha)  # alpha_t = 0
    assert h.tail_alpha_rad(alpha, 0.0, 700.0) == pytest.approx(0.0, abs=1e-15)
    qbar = 250.0
    S_e = hp.elevator_area_ft2 * FT_TO_M**2
    c_e = hp.elevator_chord_ft * FT_TO_M
    moment = qbar * PSF_TO_PA * S_e * c_e * 0.02
    assert h.hinge_moment_Nm(qbar, alpha, 0.0, 700.0, 0.0) == pytest.approx(moment, rel=1e-12)
    rod = -moment * hp.n_sides / (hp.n_actuators_active * P.lever_arm_m)
    assert h.rod_load_N(qbar, alpha, 0.0, 700.0, 0.0) == pytest.approx(rod, rel=1e-9)
    # the default data: symmetric section, no Ch0, no incidence: no load at all
    assert H.rod_load_N(qbar, 0.0, 0.0, 700.0, 0.0) == 0.0


def test_load_is_linear_in_qbar():
    args = (0.05, 0.02, 650.0, 4.0)
    f1 = H.rod_load_N(100.0, *args)
    assert H.rod_load_N(0.0, *args) == 0.0
    for k in (0.5, 2.0, 3.7):
        assert H.rod_load_N(100.0 * k, *args) == pytest.approx(k * f1, rel=1e-12)


def test_sign_positive_load_opposes_positive_motion():
    # Ch_delta < 0: deflecting trailing edge down is resisted, the air pushes it back up
    assert HP.Ch_delta_per_rad < 0 and HP.Ch_alpha_per_rad < 0
    assert H.hinge_moment_Nm(250.0, 0.0, 0.0, 700.0, 5.0) < 0.0  # trailing edge up
    assert H.rod_load_N(250.0, 0.0, 0.0, 700.0, 5.0) > 0.0
    assert H.rod_load_N(250.0, 0.0, 0.0, 700.0, -5.0) < 0.0
    assert H.rod_load_N(250.0, 0.05, 0.0, 700.0, 0.0) > 0.0  # air from below
    assert H.rod_load_N(250.0, 0.0, 0.02, 700.0, 0.0) > 0.0  # pitch rate raises alpha_t
    # and in the actuator that load slows a trailing-edge-down move, speeds an up move
    load = H.rod_load_N(250.0, 0.06, 0.0, 700.0, 4.0)
    down, up, free = (HydraulicActuator(P, x0_deg=4.0) for _ in range(3))
    down.step(5.0, load, 1 / 120)
    up.step(3.0, load, 1 / 120)
    free.step(5.0, 0.0, 1 / 120)
    assert down.gain_1ps < free.gain_1ps < up.gain_1ps


def test_pitch_rate_term_is_q_lt_over_v():
    q, v = 0.03, 700.0
    d_alpha_t = q * HP.tail_arm_ft / v
    a = H.rod_load_N(250.0, 0.0, q, v, 1.0)
    b = H.rod_load_N(250.0, d_alpha_t / (1.0 - HP.deps_dalpha), 0.0, v, 1.0)
    assert a == pytest.approx(b, rel=1e-12)
    assert math.isfinite(H.rod_load_N(250.0, 0.05, 0.03, 0.0, 1.0))  # no division by zero


def _isa_qbar_psf(altitude_ft: float, cas_kt: float) -> float:
    h = altitude_ft * FT_TO_M
    T = 288.15 - 0.0065 * h
    p = 101325.0 * (T / 288.15) ** 5.25588
    qc = 101325.0 * ((1.0 + 0.2 * (cas_kt * 0.514444 / 340.294) ** 2) ** 3.5 - 1.0)
    mach2 = 5.0 * ((qc / p + 1.0) ** (2.0 / 7.0) - 1.0)
    return 0.7 * p * mach2 / PSF_TO_PA


def test_magnitude_at_reference_condition():
    """275 KCAS / 17750 ft, 62 t: qbar 246 psf, alpha 3.6 deg from the JSBSim 737 lift
    curve (CL = 0.20 + 4.35 alpha). At 3-5 deg of elevator the rod load is ~9-14 kN and
    takes 15-22 % of the nominal pressure; full travel ~41 kN (66 %)."""
    qbar = _isa_qbar_psf(17750.0, 275.0)
    assert 240.0 < qbar < 255.0
    cl = 62000 * 9.80665 / (qbar * PSF_TO_PA * 1171.0 * FT_TO_M**2)
    alpha = (cl - 0.20) / 4.35
    assert 3.0 < math.degrees(alpha) < 4.2
    vt = 0.574 * 1043.0  # Mach 0.574 at 253 K, ft/s
    for delta, lo, hi in ((3.0, 0.12, 0.18), (5.0, 0.18, 0.25)):
        load = H.rod_load_N(qbar, alpha, 0.0, vt, delta)
        assert 1e3 < load < 30e3, (delta, load)
        frac = load / P.stall_force_N
        assert 0.02 < frac < 0.35 and lo < frac < hi, (delta, frac)
    full = H.rod_load_N(qbar, alpha, 0.0, vt, P.x_max_deg) / P.stall_force_N
    assert 0.5 < full < 0.8  # the surface still reaches full travel at this qbar


def test_data_errors(tmp_path):
    text = DEFAULT_DATA_PATH.read_text()
    p = tmp_path / "h.yaml"
    p.write_text(text.replace("  Ch0: 0.0", "  Ch0: 0.0\n  Ch_beta: 0.1", 1))
    with pytest.raises(ActuatorDataError, match=r"h\.yaml: hinge\.Ch_beta: unknown key"):
        load_hinge_params(p)
    p.write_text(text.replace("  tail_arm_ft: 48.04\n", "", 1))
    with pytest.raises(ActuatorDataError, match=r"h\.yaml: hinge\.tail_arm_ft: missing key"):
        load_hinge_params(p)
    p.write_text(text.replace("  n_sides: 2", "  n_sides: 2.5", 1))
    with pytest.raises(ActuatorDataError, match=r"h\.yaml: hinge: .*n_sides"):
        load_hinge_params(p)


def test_default_geometry_matches_jsbsim_737():
    assert HP.tail_arm_ft == 48.04
    assert 0.25 <= 2 * HP.elevator_area_ft2 / 348.0 <= 0.30
    assert -0.6 <= HP.Ch_delta_per_rad <= -0.3 and -0.3 <= HP.Ch_alpha_per_rad <= -0.1
    assert H.lever_arm_m == P.lever_arm_m


def test_rod_load_function_equals_the_method_exactly():
    """The loop's closure gives the method's values bit for bit, V ~ 0 included."""
    f = H.rod_load_function()
    rng = np.random.default_rng(5)
    for qbar, alpha, q, vt, delta in zip(
        rng.uniform(0, 600, 50),
        rng.uniform(-0.2, 0.3, 50),
        rng.uniform(-0.3, 0.3, 50),
        np.r_[0.0, 0.5, rng.uniform(300, 900, 48)],
        rng.uniform(-20, 20, 50),
        strict=True,
    ):
        args = (float(qbar), float(alpha), float(q), float(vt), float(delta))
        assert f(*args) == H.rod_load_N(*args)
