"""Closed-loop behaviour against physics: turns, jams, seeds, divergence."""

import math

import numpy as np
import pytest

from fddflight.plant.sim import RunStatus, simulate
from fddflight.scenario import EnvelopePoint, RunSpec, SimOptions
from fddflight.scenario.models import Disturbance, Gust, Jam, Level, Turbulence, Turn

CENTRE = EnvelopePoint(altitude_ft=17750, cas_kt=275, mass_t=62, cg_mac=25)
CALM = Disturbance(id="calm")


def _run(point=CENTRE, maneuver=None, disturbance=CALM, fault=None, duration=45.0, seed=7):
    maneuver = maneuver or Level(id="level")
    return simulate(
        RunSpec(
            aircraft="fdd737",
            run_id="test",
            seed=seed,
            point=point,
            maneuver=maneuver,
            disturbance=disturbance,
            fault=fault,
            sim=SimOptions(duration_s=duration),
        )
    )


TURN_POINTS = [
    CENTRE,
    EnvelopePoint(altitude_ft=15000, cas_kt=290, mass_t=82, cg_mac=20),  # heavy, fast, fwd CG
    EnvelopePoint(altitude_ft=20500, cas_kt=260, mass_t=42, cg_mac=30),  # light, slow, aft CG
    EnvelopePoint(altitude_ft=20500, cas_kt=260, mass_t=82, cg_mac=30),  # throttle near max
]


@pytest.mark.parametrize("direction", ["left", "right"])
@pytest.mark.parametrize("point", TURN_POINTS, ids=lambda p: f"{p.altitude_ft:g}-{p.mass_t:g}")
def test_healthy_coordinated_turn_holds_altitude_bank_and_load_factor(point, direction):
    turn = Turn(id="turn", bank_deg=30.0, direction=direction, start_s=5.0, roll_rate_dps=5.0)
    result = _run(point, turn)
    assert result.status is RunStatus.OK, result.reason
    c = result.columns
    t = c["t_s"]
    settled = t >= 5.0 + 30.0 / 5.0 + 10.0  # 10 s after the bank command reached 30 deg
    sign = 1.0 if direction == "right" else -1.0
    assert np.max(np.abs(c["altitude_ft"] - c["altitude_ft"][0])) < 50.0
    assert np.max(np.abs(c["bank_deg"][settled] - sign * 30.0)) < 1.0
    assert np.max(np.abs(c["beta_deg"])) < 0.5
    expected_n = 1.0 / np.cos(np.radians(c["bank_deg"][settled]))
    assert np.max(np.abs(c["load_factor"][settled] / expected_n - 1.0)) < 0.02


def test_level_flight_stays_trimmed():
    c = _run(duration=30.0).columns
    assert np.max(np.abs(c["altitude_ft"] - c["altitude_ft"][0])) < 1.0
    assert np.max(np.abs(c["cas_kt"] - c["cas_kt"][0])) < 0.5
    # the elevator holds its trim value (bumpless hand-over, no drift)
    assert np.max(np.abs(c["u_deg"] - c["u_deg"][0])) < 0.05


def test_jam_before_turn_freezes_rod_while_command_departs_and_aircraft_descends():
    turn = Turn(id="turn", bank_deg=30.0, direction="left", start_s=12.0)
    jam = Jam(id="jam", onset_s=10.0, maneuver="turn")
    result = _run(maneuver=turn, fault=jam, duration=60.0)
    assert result.status is RunStatus.OK, result.reason
    c = result.columns
    t = c["t_s"]
    onset = int(np.searchsorted(t, 10.0 - 1e-9))
    frozen = c["x_deg"][onset:]
    assert np.all(frozen == frozen[0])  # rod frozen exactly
    assert np.max(np.abs(c["u_deg"][onset:] - frozen[0])) > 5.0  # command departs
    healthy = _run(maneuver=turn, duration=60.0).columns
    loss = healthy["altitude_ft"][-1] - c["altitude_ft"][-1]
    assert loss > 500.0  # it cannot hold altitude in the turn


def test_same_seed_bit_identical_other_seed_other_turbulence():
    rough = Disturbance(
        id="rough",
        sensor_noise_deg=0.02,
        turbulence=Turbulence(model="milspec", severity=4, windspeed_20ft_kt=30),
    )
    a = _run(disturbance=rough, duration=20.0, seed=11).columns
    b = _run(disturbance=rough, duration=20.0, seed=11).columns
    c = _run(disturbance=rough, duration=20.0, seed=12).columns
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    assert np.max(np.abs(a["alpha_deg"] - c["alpha_deg"])) > 1e-3
    assert np.max(np.abs(a["y_deg"] - a["x_deg"])) > 0.0  # noise on the measurement
    calm = _run(duration=20.0, seed=11).columns
    assert np.std(np.diff(a["alpha_deg"])) > 10 * np.std(np.diff(calm["alpha_deg"]))


def test_gust_disturbs_then_the_law_recovers():
    gust = Disturbance(id="gust", gust=Gust(start_s=2.0, duration_s=3.0, amplitude_fps=30.0))
    c = _run(disturbance=gust, duration=40.0).columns
    t = c["t_s"]
    assert np.max(c["alpha_deg"][(t > 2) & (t < 5)]) > c["alpha_deg"][0] + 1.0  # up-gust: alpha up
    assert abs(c["altitude_ft"][-1] - c["altitude_ft"][0]) < 20.0


#: a gust of NaN amplitude (past validation): the state turns non-finite from t = 1 s
NAN_GUST = Disturbance.model_construct(
    id="nan",
    turbulence=None,
    sensor_noise_deg=0.0,
    gust=Gust.model_construct(
        start_s=1.0,
        duration_s=1.0,
        amplitude_fps=math.nan,
        axis="vertical",
        shape="one_minus_cosine",
    ),
)


def test_nan_and_absurd_inputs_end_as_diverged_with_a_reason():
    result = _run(disturbance=NAN_GUST, duration=5.0)
    assert result.status is RunStatus.DIVERGED
    assert "non-finite" in result.reason
    assert 0 < result.n_rows < 5 * 120  # the rows before the divergence are kept

    violent = Disturbance(id="violent", gust=Gust(start_s=1.0, duration_s=1.0, amplitude_fps=200.0))
    result = _run(disturbance=violent, duration=10.0)
    assert result.status is RunStatus.DIVERGED
    assert "at t =" in result.reason


def test_an_unreachable_point_is_recorded_not_raised():
    point = EnvelopePoint.model_construct(
        altitude_ft=17750.0, cas_kt=275.0, mass_t=30.0, cg_mac=25.0
    )
    result = _run(point=point, duration=1.0)
    assert result.status is RunStatus.TRIM_FAILED
    assert "mass_t=30" in result.reason and result.n_rows == 0


@pytest.mark.parametrize("enabled", [True, False])
def test_the_garbage_collector_is_restored_after_a_run(enabled):
    """simulate() pauses the cyclic collector for its loop; the caller's setting survives
    a good run and a failed one."""
    import gc

    was = gc.isenabled()
    try:
        gc.enable() if enabled else gc.disable()
        assert _run(duration=0.5).status is RunStatus.OK
        assert gc.isenabled() is enabled
        bad = EnvelopePoint.model_construct(
            altitude_ft=17750.0, cas_kt=275.0, mass_t=30.0, cg_mac=25.0
        )
        assert _run(point=bad, duration=0.5).status is RunStatus.TRIM_FAILED
        assert gc.isenabled() is enabled
    finally:
        gc.enable() if was else gc.disable()
