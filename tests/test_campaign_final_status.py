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


def test_a_checksum_other_than_the_records_does_not_spare_the_check(tmp_path, monkeypatch):
    # ``trace_checked`` spares reading a compacted trace only for the checksum its
    # record names: any other is no proof, and a damaged part is still found
    monkeypatch.setenv(ENABLE_ENV, "1")
    import pickle

    from fddflight.store import CorruptStore
    from fddflight.store.parts import load_index, parts_dir
    from fddflight.store.records import record_files

    scenario = write_scenario(tmp_path)
    out = tmp_path / "out"
    assert run_campaign(scenario, out, jobs=1, quiet=True, simulate=FakePlant()).all_ok
    (part,) = sorted(parts_dir(out).glob("part-*.parquet"))
    data = bytearray(part.read_bytes())
    entry = next(iter(load_index(out).values()))[0]
    data[entry.range_offset + entry.range_length // 2] ^= 0xFF
    part.write_bytes(bytes(data))
    store = Store.open(out)
    path = next(p for p in record_files(out) if p.stem == entry.run_id)
    record, problem = store.check_record(path, trace_checked="xxh3_128:" + "0" * 32)
    assert record is not None and problem is not None and "checksum" in problem
    record, problem = store.check_record(path, trace_checked=record["trace_checksum"])
    assert problem is None  # the caller vouches for exactly this trace
    bad = store.status().bad
    assert [b.run_id for b in bad] == [entry.run_id]
    again = pickle.loads(pickle.dumps(CorruptStore(out, bad)))
    assert str(again) == str(CorruptStore(out, bad)) and again.bad[0].run_id == entry.run_id


def _flip_run(out, part_name, run_id):
    from fddflight.store.parts import load_index, parts_dir

    (entry,) = [e for e in load_index(out)[run_id] if e.part == part_name]
    path = parts_dir(out) / part_name
    data = bytearray(path.read_bytes())
    data[entry.range_offset + entry.range_length // 2] ^= 0xFF
    path.write_bytes(bytes(data))


def test_regression_an_intact_older_copy_let_compaction_drop_the_only_good_trace(
    tmp_path, monkeypatch
):
    # part A damaged, the run flown into part B; A mended, B damaged, the run flown
    # again: compaction found A intact and removed the new per-run file, but readers take
    # B (the newest), so no intact copy was left. Now it goes into a new part.
    monkeypatch.setenv(ENABLE_ENV, "1")
    from fddflight.evidence.traces import load_traces
    from fddflight.store.parts import load_index, parts_dir

    scenario, out = write_scenario(tmp_path), tmp_path / "out"

    def campaign():
        return run_campaign(scenario, out, jobs=1, quiet=True, simulate=FakePlant())

    assert campaign().all_ok
    (part_a,) = sorted(p.name for p in parts_dir(out).glob("part-*.parquet"))
    rid = sorted(load_index(out))[0]
    intact_a = (parts_dir(out) / part_a).read_bytes()
    _flip_run(out, part_a, rid)
    assert campaign().all_ok  # flown again, into part B
    (part_b,) = {e.part for e in load_index(out)[rid]} - {part_a}
    (parts_dir(out) / part_a).write_bytes(intact_a)
    _flip_run(out, part_b, rid)
    summary = campaign()  # B is what a reader takes: flown again
    assert summary.all_ok and sum(summary.totals.values()) == N_RUNS
    assert len({e.part for e in load_index(out)[rid]}) == 3
    assert Store.open(out).status().complete
    assert not load_traces(out, load_scenario_of(out)).excluded


def load_scenario_of(out):
    from fddflight.evidence.traces import scenario_of_results

    return scenario_of_results(out)
