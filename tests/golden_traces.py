"""Golden traces of the real plant: fixed runs and the hash of every trace column.

The plant's step loop is tuned for speed; a speed-up must not change one simulated
number. :func:`golden_runs` are a few runs of ``scenarios/turn.yaml`` shortened to
24 s that between them fly every maneuver kind, every disturbance (calm, Milspec
turbulence, the vertical gust) and every fault kind, with the online detector as a
campaign run flies them. ``tests/data/golden_traces.json`` holds the SHA-256 of each
column's name, dtype and bytes, produced by the code before the speed work (main at
77b112b); ``tests/test_plant_golden.py`` flies the runs again and compares.

    python tests/golden_traces.py --write   # only when a change MEANS to alter numbers
"""

from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path

import numpy as np

from fddflight.evidence.detector import build_detector
from fddflight.execution.expand import make_run
from fddflight.plant.sim import simulate
from fddflight.scenario import EnvelopePoint, load_scenario
from fddflight.scenario.sets import Bias, Jam, LossOfEffectiveness, Oscillation, Runaway

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "tests" / "data" / "golden_traces.json"
DURATION_S = 24.0


def golden_runs() -> tuple[object, list]:
    """(scenario, runs): the fixed runs, all kinds of maneuver, disturbance and fault."""
    base = load_scenario(ROOT / "scenarios" / "turn.yaml")
    scenario = base.model_copy(
        update={"sim": base.sim.model_copy(update={"duration_s": DURATION_S})}
    )
    m = {x.id: x for x in scenario.maneuvers}
    d = {x.id: x for x in scenario.disturbances}
    corner = EnvelopePoint(altitude_ft=15000, cas_kt=260, mass_t=82, cg_mac=20)
    ref = scenario.reference
    high = EnvelopePoint(altitude_ft=20500, cas_kt=290, mass_t=42, cg_mac=30)
    kinds = [
        (
            ref,
            "turn_left_30",
            "moderate_turbulence_gust",
            Jam(id="jam", onset_s=10, maneuver="turn_left_30"),
        ),
        (
            corner,
            "turn_right_30",
            "light_turbulence",
            Bias(id="bias", onset_s=10, amplitude_deg=0.5, maneuver="turn_right_30"),
        ),
        (
            high,
            "pitch_doublet_2deg",
            "calm",
            Runaway(id="runaway", onset_s=15, rate_dps=0.5, maneuver="pitch_doublet_2deg"),
        ),
        (
            ref,
            "heading_left_30",
            "light_turbulence",
            Oscillation(
                id="osc",
                onset_s=12,
                amplitude_deg=0.3,
                frequency_hz=0.5,
                maneuver="heading_left_30",
            ),
        ),
        (
            corner,
            "climb_1000ft",
            "moderate_turbulence_gust",
            LossOfEffectiveness(id="loe", onset_s=11, fraction=0.5, maneuver="climb_1000ft"),
        ),
        (high, "roll_doublet_5deg", "moderate_turbulence_gust", None),
        (ref, "speed_plus_15kt", "calm", None),
        (corner, "heading_right_30", "calm", None),
        (ref, "descend_1000ft", "light_turbulence", None),
        (high, "level", "moderate_turbulence_gust", None),
        # a hardover that the health check ends (the rows up to divergence are kept)
        (
            high,
            "level",
            "calm",
            Runaway(id="hardover", onset_s=5, rate_dps=40.0, maneuver="level"),
        ),
    ]
    runs = [make_run(scenario, p, m[mi], d[di], f) for p, mi, di, f in kinds]
    return scenario, runs


def column_digest(name: str, values: np.ndarray) -> str:
    """SHA-256 of the column's name, dtype and bytes (C order)."""
    h = hashlib.sha256()
    h.update(name.encode())
    h.update(str(values.dtype).encode())
    h.update(np.ascontiguousarray(values).tobytes())
    return h.hexdigest()


def fly(scenario, run, with_monitor: bool = True) -> dict:
    """The run's status, rows and per-column digests."""
    monitor = build_detector(scenario.fdd, run.sim.dt_s) if with_monitor else None
    result = simulate(run, monitor=monitor)
    return {
        "status": result.status.value,
        "reason": result.reason,
        "rows": result.n_rows,
        "order": list(result.columns),
        "columns": {k: column_digest(k, v) for k, v in result.columns.items()},
    }


def compute() -> dict:
    scenario, runs = golden_runs()
    out = {r.run_id: fly(scenario, r) for r in runs}
    # and one without the monitor (the plant's own columns only)
    out["no_monitor:" + runs[0].run_id] = fly(scenario, runs[0], with_monitor=False)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help=f"write {GOLDEN}")
    args = parser.parse_args()
    data = compute()
    if args.write:
        GOLDEN.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
        print(f"wrote {GOLDEN} ({len(data)} runs)")
    else:
        old = json.loads(GOLDEN.read_text())
        print("identical" if old == data else "DIFFERENT")


if __name__ == "__main__":
    main()
