"""The campaign's final status after its compaction (``campaign.runner``).

The status does not read again the traces the compaction has just checked and copied
(``CompactResult.verified``); every other trace it checks, so a trace damaged before
the compaction (which leaves it out of every part) is still named, never counted ok.
"""

from __future__ import annotations

from _campaign_common import N_RUNS, write_scenario

from fddflight.campaign.runner import run_campaign
from fddflight.execution.fake import FakePlant
from fddflight.store import Store
from fddflight.store.compact import ENABLE_ENV


def _damage_one_trace_then_compact(monkeypatch, damaged: list[str]) -> None:
    real = Store.compact

    def compact(self):
        victim = sorted((self.root / "traces").glob("*.parquet"))[0]
        data = bytearray(victim.read_bytes())
        data[len(data) // 2] ^= 0xFF  # one flipped byte, the size kept
        victim.write_bytes(bytes(data))
        damaged.append(victim.stem)
        return real(self)

    monkeypatch.setattr(Store, "compact", compact)


def test_a_trace_damaged_before_the_compaction_is_named_by_the_final_status(tmp_path, monkeypatch):
    monkeypatch.setenv(ENABLE_ENV, "1")
    damaged: list[str] = []
    _damage_one_trace_then_compact(monkeypatch, damaged)
    scenario = write_scenario(tmp_path)
    summary = run_campaign(scenario, tmp_path / "out", jobs=1, quiet=True, simulate=FakePlant())
    assert len(damaged) == 1
    assert not summary.all_ok
    assert sum(summary.totals.values()) == N_RUNS - 1  # counted: the intact runs only
    status = Store.open(tmp_path / "out").status()  # a later status agrees
    assert [b.run_id for b in status.bad] == damaged


def test_the_final_status_reads_no_trace_the_compaction_checked(tmp_path, monkeypatch):
    monkeypatch.setenv(ENABLE_ENV, "1")
    from fddflight.store import parts

    reads: list[str] = []
    real = parts.compacted_problem

    def counting(store_dir, run_id, record, scan=None):
        reads.append(run_id)
        return real(store_dir, run_id, record, scan)

    monkeypatch.setattr("fddflight.store.store.compacted_problem", counting)
    scenario = write_scenario(tmp_path)
    summary = run_campaign(scenario, tmp_path / "out", jobs=1, quiet=True, simulate=FakePlant())
    assert summary.all_ok and sum(summary.totals.values()) == N_RUNS
    assert reads == []  # every run was compacted (and checked) by this campaign
    assert Store.open(tmp_path / "out").status().complete  # a status of its own reads all
    assert sorted(reads) == sorted(Store.open(tmp_path / "out").expected_run_ids())


def test_a_trace_changed_while_compaction_removed_it_is_named_by_the_final_status(
    tmp_path, monkeypatch
):
    # compaction removes a per-run file only when it is unchanged since it was checked
    # (``remove_unchanged``): one changed in between stays, and is checked again
    monkeypatch.setenv(ENABLE_ENV, "1")
    from fddflight.store import compact as compact_module

    real = compact_module._remove_sources
    changed: list[str] = []

    def remove_sources(store_dir, entries):
        entries = list(entries)
        if entries and not changed:
            trace = store_dir / "traces" / f"{entries[0].run_id}.parquet"
            data = bytearray(trace.read_bytes())
            data[len(data) // 2] ^= 0xFF
            trace.write_bytes(bytes(data))
            changed.append(entries[0].run_id)
        return real(store_dir, entries)

    monkeypatch.setattr(compact_module, "_remove_sources", remove_sources)
    scenario = write_scenario(tmp_path)
    summary = run_campaign(scenario, tmp_path / "out", jobs=1, quiet=True, simulate=FakePlant())
    assert len(changed) == 1 and (tmp_path / "out" / "traces" / f"{changed[0]}.parquet").exists()
    assert not summary.all_ok and sum(summary.totals.values()) == N_RUNS - 1
