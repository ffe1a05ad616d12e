"""The plant's numbers are frozen: a speed-up of the step loop must not change a bit.

Flies the runs of ``tests/golden_traces.py`` (every maneuver kind, disturbance and
fault kind, a diverged run, with and without the online detector) and compares each
trace column's SHA-256 (name, dtype, bytes), the column order, the row count and the
status with ``tests/data/golden_traces.json``, written by the code before the speed
work (main at 77b112b). A change that means to alter the numbers (a new jsbsim
version, a different control law) rewrites it with ``python tests/golden_traces.py
--write`` and says so; a speed-up never does.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import golden_traces  # noqa: E402

GOLDEN = json.loads(golden_traces.GOLDEN.read_text())


@pytest.fixture(scope="module")
def flown() -> dict:
    return golden_traces.compute()


def test_the_golden_runs_cover_every_kind() -> None:
    scenario, runs = golden_traces.golden_runs()
    assert {r.maneuver.kind for r in runs} == {m.kind for m in scenario.maneuvers} | {
        "heading_change"
    }
    assert {r.fault.kind for r in runs if r.fault} == {
        "jam",
        "bias",
        "runaway",
        "oscillation",
        "loss_of_effectiveness",
    }
    assert {r.disturbance.id for r in runs} == {d.id for d in scenario.disturbances}
    assert {v["status"] for v in GOLDEN.values()} == {"ok", "diverged"}


@pytest.mark.parametrize("key", sorted(GOLDEN))
def test_trace_is_bit_identical_to_the_golden_one(flown: dict, key: str) -> None:
    want, got = GOLDEN[key], flown[key]
    assert (got["status"], got["reason"], got["rows"]) == (
        want["status"],
        want["reason"],
        want["rows"],
    )
    assert got["order"] == want["order"]
    changed = sorted(k for k in want["columns"] if got["columns"].get(k) != want["columns"][k])
    assert not changed, f"{key}: columns differ from the golden trace: {changed}"
