"""Injected environment faults: a full disk, an unreachable scheduler, a bad --out,
Ctrl-C at start-up, two campaigns started at once.

Each asserts the one-line message, the exit code, and that nothing is lost or
half-written. A full disk is a real small tmpfs where this process may mount one
(root on Linux), and an injected ``OSError(ENOSPC)`` otherwise (and for the writes a
tmpfs cannot aim at: ``runs.parquet``, a later stage).
"""

from __future__ import annotations

import errno
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
from _campaign_common import default_sigint, temp_files, trace_bytes, write_scenario

from fddflight import pipeline
from fddflight.cli import EXIT_DISK, main
from fddflight.store import DiskFull, Store, StoreError, StoreInUse, _atomic, atomic_write_bytes

#: these tests read, damage or glob per-run trace files: compaction off (conftest)
PER_RUN_TRACE_FILES = True

CLI = [sys.executable, "-m", "fddflight"]
FAKE_ENV = {**os.environ, "FDDFLIGHT_FAKE_PLANT": "{}", "FDDFLIGHT_COMPACT": "0"}
#: the mini scenario with 15 s runs at 120 Hz: about 0.17 MB per trace, 10 runs
LONG_SIM = {"duration_s": 15.0, "dt_s": 1 / 120}


def _cli(args, cwd, env=FAKE_ENV, timeout=120):
    return subprocess.run(
        CLI + [str(a) for a in args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def _one_line(text: str) -> str:
    lines = [ln for ln in text.splitlines() if ln.strip()]
    assert len(lines) == 1, f"expected one line, got {len(lines)}:\n{text}"
    assert "Traceback" not in text
    return lines[0]


def _all_intact(store_dir: Path) -> dict[str, dict]:
    """Every record parses and its trace matches its checksum; no temp file anywhere."""
    ver = Store(store_dir, {}).verify()
    assert not ver.bad, [b.describe() for b in ver.bad]
    assert not temp_files(store_dir)
    return ver.records


# --------------------------------------------------------------------------- full disk


def test_full_disk_mid_campaign_stops_at_once_then_resumes(tmp_path, tmpfs):
    scenario = write_scenario(tmp_path, sim=LONG_SIM)
    disk = tmpfs("disk", "600k")  # room for about 3 of the 10 traces
    out = disk / "store"
    res = _cli(["campaign", "run", scenario, "--out", out, "--jobs", 2, "--quiet"], tmp_path)
    assert res.returncode == EXIT_DISK, res.stderr
    assert res.stdout == ""  # --quiet: nothing on stdout, the one line on stderr
    line = _one_line(res.stderr)
    # the trace that does not fit, or (rarely) the record after the last trace that did
    assert line.startswith(
        (f"fddflight: error: {out / 'traces'}:", f"fddflight: error: {out / 'runs'}:")
    )
    assert "no space left on device writing " in line
    assert "needs about" in line and "MB free" in line and "rerun" in line
    kept = _all_intact(out)
    assert 0 < len(kept) < 10
    # no run was recorded as failed because of the disk: the campaign stopped at once
    assert {r["status"] for r in kept.values()} == {"ok"}
    before = trace_bytes(out)

    subprocess.run(["mount", "-o", "remount,size=20m", str(disk)], check=True)
    res = _cli(["campaign", "run", scenario, "--out", out, "--jobs", 2, "--quiet"], tmp_path)
    assert res.returncode == 0, res.stderr
    assert len(_all_intact(out)) == 10
    after = trace_bytes(out)
    assert {k: after[k] for k in before} == before  # finished runs kept, not redone


def test_regression_a_full_disk_left_a_killed_workers_temporary_file(tmp_path, monkeypatch):
    """CI saw it once: the disk filled while a second worker was writing its trace; the
    executor killed that worker and the campaign stopped with its temporary file left
    (only the rerun removed it). The campaign now removes a dead writer's files first."""
    from fddflight.campaign import runner
    from fddflight.store._atomic import temp_path

    scenario = write_scenario(tmp_path)
    out = tmp_path / "store"
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True
    )
    dead_pid = int(dead.stdout)

    def killed_mid_write(*args, **kwargs):
        (out / "traces").mkdir(parents=True, exist_ok=True)
        leftover = temp_path(out / "traces" / "run.parquet")
        name = leftover.name.replace(f".{os.getpid()}.", f".{dead_pid}.")
        (out / "traces" / name).write_bytes(b"half a trace")  # the killed worker's write
        raise DiskFull(str(out / "traces"), what=" writing run.parquet")

    monkeypatch.setattr(runner, "execute", killed_mid_write)
    with pytest.raises(DiskFull):
        runner.run_campaign(scenario, out, jobs=1, quiet=True)
    assert temp_files(out) == []


def test_regression_a_full_disk_in_a_search_batch_left_a_temporary_file(tmp_path, monkeypatch):
    """The same for the search stages' run_batch (worst case, C_LF, Monte Carlo)."""
    from fddflight.execution import batch
    from fddflight.execution.expand import expand
    from fddflight.scenario import load_scenario
    from fddflight.store._atomic import temp_path

    scenario = load_scenario(write_scenario(tmp_path))
    out = tmp_path / "wc"
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True
    )

    def killed_mid_write(*args, **kwargs):
        name = temp_path(out / "runs" / "x.json").name.replace(
            f".{os.getpid()}.", f".{int(dead.stdout)}."
        )
        (out / "runs" / name).write_bytes(b"{")  # the killed worker's record write
        raise DiskFull(str(out / "runs"), what=" writing x.json")

    monkeypatch.setattr(batch, "execute", killed_mid_write)
    with pytest.raises(DiskFull):
        batch.run_batch(expand(scenario)[:2], scenario.fdd, out, 1)
    assert temp_files(out) == []


