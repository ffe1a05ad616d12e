"""The compiled loop (fddflight.plant._cloop) flies bit for bit as the Python reference.

Every run here is flown twice, once by each loop (``FDDFLIGHT_PURE_PYTHON=1`` selects
the reference), and every trace column must be byte-identical, with the same status,
reason, rows and final actuator state: tolerance zero. ``test_plant_golden.py`` pins
the default (compiled) loop to the digests frozen before any speed work.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest

from fddflight.evidence.detector import build_detector
from fddflight.plant import _loop
from fddflight.plant import sim as sim_module
from fddflight.plant.actuator import HydraulicActuator, LinearActuator
from fddflight.plant.aircraft import load_aircraft
from fddflight.plant.sim import RunStatus, simulate
from fddflight.scenario import EnvelopePoint, RunSpec, SimOptions, load_scenario
from fddflight.scenario.sets import Disturbance, HeadingChange, Jam, Level, Turn

sys.path.insert(0, str(Path(__file__).resolve().parent))
import golden_traces  # noqa: E402
from test_plant_closed_loop import NAN_GUST  # noqa: E402

CENTRE = EnvelopePoint(altitude_ft=17750, cas_kt=275, mass_t=62, cg_mac=25)


def _both(monkeypatch, fly):
    """``fly()`` under the compiled loop, then under the reference: (compiled, python)."""
    monkeypatch.delenv(_loop.PURE_PYTHON_ENV, raising=False)
    compiled = fly()
    monkeypatch.setenv(_loop.PURE_PYTHON_ENV, "1")
    python = fly()
    monkeypatch.delenv(_loop.PURE_PYTHON_ENV)
    return compiled, python


def _assert_same(compiled, python):
    assert compiled.loop == "compiled" and python.loop == "python"
    assert (compiled.status, compiled.reason) == (python.status, python.reason)
    assert list(compiled.columns) == list(python.columns)
    for name, col in python.columns.items():
        other = compiled.columns[name]
        assert other.dtype == col.dtype and other.tobytes() == col.tobytes(), name
    assert compiled.metadata == python.metadata


def _run(maneuver, disturbance=None, fault=None, duration=12.0, seed=3):
    return RunSpec(
        aircraft="fdd737",
        run_id="t",
        seed=seed,
        point=CENTRE,
        maneuver=maneuver,
        disturbance=disturbance or Disturbance(id="calm"),
        fault=fault,
        sim=SimOptions(duration_s=duration),
    )


def test_the_compiled_loop_is_built_from_the_source_beside_it():
    assert _loop.compiled_loop() is not None, "fddflight.plant._cloop is not built"


@pytest.mark.parametrize("with_monitor", [True, False])
def test_every_golden_run_is_bit_identical_under_both_loops(monkeypatch, with_monitor):
    scenario, runs = golden_traces.golden_runs()
    statuses = set()
    for run in runs:

        def fly(run=run):
            monitor = build_detector(scenario.fdd, run.sim.dt_s) if with_monitor else None
            return simulate(run, monitor=monitor)

        compiled, python = _both(monkeypatch, fly)
        _assert_same(compiled, python)
        statuses.add(python.status)
    assert statuses == {RunStatus.OK, RunStatus.DIVERGED}  # the hardover diverges


def test_the_inline_detector_ends_in_the_state_its_own_steps_reach(monkeypatch):
    """The compiled loop steps a first-order detector inline (OnlineDetector.folded) and
    hands its state back: the same r, theta and alarm bits as the reference (which calls
    step) and the same final state, so that it steps on identically."""
    scenario = load_scenario(Path(__file__).resolve().parents[1] / "scenarios" / "turn.yaml")
    fdd = scenario.fdd.model_copy(update={"threshold": 5.0})  # theta reaches about 15 deg
    jam = Jam(id="jam", onset_s=2.0, maneuver="turn")
    run = _run(Turn(id="turn", bank_deg=30, direction="right", start_s=1.0), fault=jam)
    monitors, steps = [], []

    def fly():
        monitors.append(build_detector(fdd, run.sim.dt_s))
        steps.append(monitors[-1].step)
        if not os.environ.get(_loop.PURE_PYTHON_ENV):  # inline: step is never called

            def not_called(y, u):
                raise AssertionError("the compiled loop called the detector's step")

            monitors[-1].step = not_called
        return simulate(run, monitor=monitors[-1])

    compiled, python = _both(monkeypatch, fly)
    _assert_same(compiled, python)
    alarm = python.columns["alarm"]
    assert monitors[0].folded() is not None and alarm.any() and not alarm.all()
    assert monitors[0].state() == monitors[1].state()
    assert steps[0](1.0, 2.0) == steps[1](1.0, 2.0)  # and it steps on identically


class _Called:
    """A monitor without ``folded`` (any but the first-order detector): stepped row by
    row."""

    def __init__(self, detector):
        self.detector = detector

    def reset(self, y0, u0):
        self.detector.reset(y0, u0)

    def step(self, y, u):
        return self.detector.step(y, u)


def test_a_monitor_without_folded_constants_is_called_each_row(monkeypatch):
    """The compiled loop's per-row monitor call: the reference's bits, and the bits of
    the same detector stepped inline."""
    scenario = load_scenario(Path(__file__).resolve().parents[1] / "scenarios" / "turn.yaml")
    fdd = scenario.fdd.model_copy(update={"threshold": 5.0})
    jam = Jam(id="jam", onset_s=2.0, maneuver="turn")
    run = _run(Turn(id="turn", bank_deg=30, direction="right", start_s=1.0), fault=jam)
    calls = []

    def fly():
        monitor = _Called(build_detector(fdd, run.sim.dt_s))
        real = monitor.step
        monitor.step = lambda y, u: (calls.append(1), real(y, u))[1]
        return simulate(run, monitor=monitor)

    compiled, python = _both(monkeypatch, fly)
    _assert_same(compiled, python)
    assert len(calls) == 2 * compiled.n_rows  # every row, under both loops
    inline = simulate(run, monitor=build_detector(fdd, run.sim.dt_s))
    for name in ("r_deg", "theta", "alarm"):
        assert inline.columns[name].tobytes() == compiled.columns[name].tobytes(), name
    assert compiled.columns["alarm"].any()


@pytest.mark.parametrize("cls", [HydraulicActuator, LinearActuator])
def test_an_actuator_passed_in_ends_in_the_same_state(monkeypatch, cls):
    params = load_aircraft("fdd737").actuator
    run = _run(Turn(id="turn", bank_deg=30, direction="right", start_s=1.0), fault=None)
    acts = []

    def fly():
        acts.append(cls(params))
        return simulate(run, actuator=acts[-1])

    _assert_same(*_both(monkeypatch, fly))
    compiled_state, python_state = (a._state() for a in acts)
    assert compiled_state == python_state
    assert acts[0].n == 12 * 120 and isinstance(acts[0].pos_limited, bool)
    # and it steps on from there as the reference's does
    assert acts[0].step(1.0, 100.0, 1 / 120) == acts[1].step(1.0, 100.0, 1 / 120)


def test_a_heading_change_through_south_wraps_the_heading_error_as_python(monkeypatch):
    # -170 deg from north: psi crosses -pi, where Python's % (sign of the divisor)
    # and C's fmod differ
    run = _run(HeadingChange(id="hc", delta_deg=-170, start_s=0.5), duration=40.0)
    compiled, python = _both(monkeypatch, lambda: simulate(run))
    _assert_same(compiled, python)
    psi = python.columns["heading_deg"]
    assert np.min(psi) < -160.0 or np.max(psi) > 160.0, "the turn did not reach south"


def test_a_non_finite_gust_diverges_at_the_same_row(monkeypatch):
    run = _run(Level(id="level"), NAN_GUST, duration=5.0)
    compiled, python = _both(monkeypatch, lambda: simulate(run))
    _assert_same(compiled, python)
    assert python.status is RunStatus.DIVERGED and "non-finite" in python.reason


class _Stop:
    """A search run's stop (fddflight.execution.stop's protocol): complete at row 700,
    asked every 64 rows, keeps rows up to 650."""

    reason = "test"

    def __init__(self):
        self.next_row = 64

    def watch(self, y, u):
        self.rows = (y, u)

    def keep_row(self, n):
        if n >= 700:
            return 650
        self.next_row = n + 64
        return -1


def test_a_stopped_run_keeps_the_same_rows(monkeypatch):
    run = _run(Turn(id="turn", bank_deg=30, direction="left", start_s=1.0))
    stops = [_Stop(), _Stop()]
    compiled, python = _both(monkeypatch, lambda: simulate(run, stop=stops.pop()))
    _assert_same(compiled, python)
    assert python.n_rows == 651 and python.metadata["stopped_at_s"] == 650 / 120


def test_a_stop_watches_the_very_rows_of_y_and_u_the_trace_holds(monkeypatch):
    run = _run(Turn(id="turn", bank_deg=30, direction="left", start_s=1.0))
    stops = [_Stop(), _Stop()]
    flown = list(stops)
    compiled, python = _both(monkeypatch, lambda: simulate(run, stop=stops.pop()))
    for stop, result in zip(flown[::-1], (compiled, python), strict=True):
        y, u = stop.rows
        n = result.n_rows
        assert y[:n].tobytes() == result.columns["y_deg"].tobytes()
        assert u[:n].tobytes() == result.columns["u_deg"].tobytes()


def test_an_exception_inside_the_loop_ends_the_run_with_the_same_error(monkeypatch):
    real_make_fault = sim_module.make_fault

    class Exploding:
        def __init__(self, inner):
            self.inner, self.onset_s = inner, inner.onset_s

        def apply(self, t, u, x):
            if t >= 3.0:
                raise RuntimeError(f"fault model failed at t = {t:.3f} s")
            return self.inner.apply(t, u, x)

    monkeypatch.setattr(
        sim_module, "make_fault", lambda *a, **k: Exploding(real_make_fault(*a, **k))
    )
    run = _run(Level(id="level"), fault=Jam(id="jam", onset_s=2.0, maneuver="level"))
    compiled, python = _both(monkeypatch, lambda: simulate(run))
    assert compiled.status is python.status is RunStatus.ERROR
    assert compiled.reason == python.reason == "RuntimeError: fault model failed at t = 3.000 s"


def test_the_a320_flies_the_same_bits_under_both_loops(monkeypatch):
    """Aircraft are data: another folder (its own gains, actuator, hinge and patch) gives
    the reference's bits too, in turbulence with a gust and a jam."""
    scenario = load_scenario(Path(__file__).resolve().parents[1] / "scenarios" / "turn_a320.yaml")
    rough = next(d for d in scenario.disturbances if d.turbulence is not None)
    run = RunSpec(
        aircraft="fdda320",
        run_id="a320",
        seed=11,
        point=scenario.reference,
        maneuver=Turn(id="turn", bank_deg=30, direction="left", start_s=1.0),
        disturbance=rough,
        fault=Jam(id="jam", onset_s=6.0, maneuver="turn"),
        sim=SimOptions(duration_s=12.0),
    )
    monitor = lambda: build_detector(scenario.fdd, run.sim.dt_s)  # noqa: E731
    compiled, python = _both(monkeypatch, lambda: simulate(run, monitor=monitor()))
    _assert_same(compiled, python)
    assert python.status is RunStatus.OK
