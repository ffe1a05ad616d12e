"""Silent corruption: 64 random bytes in a trace, size kept, in a data page or the footer.

Each case asserts that every reader refuses the damaged trace naming the run (id and
flight condition), that ``campaign status`` and ``campaign verify`` say so and exit 1,
and that a rerun re-simulates exactly that run, after which the store is byte-identical
to the undamaged one (nothing lost, nothing half-written).
"""

from __future__ import annotations

import shutil

import numpy as np
import pyarrow.parquet as pq
import pytest
import xxhash
from _campaign_common import temp_files, trace_bytes, write_scenario

from fddflight.campaign.runner import run_campaign
from fddflight.cli import main
from fddflight.execution.fake import FakePlant
from fddflight.store import (
    CHECKSUM_KEY,
    CorruptStore,
    Store,
    TraceCorrupt,
    parse_record,
    read_columns,
    read_trace,
    record_path,
    write_trace,
)
from fddflight.store.traces import trace_path

#: these tests read, damage or glob per-run trace files: compaction off (conftest)
PER_RUN_TRACE_FILES = True


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory):
    return write_scenario(tmp_path_factory.mktemp("scenario"))


@pytest.fixture(scope="module")
def pristine(tmp_path_factory, scenario_file):
    out = tmp_path_factory.mktemp("pristine") / "store"
    summary = run_campaign(scenario_file, out, jobs=2, quiet=True, simulate=FakePlant())
    assert summary.exit_code() == 0
    return out


def _fault_run(store_dir):
    """The first fault run's id and record (fault runs have the richest condition)."""
    rid = next(p.stem for p in sorted((store_dir / "runs").glob("f-*.json")))
    return rid, parse_record(record_path(store_dir, rid))


def _scribble(path, offset, seed=0):
    """Overwrite 64 bytes at ``offset`` with random bytes; the size is unchanged."""
    data = bytearray(path.read_bytes())
    size = len(data)
    new = np.random.default_rng(seed).bytes(64)
    assert new != bytes(data[offset : offset + 64])
    data[offset : offset + 64] = new
    path.write_bytes(bytes(data))
    assert path.stat().st_size == size


def _data_page_offset(path, column):
    rg = pq.read_metadata(path).row_group(0)
    chunk = next(
        rg.column(i) for i in range(rg.num_columns) if rg.column(i).path_in_schema == column
    )
    return chunk.data_page_offset + chunk.total_compressed_size // 2 - 32


def _footer_offset(path):
    # file = ... footer (thrift) + 4-byte footer length + "PAR1": scribble inside the footer
    size = path.stat().st_size
    footer_len = int.from_bytes(path.read_bytes()[size - 8 : size - 4], "little")
    assert footer_len > 200
    return size - 8 - footer_len // 2


CORRUPTIONS = {
    "y_deg data page": lambda p: _data_page_offset(p, "y_deg"),
    "footer": _footer_offset,
}


def test_record_holds_the_checksum_of_the_written_bytes(pristine):
    for path in sorted((pristine / "runs").glob("*.json")):
        rec = parse_record(path)
        trace = pristine / rec["trace_file"]
        expected = xxhash.xxh3_128(trace.read_bytes()).hexdigest()
        assert rec[CHECKSUM_KEY] == f"xxh3_128:{expected}"
        assert rec["trace_bytes"] == trace.stat().st_size


def test_page_checksums_alone_catch_a_damaged_page(tmp_path):
    """A trace without a record (no checksum to compare) is still refused: page CRCs."""
    n = 2000
    cols = {"t_s": np.arange(n) / 120.0, "y_deg": np.random.default_rng(1).standard_normal(n)}
    written = write_trace(tmp_path, "r1", cols)
    assert written.checksum == f"xxh3_128:{xxhash.xxh3_128(written.path.read_bytes()).hexdigest()}"
    _scribble(written.path, _data_page_offset(written.path, "y_deg"))
    with pytest.raises(TraceCorrupt, match=r"run r1 .*does not parse.*(CRC|checksum)"):
        read_trace(tmp_path, "r1")