def test_full_disk_before_start_leaves_nothing(tmp_path, tmpfs):
    scenario = write_scenario(tmp_path)
    disk = tmpfs("disk", "256k")
    with pytest.raises(OSError) as full:  # fill it
        with open(disk / "filler", "wb") as f:
            while True:
                f.write(b"\0" * 65536)
                f.flush()
    assert full.value.errno == errno.ENOSPC
    out = disk / "results" / "store"
    res = _cli(["campaign", "run", scenario, "--out", out, "--quiet"], tmp_path)
    assert res.returncode == EXIT_DISK, res.stderr
    line = _one_line(res.stderr)
    assert "no space left on device" in line and str(disk) in line
    assert sorted(p.name for p in disk.iterdir()) == ["filler"]  # nothing left behind


def _enospc(*args, **kwargs):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def test_atomic_write_on_a_full_disk_keeps_the_old_file(tmp_path, monkeypatch):
    """What every tuning, worst-case and report file goes through."""
    path = tmp_path / "tuning" / "table1.md"
    path.parent.mkdir()
    atomic_write_bytes(path, b"old table")
    monkeypatch.setattr(_atomic, "open", _enospc, raising=False)
    with pytest.raises(DiskFull) as err:
        atomic_write_bytes(path, b"new table" * 1000)
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith(f"{path.parent}: no space left on device")
    assert "writing table1.md" in msg and "needs about 0.0 MB free" in msg
    assert err.value.stop_execution
    assert path.read_bytes() == b"old table"
    assert [p.name for p in path.parent.iterdir()] == ["table1.md"]


