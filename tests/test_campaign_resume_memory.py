"""A resumed campaign holds one copy of the store's records at a time, not two: the
records of the resume scan are let go before the final count parses them again (at
about 8 KB a record, the parent's peak at 10^6 runs; docs/scale.md)."""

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
    one_copy = _peak(store.status)  # every record parsed once, held in memory
    resume = _peak(lambda: run_campaign(scenario, out, jobs=1, quiet=True, simulate=plant))
    assert one_copy > 300 * 4000  # the records dominate: several KB each
    assert resume < 1.4 * one_copy, (resume, one_copy)