@pytest.mark.parametrize("where", sorted(CORRUPTIONS))
def test_size_preserving_corruption_is_named_and_redone(
    tmp_path, where, pristine, scenario_file, capsys
):
    store_dir = tmp_path / "store"
    shutil.copytree(pristine, store_dir)
    rid, rec = _fault_run(store_dir)
    path = trace_path(store_dir, rid)
    _scribble(path, CORRUPTIONS[where](path))
    altitude = f"{rec['altitude_ft']:.0f}"  # as scenario.naming.run_name prints it
    needles = (
        f"run {rid} (",  # the run's one name (scenario.naming.run_name)
        f"{altitude} ft",
        " kt ",
        "%MAC",
        "jam",
        "calm",
        "checksum",
    )

    # the one reader: refused, named
    (cols,) = read_columns(store_dir, [rid], ["y_deg"])
    assert isinstance(cols, str) and all(n in cols for n in needles), cols
    with pytest.raises(TraceCorrupt) as err:
        read_trace(store_dir, rid)
    assert all(n in str(err.value) for n in needles)
    # worst case refuses the store, tuning and report exclude the run, naming it
    with pytest.raises(CorruptStore, match=rid):
        Store.open(store_dir).require_intact([rid])
    from fddflight.evidence import load_traces
    from fddflight.report.data import load_results

    loaded = load_traces(store_dir)
    (excluded,) = loaded.excluded
    assert excluded.run_id == rid and "checksum" in excluded.reason
    assert rid not in loaded.trace_set.run_ids
    skipped = [e.text() for e in load_results(store_dir).traces().excluded]
    assert len(skipped) == 1 and rid in skipped[0] and "checksum" in skipped[0]

    # status and verify name it and exit 1; nothing else is reported damaged
    capsys.readouterr()
    assert main(["campaign", "status", str(store_dir)]) == 1
    out = capsys.readouterr().out
    assert "1 damaged run(s)" in out and all(n in out for n in needles), out
    assert "complete: no" in out
    assert main(["campaign", "verify", str(store_dir)]) == 1
    out = capsys.readouterr().out
    assert "9 intact, 1 damaged" in out and rid in out

    # a rerun re-simulates exactly that run; the store is then the pristine one
    summary = run_campaign(scenario_file, store_dir, jobs=2, quiet=True, simulate=FakePlant())
    assert summary.exit_code() == 0
    assert summary.skipped == 9 and summary.execution.done == 1
    assert len(summary.redone) == 1 and rid in summary.redone[0]
    assert trace_bytes(store_dir) == trace_bytes(pristine)
    assert main(["campaign", "verify", str(store_dir)]) == 0
    assert main(["campaign", "status", str(store_dir)]) == 0
    assert not temp_files(store_dir)


def test_unparsable_record_is_named_by_its_traces_condition(tmp_path, pristine, capsys):
    store_dir = tmp_path / "store"
    shutil.copytree(pristine, store_dir)
    rid, rec = _fault_run(store_dir)
    record_path(store_dir, rid).write_text('{"run_id": "cut sh')
    assert main(["campaign", "status", str(store_dir)]) == 1
    out = capsys.readouterr().out
    assert f"run {rid} (jam, calm, " in out  # named by its trace (scenario.naming.run_name)
    assert "record does not parse" in out


def test_tune_and_report_exit_1_naming_a_damaged_run(tmp_path, capsys, monkeypatch):
    from test_tune_support import synthetic_store

    import fddflight.report.html as report_html

    root = tmp_path / "syn"
    synthetic_store(root)
    rid, rec = _fault_run(root)
    path = trace_path(root, rid)
    _scribble(path, _data_page_offset(path, "y_deg"))
    # the report (built once, before tuning: fewer etas to draw), then its exit codes
    out = report_html.build_report(root)
    (excluded,) = out.excluded
    assert rid in excluded and "checksum" in excluded
    monkeypatch.setattr(report_html, "build_report", lambda *a, **k: out)
    assert main(["report", str(root)]) == 1
    err = capsys.readouterr().err
    assert "1 run(s) left out of the criteria" in err and rid in err and "checksum" in err
    assert main(["report", str(root), "--allow-excluded"]) == 0
    capsys.readouterr()
    tune = ["tune", str(root), "--problem", "min_crb", "--maxiter", "3", "--popsize", "4"]
    assert main([*tune, "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "1 run(s) excluded" in err and f"{rid}: unreadable: trace of run {rid} (" in err
    assert f"({rec['fault_id']}, {rec['disturbance_id']}, " in err and "checksum" in err
    assert main([*tune, "--quiet", "--allow-excluded"]) == 0
    assert rid in capsys.readouterr().err  # still listed


def test_report_stops_on_a_full_disk(tmp_path, monkeypatch, capsys):
    """A figure that cannot be written stops the report (exit 3), not a 'not drawn' note."""
    import errno
    import os

    from test_tune_support import synthetic_store

    import fddflight.store._atomic as atomic

    root = tmp_path / "syn"
    synthetic_store(root)

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(atomic, "open", full, raising=False)
    monkeypatch.setattr(atomic.os, "replace", full)
    assert main(["report", str(root)]) == 3
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith(f"fddflight: error: {root}") and "no space left on device" in line
    assert not list(root.rglob(".*.tmp"))
