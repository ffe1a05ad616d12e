"""``fddflight check``: exit 0 when every requirement is met, 1 naming the violated
ones, 2 on bad input; JUnit XML with one testcase per requirement. Stores are
hand-made (tests/test_report_common.py: theta = |y| exactly, J_f = 0.2,
J_th = 0.21, required C_DT 1 s)."""

from __future__ import annotations

import contextlib
import io
import math
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from test_report_common import add_tuning, add_worstcase, build_store

REQUIREMENTS = ("runs", "robustness", "detection_time", "no_false_alarm", "no_missed_detection")


def _check(root: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "fddflight", "check", str(root), *args],
        capture_output=True,
        text=True,
        timeout=120,
    )


def _check_here(root: Path, *args: str) -> subprocess.CompletedProcess[str]:
    """The same CLI entry point in this process (no interpreter start-up: faster)."""
    from fddflight.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["check", str(root), *args])
    return subprocess.CompletedProcess(["check"], code, out.getvalue(), err.getvalue())


def _junit(path: Path) -> dict[str, str | None]:
    """{requirement id: failure message or None} from a JUnit file."""
    tree = ET.parse(path)
    suites = tree.getroot()
    assert suites.tag == "testsuites"
    (suite,) = suites.findall("testsuite")
    every = suite.findall("testcase")
    # one test case per requirement, then one per grid run (named by what it is)
    cases = [c for c in every if not c.get("classname").endswith(".runs")]
    runs = [c for c in every if c.get("classname").endswith(".runs")]
    assert int(suite.get("tests")) == len(every) and len(cases) == len(REQUIREMENTS)
    assert runs and all(" ft " in c.get("name") and "%MAC" in c.get("name") for c in runs)
    out: dict[str, str | None] = {}
    for case in cases:
        fail = case.find("failure")
        out[case.get("name").split(":")[0]] = None if fail is None else fail.get("message")
    n_run_failures = sum(c.find("failure") is not None for c in runs)
    assert int(suite.get("failures")) == sum(v is not None for v in out.values()) + n_run_failures
    return out


def test_met_requirements_exit_0(tmp_path: Path) -> None:
    root = build_store(tmp_path / "ok")
    junit = tmp_path / "out" / "junit.xml"
    proc = _check(root, "--junit", str(junit))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "all requirements met" in proc.stdout
    assert "C_RB 0.2," in proc.stdout and "C_DT 0.500 s" in proc.stdout
    assert _junit(junit) == dict.fromkeys(REQUIREMENTS)


@pytest.mark.parametrize(
    ("kwargs", "failing", "text"),
    [
        # one fault run steps to 0.1 only: J_d 0.1 -> C_RB 2, missed, C_DT inf
        (
            {"fault_levels": (1.0, 0.1)},
            {"robustness", "detection_time", "no_missed_detection"},
            "[f-1]: theta never reaches J_th 0.21",
        ),
        # detected 3 s after the onset: only C_DT > 1 s fails
        ({"fault_delays": (0.5, 3.0)}, {"detection_time"}, "[f-1]: 3.000 s"),
        # a fixed threshold 0.15 below the 0.2 spike of ff-1: a false alarm
        ({"fdd": None}, {"no_false_alarm"}, "[ff-1]: max theta 0.2 >= J_th 0.15"),
        # an expected run has no record
        ({"missing": ("ff-9",)}, {"runs"}, "ff-9: missing"),
        # a fault run diverged: left out of the criteria (as in tuning), so "runs" fails
        ({"statuses": {"f-1": "diverged"}}, {"runs"}, "[f-1]: diverged: hand-made failure"),
    ],
    ids=["missed", "slow", "false_alarm", "missing", "diverged"],
)
def test_violated_requirement_exit_1_named(
    tmp_path: Path, kwargs: dict, failing: set[str], text: str
) -> None:
    if kwargs.get("fdd", 0) is None:
        from test_report_common import scenario_data

        fdd = scenario_data()["fdd"]
        kwargs = {"fdd": {**fdd, "threshold": 0.15}}
    root = build_store(tmp_path / "bad", **kwargs)
    junit = tmp_path / "junit.xml"
    proc = _check(root, "--junit", str(junit))
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert f"requirements failed: {', '.join(r for r in REQUIREMENTS if r in failing)}" in (
        proc.stdout
    )
    assert text in proc.stdout
    cases = _junit(junit)
    assert {k for k, v in cases.items() if v is not None} == failing
    body = ET.parse(junit).getroot().find("testsuite")
    texts = [
        c.find("failure").text for c in body.findall("testcase") if c.find("failure") is not None
    ]
    assert any(text in t for t in texts)


