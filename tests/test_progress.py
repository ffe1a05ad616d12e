"""fddflight.progress: a bar on a terminal, a line every few seconds in a log.

Log lines are checked against a fake clock: the rate is done / elapsed and the ETA
(total - done) / rate exactly, at the stated interval; the executor (the simulate
stage) writes them to stderr when stderr is not a terminal.
"""

from __future__ import annotations

import io
import math

import pytest
from _campaign_common import N_RUNS, write_scenario

from fddflight.execution.fake import FakePlant
from fddflight.pipeline import run_pipeline as run_campaign
from fddflight.progress import INTERVAL_ENV, Progress, format_duration


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _log(total=10, interval_s=10.0, **kw):
    out, clock = io.StringIO(), Clock()
    p = Progress(total, "turn", stream=out, interval_s=interval_s, clock=clock, tty=False, **kw)
    return p, out, clock


def test_log_lines_every_interval_with_rate_and_eta() -> None:
    p, out, clock = _log(total=10, interval_s=10.0)
    for k in range(1, 11):
        clock.t += 4.0  # one item every 4 s: lines at 12 s (3 done), 24 s (6), 36 s (9)
        p.update(failed=1 if k >= 5 else 0)
    p.close()
    lines = out.getvalue().splitlines()
    assert lines == [
        "turn: 3/10 done, 0 failed, 0.25 runs/s, ETA 0:00:28",
        "turn: 6/10 done, 1 failed, 0.25 runs/s, ETA 0:00:16",
        "turn: 9/10 done, 1 failed, 0.25 runs/s, ETA 0:00:04",
        "turn: finished 10/10, 1 failed, in 0:00:40",
    ]


def test_rate_and_eta_are_exact() -> None:
    p, _, clock = _log(total=7, interval_s=1e9)
    clock.t += 3.0
    p.update(2)
    assert p.rate() == pytest.approx(2 / 3, rel=1e-15)
    assert p.eta_s() == pytest.approx(5 / (2 / 3), rel=1e-15)
    unknown, _, clock = _log(total=None, interval_s=0.0, unit="evaluation")
    clock.t += 2.0
    unknown.update(5)
    assert unknown.eta_s() == math.inf
    assert unknown.line() == "turn: 5 done, 0 failed, 2.5 evaluations/s"


def test_a_short_task_stays_silent() -> None:
    p, out, clock = _log(total=5, interval_s=10.0)
    for _ in range(5):
        clock.t += 1.0
        p.update()
    p.close()
    assert out.getvalue() == ""


def test_bar_on_a_terminal() -> None:
    out = io.StringIO()
    with Progress(5, "turn", stream=out, tty=True) as p:
        for _ in range(3):
            p.update(postfix="ok=3 failed=0")
    text = out.getvalue()
    assert "turn" in text and "3/5" in text and "ok=3 failed=0" in text
    assert "ETA" not in text  # the bar's own format, not the log line


def test_quiet_shows_nothing() -> None:
    for tty in (True, False):
        out = io.StringIO()
        with Progress(5, "turn", stream=out, tty=tty, quiet=True, interval_s=0.0) as p:
            p.update(5)
        assert out.getvalue() == ""


def test_interval_from_the_environment(monkeypatch) -> None:
    monkeypatch.setenv(INTERVAL_ENV, "2.5")
    assert Progress(1, "x", stream=io.StringIO(), tty=False).interval_s == 2.5
    monkeypatch.setenv(INTERVAL_ENV, "soon")
    out = io.StringIO()
    assert Progress(1, "x", stream=out, tty=False).interval_s == 10.0
    assert out.getvalue().count("\n") == 1 and f"{INTERVAL_ENV}='soon'" in out.getvalue()


def test_format_duration() -> None:
    assert format_duration(0) == "0:00:00" and format_duration(59.6) == "0:01:00"
    assert format_duration(-1) == "?" and format_duration(math.nan) == "?"


def test_simulate_stage_logs_progress_off_a_terminal(tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.setenv(INTERVAL_ENV, "0")  # a line per finished run
    path = write_scenario(tmp_path)
    bad = "ff-level-noisy"  # two runs raise: counted as failed
    summary = run_campaign(path, tmp_path / "s", jobs=1, simulate=FakePlant(raise_for=(bad,)))
    assert summary.exit_code() == 1
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("mini: ")]
    assert len(lines) == N_RUNS + 1, err
    assert lines[0].startswith(f"mini: 1/{N_RUNS} done, ")
    assert lines[-2].startswith(f"mini: {N_RUNS}/{N_RUNS} done, 2 failed, ")
    assert "runs/s, ETA 0:00:00" in lines[-2]
    assert lines[-1].startswith(f"mini: finished {N_RUNS}/{N_RUNS}, 2 failed, in ")


def test_simulate_stage_quiet_writes_no_progress(tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.setenv(INTERVAL_ENV, "0")
    path = write_scenario(tmp_path)
    summary = run_campaign(path, tmp_path / "s", jobs=1, quiet=True, simulate=FakePlant())
    assert summary.exit_code() == 0
    assert "mini: " not in capsys.readouterr().err


def test_docstring_examples() -> None:
    import doctest

    import fddflight.progress

    result = doctest.testmod(fddflight.progress)
    assert result.attempted >= 2 and result.failed == 0
