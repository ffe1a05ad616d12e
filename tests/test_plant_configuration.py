"""The clean cruise configuration: gear up and locked, flaps and speedbrake retracted."""

import math

import numpy as np
import pytest

from fddflight.plant.aircraft import create_fdm, load_patch
from fddflight.plant.sim import RunStatus, simulate
from fddflight.plant.trim import trim
from fddflight.scenario import EnvelopePoint, RunSpec, SimOptions
from fddflight.scenario.models import Disturbance, Turn

CENTRE = EnvelopePoint(altitude_ft=17750, cas_kt=275, mass_t=62, cg_mac=25)
COLUMNS = ("gear_pos_norm", "flap_pos_norm", "speedbrake_pos_norm")


def test_trim_is_clean_and_matches_the_measured_clean_737():
    fdm = create_fdm("fdd737")
    assert fdm["gear/gear-pos-norm"] == 1.0  # JSBSim's initial condition: gear down
    tr = trim(fdm, CENTRE)
    assert fdm["gear/gear-pos-norm"] == 0.0 and fdm["gear/gear-cmd-norm"] == 0.0
    assert fdm["fcs/flap-pos-norm"] == 0.0 and fdm["fcs/speedbrake-pos-norm"] == 0.0
    assert (tr.gear_pos_norm, tr.flap_pos_norm, tr.speedbrake_pos_norm) == (0.0, 0.0, 0.0)
    # DESIGN.md section 5, measured: clean -1.94 deg / 0.70; gear down -1.53 / 0.83
    assert math.degrees(tr.elevator_rad) == pytest.approx(-1.94, abs=0.01)
    assert tr.throttle_norm == pytest.approx(0.70, abs=0.01)


def test_every_run_flies_gear_up_and_logs_its_configuration():
    turn = Turn(id="turn", bank_deg=30.0, direction="left", start_s=1.0)
    run = RunSpec(
        aircraft="fdd737",
        run_id="cfg",
        seed=1,
        point=CENTRE,
        maneuver=turn,
        disturbance=Disturbance(id="calm"),
        sim=SimOptions(duration_s=5.0),
    )
    result = simulate(run)
    assert result.status is RunStatus.OK, result.reason
    for name in COLUMNS:
        np.testing.assert_array_equal(result.columns[name], 0.0, err_msg=name)
    assert result.metadata["trim"]["gear_pos_norm"] == 0.0


def test_a_configuration_change_ends_the_run(monkeypatch):
    """Lower the gear one second in (through JSBSim's own gear command): the health
    check ends the run as diverged, naming the column."""
    import fddflight.plant.sim as sim

    real_create = sim.create_fdm
    patch = load_patch("fdd737")

    def create(name, dt):
        fdm = real_create(name, dt)
        real_run = fdm.run
        count = [0]

        class Wrapped:
            def __getattr__(self, attr):
                return getattr(fdm, attr)

            def __getitem__(self, key):
                return fdm[key]

            def __setitem__(self, key, value):
                fdm[key] = value

            def run(self):
                count[0] += 1
                if count[0] == 120:
                    fdm[patch.configuration[0].command] = 1.0
                return real_run()

        return Wrapped()

    monkeypatch.setattr(sim, "create_fdm", create)
    run = RunSpec(
        aircraft="fdd737",
        run_id="gear-down",
        seed=1,
        point=CENTRE,
        maneuver=Turn(id="turn", bank_deg=30.0, direction="left", start_s=1.0),
        disturbance=Disturbance(id="calm"),
        sim=SimOptions(duration_s=5.0),
    )
    result = simulate(run)
    assert result.status is RunStatus.DIVERGED
    assert "configuration changed: gear_pos_norm" in result.reason
    assert 120 <= result.n_rows < 130  # ended within an outer-loop period (4 steps)
