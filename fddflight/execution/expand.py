"""Expand a scenario into its simulation runs, with stable ids and derived seeds.

Fault-free runs: every sampled point x every maneuver x every disturbance.
Fault runs: every point x every fault x the fault's disturbances (all when the fault
names none), each flown with the fault's own maneuver.

A run id is a readable prefix plus a hash of the run's canonical inputs::

    ff-<maneuver>-<disturbance>-<16 hex>     fault-free
    f-<fault>-<disturbance>-<16 hex>         with a fault

The hash covers the point, maneuver, disturbance, fault (without the expansion
filters ``maneuver``/``disturbances``) and simulation options, so the id does not
depend on the order of anything in the file. The run's seed is the seed of its
disturbance (:func:`disturbance_seed`), derived from the scenario seed and the
disturbance id with SHA-256 (never Python's salted ``hash``), so a run gets the same
seed whatever the order, the number of workers or the machine, and every run of one
disturbance flies the same turbulence and noise signal.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterator
from typing import Any

from fddflight.scenario import RunSpec, Scenario

#: bump when the id or seed derivation changes: a store of another version is refused
#: (2: the seed belongs to the disturbance, not to the run)
EXPAND_VERSION = 2
#: hex digits of the input hash in a run id (64 bits: no collision in practice)
HASH_HEX = 16


class ExpansionError(ValueError):
    """Two different runs of one scenario would share an id (or a run is duplicated)."""


def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


#: scenario sections that do not change what is simulated: editing them keeps a store
POST_SIMULATION_KEYS = ("name", "description", "tuning", "worstcase", "montecarlo", "stages")
#: requirements that only gate results (the Monte Carlo bounds): left out of the digest,
#: so stating them keeps a store (and stores made before they existed stay valid)
POST_SIMULATION_REQUIREMENTS = ("max_false_alarm_per_hour", "max_missed_probability")


def campaign_identity(scenario: Scenario) -> tuple[str, dict[str, Any], str]:
    """(name, canonical scenario dict, digest) that a results store is keyed by.

    The digest covers what shapes the stored runs and traces -- the scenario without
    :data:`POST_SIMULATION_KEYS`, the plant (:func:`fddflight.plant.model_fingerprint`:
    its code, aircraft data and jsbsim version) and :data:`EXPAND_VERSION` -- so a
    changed simulation is never mixed with old results, while retuning or a new
    worst-case budget reuses them.
    """
    from fddflight.plant import model_fingerprint
    from fddflight.scenario import canonical_json

    data = json.loads(canonical_json(scenario))
    simulated = {k: v for k, v in data.items() if k not in POST_SIMULATION_KEYS}
    simulated["requirements"] = {
        k: v
        for k, v in simulated.get("requirements", {}).items()
        if k not in POST_SIMULATION_REQUIREMENTS
    }
    text = _canonical(
        {
            "scenario": simulated,
            "plant": model_fingerprint(scenario.aircraft),
            "expand_version": EXPAND_VERSION,
        }
    )
    return scenario.name, data, hashlib.sha256(text.encode()).hexdigest()


def run_inputs(run: RunSpec) -> dict[str, Any]:
    """The inputs that identify a run (everything but its id and seed)."""
    fault = None
    if run.fault is not None:
        fault = run.fault.model_dump(mode="json", exclude={"maneuver", "disturbances"})
    return {
        "aircraft": run.aircraft,
        "point": run.point.model_dump(mode="json"),
        "maneuver": run.maneuver.model_dump(mode="json"),
        "disturbance": run.disturbance.model_dump(mode="json"),
        "fault": fault,
        "sim": run.sim.model_dump(mode="json"),
    }


def inputs_hash(inputs: dict[str, Any], n_hex: int = HASH_HEX) -> str:
    return hashlib.sha256(_canonical(inputs).encode()).hexdigest()[:n_hex]


def derive_seed(scenario_seed: int, key: str) -> int:
    """A 63-bit seed from (scenario seed, key), stable across processes and machines."""
    digest = hashlib.sha256(f"fddflight-seed:{int(scenario_seed)}:{key}".encode()).digest()
    return int.from_bytes(digest[:8], "big") & (2**63 - 1)


def disturbance_seed(scenario_seed: int, disturbance_id: str) -> int:
    """The seed of a disturbance of the set D: its turbulence and sensor-noise signal.

    The paper's D is a finite set of disturbance *signals*: each disturbance id is one
    realisation, the same at every envelope point and for every maneuver, so that a
    worst case over the envelope is a worst flight condition, not a luckier draw of the
    noise, and a fault run before its onset is exactly the fault-free run of the same
    point, maneuver and disturbance.
    """
    return derive_seed(scenario_seed, f"disturbance:{disturbance_id}")


def make_run(
    scenario: Scenario, point: Any, maneuver: Any, disturbance: Any, fault: Any = None
) -> RunSpec:
    """The scenario's run for these inputs, with its stable id and derived seed.

    Any point (a grid point, a worst-case search point, a ``sim run --point``) gets the
    id and seed the campaign would give it, so equal inputs are one run everywhere.
    """
    if fault is None:
        prefix = f"ff-{maneuver.id}-{disturbance.id}"
    else:
        prefix = f"f-{fault.id}-{disturbance.id}"
    draft = RunSpec(
        run_id="draft",
        aircraft=scenario.aircraft,
        seed=0,
        sim=scenario.sim,
        point=point,
        maneuver=maneuver,
        disturbance=disturbance,
        fault=fault,
    )
    run_id = f"{prefix}-{inputs_hash(run_inputs(draft))}"
    seed = disturbance_seed(scenario.seed, disturbance.id)
    return draft.model_copy(update={"run_id": run_id, "seed": seed})


def iter_runs(scenario: Scenario) -> Iterator[RunSpec]:
    """The scenario's runs, lazily: fault-free first (point, maneuver, disturbance), then faults."""
    points = scenario.points()
    for point in points:
        for maneuver in scenario.maneuvers:
            for disturbance in scenario.disturbances:
                yield make_run(scenario, point, maneuver, disturbance)
    for point in points:
        for fault in scenario.faults:
            maneuver = scenario.maneuver(fault.maneuver)
            for disturbance in scenario.fault_disturbances(fault):
                yield make_run(scenario, point, maneuver, disturbance, fault)


def expand(scenario: Scenario) -> list[RunSpec]:
    """All runs of the scenario's simulation stage; ids are checked to be unique."""
    runs = list(iter_runs(scenario))
    check_unique(r.run_id for r in runs)
    return runs


def check_unique(run_ids: Any) -> set[str]:
    """The set of ids; :class:`ExpansionError` on a duplicate."""
    seen: set[str] = set()
    for run_id in run_ids:
        if run_id in seen:
            raise ExpansionError(
                f"run id {run_id} occurs twice: two runs of the scenario have identical "
                "inputs (or a hash collision)"
            )
        seen.add(run_id)
    return seen