def test_full_disk_in_consolidation_one_line(tmp_path, monkeypatch, capsys):
    """Room for the traces but not for runs.parquet: campaign run and status, --quiet."""
    scenario = write_scenario(tmp_path)
    out = tmp_path / "store"
    monkeypatch.setenv("FDDFLIGHT_FAKE_PLANT", "{}")
    assert main(["campaign", "run", str(scenario), "--out", str(out), "--quiet"]) == 0
    old = (out / "runs.parquet").read_bytes()
    import fddflight.store.records as records

    monkeypatch.setattr(records.pq, "ParquetWriter", _enospc)
    capsys.readouterr()
    assert main(["campaign", "run", str(scenario), "--out", str(out), "--quiet"]) == EXIT_DISK
    assert main(["campaign", "status", str(out)]) == EXIT_DISK
    cap = capsys.readouterr()
    assert cap.out == ""
    lines = cap.err.splitlines()
    assert len(lines) == 2 and all(
        ln.startswith(f"fddflight: error: {out}: no space left on device writing runs.parquet")
        for ln in lines
    ), cap.err
    assert (out / "runs.parquet").read_bytes() == old
    assert len(_all_intact(out)) == 10


def _stage_on_a_full_disk(ctx):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(ctx.store.root / "report.html"))


def test_full_disk_in_a_later_stage_stops_the_campaign(tmp_path, monkeypatch, capsys):
    scenario = write_scenario(tmp_path, stages=["simulate", "report"])
    out = tmp_path / "store"
    monkeypatch.setenv("FDDFLIGHT_FAKE_PLANT", "{}")
    monkeypatch.setitem(pipeline.STAGES, "report", _stage_on_a_full_disk)
    assert main(["campaign", "run", str(scenario), "--out", str(out), "--quiet"]) == EXIT_DISK
    line = _one_line(capsys.readouterr().err)
    assert line.startswith(f"fddflight: error: {out}: no space left on device writing report.html")
    assert len(_all_intact(out)) == 10


# --------------------------------------------------------------------------- validation


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize(
    "address,needle",
    [
        (None, "cannot reach the Dask scheduler"),  # a port where nothing listens
        ("not-an-address", "not a Dask scheduler address"),
        ("foo://x", "not a Dask scheduler address"),
    ],
)
def test_unreachable_scheduler_writes_nothing(tmp_path, address, needle, monkeypatch, capsys):
    address = address or f"tcp://127.0.0.1:{_free_port()}"
    scenario = write_scenario(tmp_path)
    out = tmp_path / "new" / "store"
    monkeypatch.setenv("FDDFLIGHT_FAKE_PLANT", "{}")
    t0 = time.perf_counter()
    code = main(["campaign", "run", str(scenario), "--out", str(out), "--scheduler", address])
    assert code == 2 and time.perf_counter() - t0 < 15
    line = _one_line(capsys.readouterr().err)
    assert needle in line and repr(address) in line
    assert not (tmp_path / "new").exists()


def test_bad_out_is_refused_before_anything_is_created(tmp_path, monkeypatch, capsys):
    scenario = write_scenario(tmp_path)
    monkeypatch.setenv("FDDFLIGHT_FAKE_PLANT", "{}")
    a_file = tmp_path / "notes.txt"
    a_file.write_text("precious")
    cases = {
        a_file: "exists and is not a directory",
        a_file / "store": f"{a_file} is a file, not a directory",
        a_file / "deeper" / "store": f"{a_file} is a file, not a directory",
    }
    before = sorted(p.name for p in tmp_path.iterdir())
    for out, needle in cases.items():
        assert main(["campaign", "run", str(scenario), "--out", str(out)]) == 2
        line = _one_line(capsys.readouterr().err)
        assert needle in line and str(out) in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    assert a_file.read_text() == "precious"


def test_unwritable_out_is_refused(tmp_path, tmpfs, capsys, monkeypatch):
    scenario = write_scenario(tmp_path)
    monkeypatch.setenv("FDDFLIGHT_FAKE_PLANT", "{}")
    ro = tmpfs("ro", "64k", ro=True)
    assert main(["campaign", "run", str(scenario), "--out", str(ro / "store")]) == 2
    line = _one_line(capsys.readouterr().err)
    assert f"cannot create {ro / 'store'}: {ro} is on a read-only filesystem" in line
    assert list(ro.iterdir()) == []


