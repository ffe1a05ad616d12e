"""A steady 30 deg turn against JSBSim's own turn trim (an independent peer).

The closed loop flies a held coordinated turn; its last 10 s are compared with
``simulation/do_simple_trim = 5`` (JSBSim's steady-turn trim) of the same aircraft at
the same point, bank and heading. Tolerances (issue 11): load factor 0.3 %, elevator
0.1 deg, angle of attack 0.1 deg. The points: each aircraft's reference and two
opposite corners of its scenario's envelope.
"""

from pathlib import Path

import pytest

from fddflight.plant.check import TURN_TOLERANCES, compare_turn
from fddflight.scenario import ENVELOPE_AXES, EnvelopePoint, load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = {"fdd737": "scenarios/turn.yaml", "fdda320": "scenarios/turn_a320.yaml"}


def _points(aircraft: str) -> list[EnvelopePoint]:
    """The reference and the two opposite corners (all axes low, all axes high)."""
    scenario = load_scenario(ROOT / SCENARIOS[aircraft])
    assert scenario.aircraft == aircraft
    env = scenario.envelope
    lo = EnvelopePoint(**{ax: env.range(ax)[0] for ax in ENVELOPE_AXES})
    hi = EnvelopePoint(**{ax: env.range(ax)[1] for ax in ENVELOPE_AXES})
    return [scenario.reference, lo, hi]


CASES = [
    (aircraft, i, direction)
    for aircraft in SCENARIOS
    for i in range(3)
    for direction in ("left", "right")
]


@pytest.mark.parametrize(("aircraft", "index", "direction"), CASES)
def test_steady_turn_matches_jsbsim_turn_trim(aircraft, index, direction):
    point = _points(aircraft)[index]
    cmp = compare_turn(aircraft, point, bank_deg=30.0, direction=direction)
    assert cmp.failures() == [], cmp
    assert abs(cmp.load_factor_error) <= TURN_TOLERANCES["load_factor_rel"]
    assert abs(cmp.elevator_error_deg) <= 0.1 and abs(cmp.alpha_error_deg) <= 0.1
    # it holds altitude: a few feet at roll-in, settled by the window
    assert cmp.altitude_loss_ft < 15.0
    assert abs(cmp.altitude_drift_ft) < 1.0
