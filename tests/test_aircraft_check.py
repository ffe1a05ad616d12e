"""docs/aircraft.md followed for a third transport: JSBSim's MD-11 from data only.

The folder tests/data/aircraft/fddmd11/ (patch, actuator, control, limits: no code)
is found through $FDDFLIGHT_AIRCRAFT_PATH; `fddflight aircraft check` passes; a
trimmed level run and a 30 deg turn fly as the document says.
"""

from pathlib import Path

import numpy as np
import pytest

from fddflight.cli import main
from fddflight.plant.sim import RunStatus, simulate
from fddflight.scenario import RunSpec, SimOptions, load_scenario
from fddflight.scenario.models import Disturbance, Level, Turn

DATA = Path(__file__).resolve().parent / "data"


@pytest.fixture
def md11(monkeypatch):
    monkeypatch.setenv("FDDFLIGHT_AIRCRAFT_PATH", str(DATA / "aircraft"))
    return load_scenario(DATA / "turn_md11.yaml")


def test_aircraft_check_passes_for_the_md11_data_folder(md11, capsys):
    assert main(["aircraft", "check", "fddmd11", "--scenario", str(DATA / "turn_md11.yaml")]) == 0
    out = capsys.readouterr().out
    assert "fddmd11: ready to fly" in out and "FAIL" not in out
    assert out.count("  ok   ") == 6


def _fly(scenario, maneuver, duration=60.0):
    run = RunSpec(
        aircraft=scenario.aircraft,
        run_id="md11",
        seed=1,
        point=scenario.reference,
        maneuver=maneuver,
        disturbance=Disturbance(id="calm"),
        sim=SimOptions(duration_s=duration),
    )
    result = simulate(run)
    assert result.status is RunStatus.OK, result.reason
    return result.columns


def test_md11_flies_level_and_a_30_deg_turn(md11):
    level = _fly(md11, Level(id="level"), 30.0)
    assert np.max(np.abs(level["altitude_ft"] - level["altitude_ft"][0])) < 1.0
    assert np.max(np.abs(level["u_deg"] - level["u_deg"][0])) < 0.05
    np.testing.assert_array_equal(level["gear_pos_norm"], 0.0)
    turn = _fly(md11, Turn(id="turn", bank_deg=30.0, direction="left", start_s=2.0))
    settled = turn["t_s"] >= 30.0
    assert np.max(np.abs(turn["altitude_ft"] - turn["altitude_ft"][0])) < 30.0
    assert np.max(np.abs(turn["bank_deg"][settled] + 30.0)) < 0.5
    assert np.max(np.abs(turn["beta_deg"])) < 0.6  # 0.53 deg at roll-in
    n = turn["load_factor"][settled] * np.cos(np.radians(turn["bank_deg"][settled]))
    assert np.max(np.abs(n - 1.0)) < 0.01  # n = 1/cos(bank) within 1 %


def test_an_unknown_aircraft_is_one_line_and_exit_2(capsys):
    assert main(["aircraft", "check", "fddnone"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown aircraft 'fddnone'" in err[0]
