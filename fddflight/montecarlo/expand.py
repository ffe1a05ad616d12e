"""Expand a scenario's ``montecarlo`` section into independent draws (RunSpecs).

Cases: fault-free, every Monte Carlo maneuver x disturbance; with a fault, every
Monte Carlo fault x its disturbances (flown with the fault's maneuver), as the
campaign does (:mod:`fddflight.execution.expand`). Each case is flown ``draws`` times
at every Monte Carlo point.

Draw ``i`` of case ``c`` at point ``p`` has the run seed
``derive_seed(scenario seed, "montecarlo:<p>:<c>:<i>")`` (SHA-256, never Python's
salted ``hash``): a new JSBSim turbulence seed and a new sensor-noise stream per
draw, the same on every machine and with any number of workers. The seed covers the
case, not only the point and index, so that no two runs of the sample share a
turbulence signal: the binomial bounds need independent trials. Gust values are
drawn from a second stream (key suffix ``:gust``), uniform in the section's ranges,
so they are not a function of the noise stream. Adding draws (a larger ``draws``)
keeps every earlier draw and its stored run; a new point plan gives new points.

A draw's run id is ``mc-ff-<maneuver>-<disturbance>-<16 hex>`` or
``mc-f-<fault>-<disturbance>-<16 hex>``, the hash covering the run's inputs *and its
seed* (two draws may share every input but the seed).
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from fddflight.evidence.layout import MONTECARLO_DIR
from fddflight.execution.expand import check_unique, derive_seed, inputs_hash, make_run, run_inputs
from fddflight.scenario import (
    Disturbance,
    EnvelopePoint,
    MonteCarloGust,
    RunSpec,
    Scenario,
    sample_points,
)

__all__ = ["MC_DIR", "MC_VERSION", "Draw", "draw_seed", "mc_draws", "mc_points"]

#: folder of the Monte Carlo store inside a results folder
MC_DIR = MONTECARLO_DIR
#: bump when the draw derivation changes: a store of another version is refused
MC_VERSION = 1


@dataclass(frozen=True)
class Draw:
    """One Monte Carlo run and where it belongs.

    Attributes
    ----------
    run : RunSpec
    point_index : int
        Index into :func:`mc_points`.
    case : str
        ``ff-<maneuver>-<disturbance>`` or ``f-<fault>-<disturbance>``.
    index : int
        Draw index within (point, case), from 0.
    """

    run: RunSpec
    point_index: int
    case: str
    index: int


def mc_points(scenario: Scenario) -> tuple[EnvelopePoint, ...]:
    """The Monte Carlo points: the scenario's grid, or a Latin hypercube of its own seed."""
    mc = scenario.montecarlo
    if mc is None:
        raise ValueError("the scenario has no montecarlo section")
    if mc.points.plan == "grid":
        return scenario.points()
    seed = derive_seed(scenario.seed, "montecarlo:lhs")
    return sample_points(scenario.envelope, mc.points, seed)


def _point_key(point: EnvelopePoint) -> str:
    return json.dumps(point.as_dict(), sort_keys=True, separators=(",", ":"))


def draw_seed(scenario_seed: int, point: EnvelopePoint, case: str, index: int) -> int:
    """The run seed of draw ``index`` of ``case`` at ``point`` (63 bits)."""
    return derive_seed(scenario_seed, f"montecarlo:{_point_key(point)}:{case}:{int(index)}")


def draw_disturbance(
    disturbance: Disturbance, ranges: MonteCarloGust | None, seed: int
) -> Disturbance:
    """The disturbance with its gust drawn from ``ranges`` (unchanged without a gust).

    Three uniforms are always drawn (start, duration, amplitude, in that order), so a
    range added later does not shift the others.
    """
    if disturbance.gust is None or ranges is None:
        return disturbance
    u = np.random.default_rng(seed).random(3)
    values = disturbance.gust.model_dump()
    for ui, name in zip(u, ("start_s", "duration_s", "amplitude_fps"), strict=True):
        r = getattr(ranges, name)
        if r is not None:
            values[name] = float(r[0] + ui * (r[1] - r[0]))
    gust = type(disturbance.gust).model_validate(values)
    return disturbance.model_copy(update={"gust": gust})


def _cases(scenario: Scenario) -> list[tuple[str, object, Disturbance, object]]:
    out = []
    for maneuver in scenario.mc_maneuvers():
        for dist in scenario.mc_disturbances():
            out.append((f"ff-{maneuver.id}-{dist.id}", maneuver, dist, None))
    for fault in scenario.mc_faults():
        maneuver = scenario.maneuver(fault.maneuver)
        for dist in scenario.mc_disturbances(fault):
            out.append((f"f-{fault.id}-{dist.id}", maneuver, dist, fault))
    return out


def mc_draws(scenario: Scenario) -> list[Draw]:
    """Every draw of the Monte Carlo section: points, then cases, then draw index.

    Raises
    ------
    ValueError
        Without a ``montecarlo`` section.
    fddflight.execution.expand.ExpansionError
        Two draws with one id (identical inputs and seed).
    """
    mc = scenario.montecarlo
    if mc is None:
        raise ValueError("the scenario has no montecarlo section")
    out: list[Draw] = []
    cases = _cases(scenario)
    for p_i, point in enumerate(mc_points(scenario)):
        for case, maneuver, dist, fault in cases:
            for i in range(mc.draws):
                seed = draw_seed(scenario.seed, point, case, i)
                gust_seed = derive_seed(
                    scenario.seed, f"montecarlo:{_point_key(point)}:{case}:{i}:gust"
                )
                drawn = draw_disturbance(dist, mc.gust, gust_seed)
                base = make_run(scenario, point, maneuver, drawn, fault)
                digest = inputs_hash({**run_inputs(base), "seed": seed})
                run = base.model_copy(update={"run_id": f"mc-{case}-{digest}", "seed": seed})
                out.append(Draw(run, p_i, case, i))
    check_unique(d.run.run_id for d in out)
    return out
