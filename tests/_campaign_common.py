"""Shared helpers of the store and campaign tests (a small scenario, store comparison)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pandas as pd

from fddflight.store import NONDETERMINISTIC_COLUMNS

#: a small campaign: 2 LHS points x 2 maneuvers x 2 disturbances + 2 points x 1 fault
#: x 1 disturbance = 10 runs of 2 s at dt 0.05 (40 rows each)
SCENARIO: dict[str, Any] = {
    "name": "mini",
    "seed": 7,
    "aircraft": "fdd737",
    "reference": {"altitude_ft": 17750, "cas_kt": 275, "mass_t": 62, "cg_mac": 25},
    "envelope": {
        "altitude_ft": [15000, 20500],
        "cas_kt": [260, 290],
        "mass_t": [42, 82],
        "cg_mac": [20, 30],
    },
    "sampling": {"plan": "lhs", "n": 2},
    "sim": {"duration_s": 2.0, "dt_s": 0.05},
    "maneuvers": [
        {"id": "level", "kind": "level"},
        {"id": "turn_left_30", "kind": "turn", "bank_deg": 30, "direction": "left", "start_s": 0.5},
    ],
    "disturbances": [{"id": "calm"}, {"id": "noisy", "sensor_noise_deg": 0.05}],
    "faults": [
        {
            "id": "jam",
            "kind": "jam",
            "onset_s": 0.5,
            "maneuver": "turn_left_30",
            "disturbances": ["calm"],
        }
    ],
    "fdd": {
        "residual": {"kind": "actuator_first_order", "a_1ps": 10},
        "evaluation": {"alpha": 1, "beta": 0.5, "gamma_1ps": 0.1},
        "threshold": 0.05,
    },
    "requirements": {"t_d_s": 1.0, "detection_time_s": 1.0},
}
N_RUNS = 10


def write_scenario(directory: Path, name: str = "mini.yaml", **overrides: Any) -> Path:
    """The scenario (with top-level overrides) as a file; JSON is valid YAML."""
    data = {**SCENARIO, **overrides}
    path = Path(directory) / name
    path.write_text(json.dumps(data, indent=1))
    return path


def uncompacted_campaign(scenario: Path, out: Path) -> Path:
    """The fake-plant campaign of ``scenario`` flown into ``out`` with compaction off: the
    per-run files that the compaction tests compare with."""
    import os

    from fddflight.campaign.runner import run_campaign
    from fddflight.execution.fake import FakePlant
    from fddflight.store.compact import ENABLE_ENV

    os.environ[ENABLE_ENV] = "0"
    try:
        assert run_campaign(scenario, out, jobs=1, quiet=True, simulate=FakePlant()).all_ok
    finally:
        os.environ.pop(ENABLE_ENV)
    return out


def runs_frame(store_dir: Path) -> pd.DataFrame:
    """runs.parquet without the columns that differ between executions."""
    df = pd.read_parquet(Path(store_dir) / "runs.parquet")
    return (
        df.drop(columns=list(NONDETERMINISTIC_COLUMNS)).sort_values("run_id").reset_index(drop=True)
    )


def trace_bytes(store_dir: Path) -> dict[str, bytes]:
    """Every trace file's bytes (per-run files, compacted parts and their index) by path."""
    root = Path(store_dir)
    files = sorted((root / "traces").glob("*.parquet")) + sorted(
        p for p in (root / "trace_parts").rglob("*.parquet") if not p.name.startswith(".")
    )
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in files}


def temp_files(store_dir: Path) -> list[Path]:
    return [p for p in Path(store_dir).rglob(".*.tmp")]


def assert_same_store(a: Path, b: Path) -> None:
    """Same runs.parquet rows (minus wall time/worker/time) and byte-identical traces."""
    pd.testing.assert_frame_equal(runs_frame(a), runs_frame(b))
    ta, tb = trace_bytes(a), trace_bytes(b)
    assert ta and sorted(ta) == sorted(tb)
    for name in ta:
        assert ta[name] == tb[name], f"trace {name} differs"


def probe_stage(ctx: Any) -> str:
    """A later stage for the stage-hook test: sees the finished simulation and the store."""
    return f"saw {ctx.simulation.totals.get('ok', 0)} ok runs in {ctx.store.root.name}"


def default_sigint() -> None:
    """``preexec_fn`` of a CLI started to be sent Ctrl-C: SIGINT as a terminal gives it.

    A shell without job control starts a background command with SIGINT ignored, and
    every child inherits that (``.ci/run &``: the CLI then never saw the test's Ctrl-C
    and ran to its end, exit 0); the CLI rightly keeps an ignored SIGINT ignored.
    """
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)