def test_unwritable_out_is_refused_by_permissions(tmp_path, monkeypatch):
    """Without root: ``os.access`` says no (as root, injected)."""
    from fddflight.store import check_out_dir

    parent = tmp_path / "locked"
    parent.mkdir()
    real = os.access
    monkeypatch.setattr(os, "access", lambda p, mode: False if Path(p) == parent else real(p, mode))
    with pytest.raises(
        StoreError, match=rf"cannot create {parent / 's'}: {parent} is not writable"
    ):
        check_out_dir(parent / "s")
    assert list(parent.iterdir()) == []


# --------------------------------------------------------------------------- Ctrl-C


#: the two interrupted lines: the campaign's (during the runs) and the CLI's (elsewhere)
INTERRUPTED = (
    "fddflight: interrupted; finished runs are kept, rerun the same command to resume",
    "fddflight: interrupted; finished work is kept, rerun to resume",
)


def test_ctrl_c_at_start_up_one_line_exit_130(tmp_path):
    """SIGINT to the whole process group (as a terminal's Ctrl-C) at several moments of
    the first seconds: imports, store creation, forkserver preload, worker spawn, runs."""
    scenario = write_scenario(tmp_path)
    env = {**os.environ, "FDDFLIGHT_FAKE_PLANT": json.dumps({"delay_s": 1.0})}
    # Not earlier: before Python's own start-up is done no code of ours can act. A
    # Ctrl-C before main() takes over is covered below, without timing
    # (test_ctrl_c_before_main_takes_over_is_handed_to_it).
    delays = (0.2, 0.35, 0.5, 0.65, 0.8, 1.0, 1.2, 1.7, 2.5)
    procs = []
    for i, delay in enumerate(delays):
        out = tmp_path / f"store{i}"
        p = subprocess.Popen(
            CLI + ["campaign", "run", str(scenario), "--out", str(out), "--jobs", "2"],
            cwd=tmp_path,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
            preexec_fn=default_sigint,
        )
        procs.append((p, delay, out, time.perf_counter()))
    for p, delay, _, t0 in sorted(procs, key=lambda x: x[1]):
        time.sleep(max(0.0, t0 + delay - time.perf_counter()))
        os.killpg(p.pid, signal.SIGINT)
    for p, delay, out, _ in procs:
        _, err = p.communicate(timeout=60)  # returns once every process of it closed stderr
        assert p.returncode == 130, (delay, err)
        assert _one_line(err) in INTERRUPTED, (delay, err)
        assert "leaked" not in err and "KeyboardInterrupt" not in err
        deadline = time.time() + 10
        while time.time() < deadline:  # no worker or forkserver outlives it
            try:
                os.killpg(p.pid, 0)
            except ProcessLookupError:
                break
            time.sleep(0.1)
        else:
            pytest.fail(f"processes of the campaign interrupted at {delay} s still run")
        if (out / "runs").is_dir():
            _all_intact(out)


