"""A stage run on its own compacts its search store, as the campaign does after it.

``fddflight tune --clf`` flies C_LF runs into ``clf/`` and ``fddflight worstcase`` into
``worstcase/``; without a campaign around them, each compacts its own store when it is
done. A store another command is using is left alone, in one line: every
``fddflight tune`` holds ``clf/`` shared (any number share its runs), and a compaction
holds a store's lock exclusively, so no reader sees a compaction under it.
"""

from __future__ import annotations

import json
import threading
from pathlib import Path

import pytest
from _campaign_common import write_scenario
from test_tune_support import synthetic_store

from fddflight.campaign.runner import compact_stage_store
from fddflight.cli import main
from fddflight.store.compact import ENABLE_ENV
from fddflight.store.lock import hold, shared
from fddflight.store.parts import parts_dir
from fddflight.store.records import record_files

TUNE = ["--problem", "min_crb", "--maxiter", "3", "--popsize", "4", "--quiet", "--jobs", "1"]


@pytest.fixture(autouse=True)
def _compaction_on(monkeypatch):
    monkeypatch.setenv(ENABLE_ENV, "1")
    monkeypatch.setenv("FDDFLIGHT_FAKE_PLANT", "1")  # the campaign's fake plant, no JSBSim


def _per_run_traces(store: Path) -> list[Path]:
    return sorted((store / "traces").glob("*.parquet"))


def _parts(store: Path) -> list[Path]:
    d = parts_dir(store)
    return sorted(d.glob("part-*.parquet")) if d.is_dir() else []


def _table1(root: Path) -> str:
    return (root / "tuning" / "table1.csv").read_text()


def test_standalone_tune_compacts_its_clf_store_and_reads_it_back(tmp_path, capsys):
    root = tmp_path / "syn"
    synthetic_store(root)
    assert main(["tune", str(root), "--clf", *TUNE]) == 0
    clf = root / "clf"
    runs = [p for p in record_files(clf) if p.stem.startswith("clf-")]
    assert len(runs) >= 2  # the bracket at least
    assert _per_run_traces(clf) == []  # every C_LF trace is in a part now
    assert len(_parts(clf)) == 1
    assert not list((clf / "runs").glob("*.json"))  # and every record in a record part
    first = _table1(root)
    doc = json.loads((root / "tuning" / "min_crb.json").read_text())
    # again: every C_LF run comes from the parts, nothing is flown, the same table
    assert main(["tune", str(root), "--clf", *TUNE]) == 0
    assert _table1(root) == first
    again = json.loads((root / "tuning" / "min_crb.json").read_text())
    assert again["criteria"]["C_LF"] == doc["criteria"]["C_LF"]
    assert _per_run_traces(clf) == [] and len(_parts(clf)) == 1
    assert "not compacted" not in capsys.readouterr().err


def test_a_clf_store_another_tune_is_reading_is_left_alone(tmp_path, capsys, monkeypatch):
    root = tmp_path / "syn"
    synthetic_store(root)
    monkeypatch.setenv(ENABLE_ENV, "0")
    assert main(["tune", str(root), "--clf", *TUNE]) == 0
    monkeypatch.setenv(ENABLE_ENV, "1")
    clf = root / "clf"
    flown = _per_run_traces(clf)
    assert flown
    with shared(clf):  # another ``fddflight tune`` on the same folder, mid-way
        note = compact_stage_store(root, "tune")
        assert note is not None and note.startswith("clf/ not compacted (in use")
        assert _per_run_traces(clf) == flown and _parts(clf) == []
        # a second reader shares the lock with the first
        with shared(clf):
            pass
    assert compact_stage_store(root, "tune") is None  # once it is done: compacted
    assert _per_run_traces(clf) == [] and len(_parts(clf)) == 1


def test_a_reader_waits_for_a_compaction_to_end(tmp_path):
    store = tmp_path / "clf"
    store.mkdir()
    entered = threading.Event()
    order: list[str] = []

    def reader() -> None:
        with shared(store):
            order.append("reader")
            entered.set()

    with hold(store):  # what compact_stores holds while it moves the runs
        t = threading.Thread(target=reader)
        t.start()
        assert not entered.wait(0.3)  # blocked behind the compaction
        order.append("compaction done")
    t.join(5)
    assert order == ["compaction done", "reader"]


def test_standalone_worstcase_compacts_its_store(tmp_path):
    from fddflight.execution.fake import FakePlant
    from fddflight.pipeline import run_pipeline

    path = write_scenario(
        tmp_path,
        stages=["simulate"],
        worstcase={"maxiter": 2, "popsize": 3, "refine": False},
    )
    out = tmp_path / "results"
    assert run_pipeline(path, out_dir=out, jobs=1, quiet=True, simulate=FakePlant()).all_ok
    assert main(["worstcase", str(out), "--jobs", "1", "--quiet"]) == 0
    wc = out / "worstcase"
    assert record_files(wc)
    assert _per_run_traces(wc) == [] and len(_parts(wc)) == 1
    table2 = (wc / "table2.csv").read_text()
    # a rerun reads every point back from the parts: the same Table 2
    assert main(["worstcase", str(out), "--jobs", "1", "--quiet"]) == 0
    assert (wc / "table2.csv").read_text() == table2
    assert _per_run_traces(wc) == [] and len(_parts(wc)) == 1