def test_tuned_eta_is_checked_when_tuning_ran(tmp_path: Path) -> None:
    from test_report_common import scenario_data

    fdd = scenario_data()["fdd"]
    # the scenario's own eta with a fixed threshold 0.15 raises a false alarm ...
    root = build_store(tmp_path / "r", fdd={**fdd, "threshold": 0.15})
    assert _check_here(root).returncode == 1
    # ... the tuned eta (threshold (1 + eps) J_f) is the one in use once tuning ran
    add_tuning(root, {"min_cdt": {"alpha": 1.0, "beta": 0.0, "gamma": 0.5}})
    proc = _check_here(root)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "from tuning/min_cdt.json" in proc.stdout
    proc = _check_here(root, "--problem", "scenario")
    assert proc.returncode == 1 and "requirements failed: no_false_alarm" in proc.stdout
    proc = _check_here(root, "--eta", "2,0,0.1")
    assert proc.returncode == 0 and "J_f 0.4," in proc.stdout  # theta = 2|y|


def test_worst_case_results_are_checked(tmp_path: Path) -> None:
    root = build_store(tmp_path / "r")
    add_worstcase(root, "nominal", crb_cont=0.25, cdt_cont=0.75)
    proc = _check_here(root)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "0.25 over the continuous envelope" in proc.stdout
    assert "0 of 1 fault-free search points" in proc.stdout
    # over the continuous envelope: C_RB 1.2, a slow and a missed point, a false alarm
    bad = build_store(tmp_path / "b")
    add_worstcase(
        bad,
        "nominal",
        crb_cont=1.2,
        cdt_cont=math.inf,
        search=(("fault", 1.5), ("fault", math.inf), ("free", 0.3)),
    )
    junit = tmp_path / "j.xml"
    proc = _check_here(bad, "--junit", str(junit))
    assert proc.returncode == 1
    cases = _junit(junit)
    assert {k for k, v in cases.items() if v is not None} == {
        "robustness",
        "detection_time",
        "no_false_alarm",
        "no_missed_detection",
    }
    out = proc.stdout
    assert "continuous envelope (worstcase/table2.csv): C_RB 1.2 > 1" in out
    assert "[wc-ff-2]: max theta 0.3 >= J_th 0.21" in out
    assert "16500 ft" in out and "[wc-f-1]: never reaches J_th" in out


def test_bad_input_exit_2(tmp_path: Path) -> None:
    proc = _check(tmp_path / "nothing")
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "not a fddflight results folder" in proc.stderr
    root = build_store(tmp_path / "r")
    proc = _check_here(root, "--problem", "min_clf")
    assert proc.returncode == 2 and "no tuning result 'min_clf'" in proc.stderr
    proc = _check_here(root, "--eta", "1,x,3")
    assert proc.returncode == 2 and "--eta" in proc.stderr
    # a residual pole a needs the first-order residual's k0 (this one is r = y)
    proc = _check_here(root, "--eta", "1,0,0.1,10")
    assert proc.returncode == 2 and "k0" in proc.stderr
    # no fault runs at all: nothing to check is bad input, not a pass
    empty = build_store(tmp_path / "e", fault_levels=(), fault_delays=())
    proc = _check_here(empty)
    assert proc.returncode == 2 and "no stored fault-free and fault traces" in proc.stderr
