"""A campaign's scans of its store keep counts, not records: the resume scan and the
final status hold a chunk of parsed records at a time (``Store.checked``), not every
record (about 8 KB each parsed: 8-10 GB at 10^6 runs; docs/scale.md). Before, a
resume held two copies of every record, then one."""

from __future__ import annotations

import tracemalloc

from _campaign_common import write_scenario

from fddflight.campaign.runner import run_campaign
from fddflight.execution.fake import FakePlant
from fddflight.store import Store


def _peak(fn) -> int:
    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_resume_peak_is_one_copy_of_the_records(tmp_path):
    # 60 LHS points x (4 fault-free + 1 jam) = 300 runs of 40 rows
    scenario = write_scenario(tmp_path, sampling={"plan": "lhs", "n": 60})
    out = tmp_path / "s"
    plant = FakePlant()
    first = run_campaign(scenario, out, jobs=2, quiet=True, simulate=plant)
    assert first.exit_code() == 0 and first.expected == 300
    store = Store.open(out)
    one_copy = _peak(store.verify)  # every record parsed once, held in memory
    assert one_copy > 300 * 4000  # the records dominate: several KB each
    assert store.status().counts["ok"] == 300
    resume = _peak(lambda: run_campaign(scenario, out, jobs=1, quiet=True, simulate=plant))
    assert resume < 1.4 * one_copy, (resume, one_copy)


def test_regression_status_held_every_record(tmp_path, monkeypatch):
    # a chunk of records at a time: the peak of a status over 300 records with a
    # 50-record chunk stays far below one copy of the records (per-run trace files:
    # checking a compacted trace reads its part, a peak of its own)
    monkeypatch.setattr("fddflight.store.store.SCAN_CHUNK", 50)
    monkeypatch.setenv("FDDFLIGHT_COMPACT", "0")
    scenario = write_scenario(tmp_path, sampling={"plan": "lhs", "n": 60})
    out = tmp_path / "s"
    assert run_campaign(scenario, out, jobs=2, quiet=True, simulate=FakePlant()).exit_code() == 0
    store = Store.open(out)
    one_copy = _peak(store.verify)
    status = _peak(store.status)
    finished = _peak(store.finished)
    assert store.status().counts["ok"] == 300 and len(store.finished()) == 300
    assert status < 0.4 * one_copy, (status, one_copy)
    assert finished < 0.4 * one_copy, (finished, one_copy)
