"""What the docs say agrees with what the code does (doc drift, issue 12).

- docs/store.md's trace metadata keys are exactly the keys a campaign trace has
  (``sim run`` traces: tests/test_sim_cli.py, same list);
- the CI batch's time is one figure wherever it is given;
- "store key" is one value: ``scenario check`` and ``campaign status`` print the same.
"""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import pytest
from _campaign_common import write_scenario
from test_sim_cli import documented_trace_metadata_keys

from fddflight.cli import main
from fddflight.execution.fake import FakePlant
from fddflight.pipeline import run_pipeline as run_campaign
from fddflight.store import trace_metadata

#: these tests read, damage or glob per-run trace files: compaction off (conftest)
PER_RUN_TRACE_FILES = True

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def campaign(tmp_path_factory) -> tuple[Path, Path]:
    d = tmp_path_factory.mktemp("drift")
    path = write_scenario(d)
    summary = run_campaign(path, d / "res", jobs=1, quiet=True, simulate=FakePlant())
    assert summary.exit_code() == 0
    return path, d / "res"


def _cli(*args: str) -> str:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        main(list(args))
    return out.getvalue()


def test_campaign_trace_metadata_keys_are_the_documented_ones(campaign) -> None:
    _, root = campaign
    documented = {k.removeprefix("fddflight.") for k in documented_trace_metadata_keys()}
    documented -= {"stop"}  # search runs only (tests/test_early_stop.py)
    traces = sorted((root / "traces").glob("*.parquet"))
    assert traces
    for trace in traces:
        assert set(trace_metadata(trace)) == documented, trace.name


def test_one_store_key(campaign) -> None:
    path, root = campaign
    checked = re.search(r"\(store key ([0-9a-f]{12})\)", _cli("scenario", "check", str(path)))
    status = re.search(r"\(store key ([0-9a-f]{12})\)", _cli("campaign", "status", str(root)))
    assert checked and status and checked.group(1) == status.group(1)


def test_ci_batch_time_is_one_figure() -> None:
    places = {
        "README.md": ROOT / "README.md",
        "docs/ci.md": ROOT / "docs" / "ci.md",
        "campaigns/ci.yaml": ROOT / "campaigns" / "ci.yaml",
    }
    figures = {}
    for name, path in places.items():
        text = " ".join(path.read_text().split())  # line breaks inside a sentence
        found = set(re.findall(r"(\d+(?:\.\d+)?) s on 2 cores", text))
        assert found, f"{name} gives no CI batch time"
        figures[name] = found
    assert len(set().union(*figures.values())) == 1, figures