def test_ctrl_c_inside_an_import_is_raised_after_it(tmp_path, monkeypatch):
    """The module finishes importing (a library may swallow or mangle an exception raised
    inside its import); the Ctrl-C is raised right after, not lost."""
    from fddflight.cli import InterruptOutsideImports

    (tmp_path / "slow_module_for_sigint.py").write_text(
        "import os, signal, time\n"
        "os.kill(os.getpid(), signal.SIGINT)\n"
        "time.sleep(0.2)  # the handler runs here, inside the import\n"
        "FINISHED = True\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    handler = InterruptOutsideImports()
    old = signal.signal(signal.SIGINT, handler)
    try:
        t0 = time.perf_counter()
        with pytest.raises(KeyboardInterrupt):
            import slow_module_for_sigint  # noqa: F401

            time.sleep(5)  # the Ctrl-C, sent again, lands here
        assert sys.modules["slow_module_for_sigint"].FINISHED  # the import was not broken
        assert time.perf_counter() - t0 < 2
        # a plain KeyboardInterrupt handler breaks the import instead
        sys.modules.pop("slow_module_for_sigint")
        signal.signal(signal.SIGINT, signal.default_int_handler)
        with pytest.raises(KeyboardInterrupt):
            import slow_module_for_sigint  # noqa: F401, F811
        assert "slow_module_for_sigint" not in sys.modules
    finally:
        signal.signal(signal.SIGINT, old)
        sys.modules.pop("slow_module_for_sigint", None)


def test_regression_ctrl_c_resent_while_a_block_holds_it_is_not_lost():
    """A Ctrl-C that lands in an import is sent again later; if by then a block holds
    Ctrl-C with a handler of its own (``sigint_deferred`` around a worker spawn), the
    resend must reach that handler. It used to be dropped: the campaign ran on."""
    from fddflight.cli import InterruptOutsideImports

    handler = InterruptOutsideImports(retry_s=0.05)
    in_import = SimpleNamespace(
        f_code=SimpleNamespace(co_filename="<frozen importlib._bootstrap>"), f_back=None
    )
    held: list[int] = []
    old = signal.signal(signal.SIGINT, lambda signum, frame: held.append(signum))
    try:
        handler(signal.SIGINT, in_import)  # inside an import: nothing raised, resend later
        deadline = time.perf_counter() + 5
        while not held and time.perf_counter() < deadline:
            time.sleep(0.01)
        assert held == [signal.SIGINT]
        handler.active = False  # main() over: a pending resend is not sent
        handler(signal.SIGINT, in_import)
        time.sleep(0.3)
        assert held == [signal.SIGINT]
    finally:
        signal.signal(signal.SIGINT, old)


def test_ctrl_c_before_main_takes_over_is_handed_to_it(monkeypatch, capsys):
    """``fddflight.__main__.run`` notes a Ctrl-C during the command line's imports;
    ``main`` then ends in the one interrupted line and exit 130, running nothing."""
    from fddflight import cli
    from fddflight.__main__ import PendingInterrupt

    pending = PendingInterrupt()
    old = signal.signal(signal.SIGINT, pending)
    try:
        pending(signal.SIGINT, None)  # as if delivered during the imports
        ran: list[object] = []
        monkeypatch.setattr(cli, "build_parser", lambda: ran.append(1))
        assert cli.main(["scenario", "check", "x.yaml"]) == 130
        assert ran == []
        assert capsys.readouterr().err.strip() == INTERRUPTED[1]
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, old)


# --------------------------------------------------------------------------- racing start


def test_two_campaigns_starting_at_once_loser_gets_the_in_use_message(tmp_path):
    """As run_campaign does: open_for, then hold the lock while running."""

    def campaign(root: Path, barrier: threading.Barrier, outcomes: list[object]) -> None:
        barrier.wait()
        try:
            store = Store.open_for(root, name="race", scenario={"n": 1}, scenario_hash="h")
            with store.locked():
                time.sleep(0.05)
            outcomes.append("ran")
        except StoreError as exc:
            outcomes.append(exc)

    for trial in range(12):
        root = tmp_path / f"race{trial}" / "store"
        barrier = threading.Barrier(2)
        outcomes: list[object] = []
        threads = [
            threading.Thread(target=campaign, args=(root, barrier, outcomes)) for _ in range(2)
        ]
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=30)
        ran = [o for o in outcomes if o == "ran"]
        refused = [o for o in outcomes if o != "ran"]
        assert len(ran) >= 1, outcomes
        for exc in refused:
            assert isinstance(exc, StoreInUse), f"trial {trial}: {exc}"
            assert "is in use by another fddflight campaign" in str(exc)
        assert Store.open(root).manifest["name"] == "race"
