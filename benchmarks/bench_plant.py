"""Closed-loop step rate against bare ``fdm.run()`` of the same patched model.

Both are measured in this one process, interleaved, on the same trimmed point:

- bare: the patched aircraft trimmed, handed over to the external elevator path, in the
  same turbulence, then ``fdm.run()`` alone for ``--steps`` steps;
- closed loop: :func:`fddflight.plant.sim.simulate` of a 30 deg coordinated turn with
  a jam, turbulence and sensor noise: the control law, the actuator with its hinge
  load, the fault, the sensor, the health check and the logging (issue 2's closed loop);
- the same with the online FDD detector as monitor too (what a campaign run flies).

Figures are medians of ``--repeat`` interleaved triples: the stepping loop alone
(the target: closed loop >= 0.75 of bare, issue 13), and the whole run (model creation, trim and
hand-over on both sides; the closed loop also builds its profiles and trace arrays),
in CPU seconds.

    python benchmarks/bench_plant.py [--aircraft fdd737|fdda320|...] [--steps 7200]
        [--repeat 9] [--min-ratio R]

``--aircraft`` flies that aircraft folder at the reference point of the scenario in
``scenarios/`` that names it (``turn.yaml`` for the fdd737, ``turn_a320.yaml`` for the
fdda320).

``--min-ratio`` exits 1 when the closed loop's stepping-loop ratio is below ``R``
(CI runs it with a generous bound, to catch a regression of the step, not noise).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

from fddflight.evidence.detector import build_detector
from fddflight.plant.aircraft import create_fdm, load_patch
from fddflight.plant.disturbances import apply_turbulence
from fddflight.plant.sim import RunStatus, simulate
from fddflight.plant.trim import trim
from fddflight.scenario import EnvelopePoint, FDDConfig, RunSpec, SimOptions, load_scenario
from fddflight.scenario.models import (
    Disturbance,
    FirstOrderResidual,
    Jam,
    NarendraParams,
    Turbulence,
    Turn,
)

ROOT = Path(__file__).resolve().parents[1]
ROUGH = Disturbance(
    id="rough",
    sensor_noise_deg=0.02,
    turbulence=Turbulence(model="milspec", severity=3, windspeed_20ft_kt=25),
)


def reference_point(aircraft: str) -> EnvelopePoint:
    """The reference point of the first scenario in scenarios/ that flies ``aircraft``."""
    for path in sorted((ROOT / "scenarios").glob("*.yaml")):
        scenario = load_scenario(path)
        if scenario.aircraft == aircraft:
            return scenario.reference
    raise SystemExit(f"--aircraft: no scenario in {ROOT / 'scenarios'} flies {aircraft!r}")


def bare_rate(
    aircraft: str, point: EnvelopePoint, steps: int, dt: float, clock=time.process_time
) -> tuple[float, float]:
    """Steps per second of ``steps`` x ``fdm.run()``: (loop alone, whole run).

    The whole run adds model creation, trim and hand-over. ``clock``: CPU time by
    default; ``time.perf_counter`` for a wall-clock floor (``bench_stages.py``).
    """
    t0 = clock()
    patch = load_patch(aircraft)
    fdm = create_fdm(aircraft, dt=dt)
    trim(fdm, point)
    fdm[patch.external_input] = fdm["fcs/elevator-pos-rad"]
    fdm[patch.select] = 1.0
    # The same atmosphere as the closed loop: JSBSim's turbulence is part of run()'s
    # cost, not of the Python loop (about 5 % of a step).
    apply_turbulence(fdm, ROUGH.turbulence, 1)
    run = fdm.run
    t1 = clock()
    for _ in range(steps):
        run()
    t2 = clock()
    return steps / (t2 - t1), steps / (t2 - t0)


def closed_rate(
    aircraft: str, point: EnvelopePoint, steps: int, dt: float, with_fdd: bool = True
) -> tuple[float, float, str]:
    """Steps per second of the closed loop: (stepping loop alone, whole simulate()), and
    which loop flew it (``SimResult.loop``: "compiled" or "python").

    The loop alone is timed by :func:`simulate` itself (CPU time, ``loop_time_s``);
    the whole run in CPU time includes trim, set-up and building the trace arrays.
    """
    turn = Turn(id="turn", bank_deg=30.0, direction="left", start_s=12.0)
    run = RunSpec(
        aircraft=aircraft,
        run_id="bench",
        seed=1,
        point=point,
        maneuver=turn,
        disturbance=ROUGH,
        fault=Jam(id="jam", onset_s=10.0, maneuver="turn"),
        sim=SimOptions(dt_s=dt, duration_s=steps * dt),
    )
    fdd = FDDConfig(
        residual=FirstOrderResidual(),
        evaluation=NarendraParams(alpha=0.01, beta=0.8, gamma_1ps=0.2),
    )
    t0 = time.process_time()
    result = simulate(run, monitor=build_detector(fdd, dt) if with_fdd else None)
    elapsed = time.process_time() - t0
    if result.status is not RunStatus.OK or result.n_rows != steps:
        raise RuntimeError(f"benchmark run did not complete: {result.status} {result.reason}")
    return steps / result.loop_time_s, steps / elapsed, result.loop


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--aircraft", default="fdd737", help="aircraft folder to fly")
    parser.add_argument("--steps", type=int, default=7200)
    parser.add_argument("--repeat", type=int, default=9)
    parser.add_argument("--dt", type=float, default=1.0 / 120.0)
    parser.add_argument(
        "--min-ratio",
        type=float,
        default=None,
        help="exit 1 if the closed loop's stepping-loop ratio is below this",
    )
    args = parser.parse_args()
    ac = args.aircraft
    point = reference_point(ac)
    print(f"aircraft {ac} at {point.as_dict()}")
    bare_rate(ac, point, 1000, args.dt)  # warm-up: model build and caches
    # the compiled loop (fddflight.plant._cloop) unless unbuilt or FDDFLIGHT_PURE_PYTHON=1
    print(f"plant loop: {closed_rate(ac, point, 1000, args.dt)[2]}")
    triples = [
        (
            bare_rate(ac, point, args.steps, args.dt),
            closed_rate(ac, point, args.steps, args.dt, False),
            closed_rate(ac, point, args.steps, args.dt, True),
        )
        for _ in range(args.repeat)
    ]
    for label, k in (("stepping loop", 0), ("whole run", 1)):
        bare = statistics.median(t[0][k] for t in triples)
        print(f"{label}: bare fdm.run() {bare:8.0f} steps/s")
        for name, j in (("closed loop", 1), ("closed loop + online FDD", 2)):
            closed = statistics.median(t[j][k] for t in triples)
            ratio = statistics.median(t[j][k] / t[0][k] for t in triples)
            print(
                f"  {name:26s} {closed:8.0f} steps/s ({closed * args.dt:4.0f}x real time) "
                f"| ratio {ratio:.3f}"
            )
    print("target: stepping-loop ratio of the closed loop >= 0.75 (issue 13)")
    loop_ratio = statistics.median(t[1][0] / t[0][0] for t in triples)
    if args.min_ratio is not None and loop_ratio < args.min_ratio:
        print(
            f"FAIL: closed-loop stepping ratio {loop_ratio:.3f} < {args.min_ratio}", file=sys.stderr
        )
        sys.exit(1)


if __name__ == "__main__":
    main()
