"""The FDD system in the closed loop: online equals offline, a jam shows in the residual."""

import numpy as np
import pytest

from fddflight.evidence.detector import build_detector
from fddflight.fdd.criteria import TraceSet, evaluate
from fddflight.fdd.detector import OnlineDetector
from fddflight.fdd.evaluation import Narendra
from fddflight.fdd.residual import LinearResidual
from fddflight.plant.actuator import LinearActuator
from fddflight.plant.aircraft import load_aircraft
from fddflight.plant.sim import RunStatus, simulate
from fddflight.scenario import EnvelopePoint, FDDConfig, RunSpec, SimOptions
from fddflight.scenario.models import (
    Disturbance,
    FirstOrderResidual,
    Jam,
    NarendraParams,
    Turbulence,
    Turn,
)

DT = 1.0 / 120.0
CENTRE = EnvelopePoint(altitude_ft=17750, cas_kt=275, mass_t=62, cg_mac=25)
TURN = Turn(id="turn", bank_deg=30.0, direction="right", start_s=12.0)
ROUGH = Disturbance(
    id="rough",
    sensor_noise_deg=0.02,
    turbulence=Turbulence(model="milspec", severity=3, windspeed_20ft_kt=15),
)
FDD = FDDConfig(
    residual=FirstOrderResidual(a_1ps=10.0, k0_1ps=15.7),
    evaluation=NarendraParams(alpha=0.3, beta=0.8, gamma_1ps=0.2),
    threshold=0.5,
)


def _run(fault=None, disturbance=ROUGH, actuator=None, seed=5, duration=30.0):
    run = RunSpec(
        aircraft="fdd737",
        run_id="t",
        seed=seed,
        point=CENTRE,
        maneuver=TURN,
        disturbance=disturbance,
        fault=fault,
        sim=SimOptions(duration_s=duration),
    )
    detector = build_detector(FDD, DT)
    result = simulate(run, monitor=detector, actuator=actuator)
    assert result.status is RunStatus.OK, result.reason
    return result.columns, detector


def test_online_detector_equals_offline_on_a_closed_loop_trace():
    c, detector = _run(fault=Jam(id="jam", onset_s=10.0, maneuver="turn"))
    r, theta, alarm = detector.offline(c["y_deg"], c["u_deg"])
    scale = np.max(np.abs(c["r_deg"]))
    assert scale > 0
    np.testing.assert_allclose(c["r_deg"], r, rtol=1e-12, atol=1e-12 * scale)
    np.testing.assert_allclose(c["theta"], theta, rtol=1e-12, atol=1e-12 * np.max(np.abs(theta)))
    np.testing.assert_array_equal(c["alarm"], alarm)


def test_recomputed_residual_for_another_pole_matches_a_new_online_detector():
    """r for another pole a from the stored u and y, without simulating again."""
    c, _ = _run()
    other = LinearResidual.actuator_first_order(a=4.0, k0=15.7, dt=DT)
    online = OnlineDetector(other, Narendra(0.3, 0.8, 0.2, DT), 0.5)
    online.reset(c["y_deg"][0], c["u_deg"][0])
    stepped = np.array([online.step(y, u)[0] for y, u in zip(c["y_deg"], c["u_deg"], strict=True)])
    np.testing.assert_allclose(
        other.filter(c["y_deg"], c["u_deg"]),
        stepped,
        rtol=1e-12,
        atol=1e-12 * np.max(np.abs(stepped)),
    )


def test_linear_actuator_in_the_loop_decouples_the_command_exactly():
    """With the actuator the residual was designed for, and no noise, r is round-off."""
    calm = Disturbance(id="calm")
    c, _ = _run(disturbance=calm, actuator=LinearActuator(load_aircraft("fdd737").actuator))
    assert np.max(np.abs(c["u_deg"] - c["u_deg"][0])) > 0.5  # the turn moves the elevator
    # Row 0 starts the filter in the steady state of (y_0, u_0); the first command differs
    # from the trimmed rod position by the trim's residual, a transient that dies with a.
    assert np.max(np.abs(c["r_deg"][:120])) < 1e-4
    assert np.max(np.abs(c["r_deg"][240:])) < 1e-9


@pytest.mark.parametrize("air", ["rough", "calm"])
def test_a_jam_shows_in_the_residual_and_is_detected(air):
    disturbance = ROUGH if air == "rough" else Disturbance(id="calm")
    free, _ = _run(disturbance=disturbance)
    jam, _ = _run(fault=Jam(id="jam", onset_s=10.0, maneuver="turn"), disturbance=disturbance)
    onset = int(round(10.0 / DT))
    # Before the jam the two runs are the same flight (same seed).
    np.testing.assert_array_equal(free["r_deg"][:onset], jam["r_deg"][:onset])
    ts = TraceSet.from_runs(
        [free["y_deg"], jam["y_deg"]],
        [free["u_deg"], jam["u_deg"]],
        dt=DT,
        onset=[None, onset],
        residual=LinearResidual.actuator_first_order(10.0, 15.7, DT),
    )
    crit = evaluate(ts, (0.3, 0.8, 0.2), t_d=5.0, eps=0.05)
    assert crit.J_d > 3.0 * crit.J_f  # the jam stands out of the healthy residual
    assert crit.C_RB < 0.35
    assert np.isfinite(crit.detection_times).all()
    # Detected after the onset and within the detectability window: the pitch loop moves
    # the command as soon as the flight departs from trim, which the frozen rod ignores.
    assert 0.0 < crit.C_DT <= 5.0


@pytest.mark.parametrize("seed", [1, 2])
def test_healthy_residual_stays_small_against_the_jam(seed):
    c, _ = _run(seed=seed)
    assert np.max(np.abs(c["r_deg"])) < 0.5


def test_a_campaign_fault_run_is_its_fault_free_run_until_the_onset():
    """A disturbance is one signal of D: same seed for the fault run and its twin."""
    from pathlib import Path

    from fddflight.execution.expand import expand
    from fddflight.scenario import load_scenario

    turn = load_scenario(Path(__file__).resolve().parents[1] / "scenarios" / "turn.yaml")
    runs = expand(turn)
    fault = next(
        r
        for r in runs
        if r.fault is not None and r.fault.kind == "jam" and r.disturbance.id == "light_turbulence"
    )
    twin = next(
        r
        for r in runs
        if r.fault is None
        and r.point == fault.point
        and r.maneuver == fault.maneuver
        and r.disturbance == fault.disturbance
    )
    assert twin.seed == fault.seed and twin.run_id != fault.run_id
    short = SimOptions(duration_s=14.0)
    a = simulate(fault.model_copy(update={"sim": short})).columns
    b = simulate(twin.model_copy(update={"sim": short})).columns
    onset = int(round(fault.fault.onset_s / DT))
    for name in a:
        np.testing.assert_array_equal(a[name][:onset], b[name][:onset], err_msg=name)
    assert np.max(np.abs(a["u_deg"][onset:] - b["u_deg"][onset:])) > 0.0