def test_the_campaign_notes_a_search_store_it_left_alone(tmp_path, monkeypatch):
    from fddflight.campaign import runner
    from fddflight.execution.context import campaign_context
    from fddflight.store.background import BackgroundCompaction

    root = tmp_path / "syn"
    synthetic_store(root)
    monkeypatch.setenv(ENABLE_ENV, "0")
    assert main(["tune", str(root), "--clf", *TUNE]) == 0
    out: dict[str, str] = {}
    with shared(root / "clf"):  # a standalone tune beside the campaign
        runner._settled(BackgroundCompaction(root, ["clf"], context=campaign_context()), out)
    assert out["compaction"].startswith("clf/ not compacted (in use by another fddflight")
    assert not out["compaction"].startswith("failed")  # a note: the campaign exits 0
    assert _per_run_traces(root / "clf")


def test_a_full_disk_in_a_standalone_compaction_exits_3_and_loses_nothing(
    tmp_path, capsys, monkeypatch
):
    import errno

    import fddflight.store.compact as compact_mod

    root = tmp_path / "syn"
    synthetic_store(root)
    real = compact_mod.write_part

    def full(sink, layout, sources):
        raise OSError(errno.ENOSPC, "No space left on device", str(sink.name))

    monkeypatch.setattr(compact_mod, "write_part", full)
    assert main(["tune", str(root), "--clf", *TUNE]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "fddflight: error:" in err[0], err
    clf = root / "clf"
    flown = _per_run_traces(clf)
    assert flown and _parts(clf) == []  # every run kept in its per-run file
    assert not [p for p in clf.rglob("*.tmp")]  # and nothing half-written
    table1 = _table1(root)  # the tuning itself was written before the compaction
    monkeypatch.setattr(compact_mod, "write_part", real)
    assert main(["tune", str(root), "--clf", *TUNE]) == 0  # the rerun compacts them
    assert _per_run_traces(clf) == [] and len(_parts(clf)) == 1
    assert _table1(root) == table1


def test_regression_a_skipped_store_hid_an_earlier_compaction_failure(tmp_path):
    """A later compaction's skip note replaced an earlier one's failure: the campaign
    then exited 0 and the failure was never shown."""
    from fddflight.campaign import runner
    from fddflight.store.compact import CompactResult

    class Done:
        def __init__(self, result=None, error=None):
            self.result, self.error = result, error

        def wait(self):
            if self.error is not None:
                raise self.error
            return self.result

    out: dict[str, str] = {}
    runner._settled(Done(error=ValueError("part-00002 unreadable")), out)
    runner._settled(Done(CompactResult(skipped=["clf"])), out)
    runner._settled(Done(CompactResult(skipped=["clf"])), out)  # the same note once
    assert out["compaction"].startswith("failed (ValueError: part-00002 unreadable)")
    assert out["compaction"].count("clf/ not compacted") == 1
    out2: dict[str, str] = {}
    runner._settled(Done(CompactResult(skipped=["worstcase"])), out2)
    runner._settled(Done(error=ValueError("no such part")), out2)
    assert out2["compaction"].startswith("failed (")  # a failure first, whatever came before
    assert "worstcase/ not compacted" in out2["compaction"]


def test_regression_tune_took_the_clf_lock_before_checking_its_inputs(tmp_path, capsys):
    """``run_tuning`` created ``<dir>/clf/.lock`` before anything was checked: a wrong
    folder was left with one, and a tuning without C_LF with an empty ``clf/``."""
    from fddflight.tune.run import run_tuning

    missing = tmp_path / "no-results-here"
    with pytest.raises(Exception, match="no-results-here"):
        run_tuning(missing)
    assert not missing.exists()
    assert main(["tune", str(missing), *TUNE]) == 2
    assert "no-results-here" in capsys.readouterr().err and not missing.exists()
    root = tmp_path / "syn"
    synthetic_store(root)
    assert main(["tune", str(root), *TUNE]) == 0  # min_crb: no C_LF
    assert not (root / "clf").exists()


def test_a_failed_standalone_compaction_is_one_line_after_the_results(
    tmp_path, capsys, monkeypatch
):
    from fddflight.campaign import runner

    root = tmp_path / "syn"
    synthetic_store(root)

    def broken(root, stage):
        raise ValueError(f"{root}/clf/trace_parts/part-00001-0001.parquet: bad footer\nmore")

    monkeypatch.setattr(runner, "compact_stage_store", broken)
    args = [a for a in TUNE if a != "--quiet"]
    assert main(["tune", str(root), *args]) == 1
    out, err = capsys.readouterr()
    assert "min_crb" in out and (root / "tuning" / "table1.csv").is_file()  # shown first
    lines = [ln for ln in err.splitlines() if "not compacted" in ln]
    assert lines == [
        f"fddflight tune: its store was not compacted (ValueError: {root}/clf/trace_parts/"
        "part-00001-0001.parquet: bad footer)"  # the first line, as the campaign's note
    ]
