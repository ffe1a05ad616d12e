"""The requirements gate behind ``fddflight check`` (and the report's verdict table).

For the eta in use (:func:`fddflight.report.data.choose_eta`: the tuned one when
tuning ran, else the scenario's ``fdd.evaluation``), theta of every stored grid run
is recomputed offline and the threshold is ``J_th = (1 + eps) J_f`` of the grid (or
the scenario's fixed ``fdd.threshold`` with its own eta). Requirements, one
:class:`RequirementResult` each:

``runs``
    Every expected run has a record and finished ``ok``. Runs that did not (diverged,
    trim_failed, error) are left out of the criteria, as in the tuning and the worst
    case, so they fail this requirement: a gate over runs not flown proves nothing.
``robustness``
    ``C_RB = J_f / J_d <= 1`` on the grid (and over the continuous envelope,
    ``C_RB_cont`` of ``worstcase/table2.csv``, when the worst case ran for this eta).
``detection_time``
    ``C_DT <= requirements.detection_time_s`` (grid, and ``C_DT_cont`` when reported).
``no_false_alarm``
    No fault-free run whose theta reaches ``J_th`` (grid runs, and the worst-case
    search's fault-free points of ``worstcase/points.parquet``).
``no_missed_detection``
    Every fault run's theta reaches ``J_th`` at or after its onset (grid runs and
    the search's fault points).

:func:`junit_xml` renders the results as JUnit XML (one testcase per requirement).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from fddflight.evidence import LabelledEta
from fddflight.evidence.encoding import fmt_seconds
from fddflight.report.data import (
    EtaEvaluation,
    ReportInputError,
    Results,
    all_etas,
    choose_eta,
    evaluate_eta,
)
from fddflight.scenario.naming import run_label, run_name

__all__ = [
    "CheckReport",
    "RequirementResult",
    "check_requirements",
    "continuous_values",
    "junit_xml",
]

MAX_LISTED = 20


@dataclass
class RequirementResult:
    """One requirement's verdict.

    ``passed`` is True (met), False (violated) or None (could not be evaluated:
    reported as skipped).
    """

    id: str
    title: str
    passed: bool | None
    message: str
    details: list[str] = field(default_factory=list)

    @property
    def verdict(self) -> str:
        return {True: "PASS", False: "FAIL", None: "SKIP"}[self.passed]


@dataclass
class CheckReport:
    """All requirement verdicts of a results folder for one eta."""

    name: str
    root: str
    choice: LabelledEta
    results: list[RequirementResult]
    evaluation: EtaEvaluation | None = None
    #: every other eta of the folder (nominal, each tuning's, named tunings'), shown
    #: beside the verdict but not gated
    others: list[EtaEvaluation] = field(default_factory=list)
    #: the required C_DT [s] (requirements.detection_time_s)
    detection_limit_s: float | None = None

    @property
    def failed(self) -> list[RequirementResult]:
        return [r for r in self.results if r.passed is False]

    @property
    def passed(self) -> bool:
        return not self.failed

    def exit_code(self) -> int:
        return 0 if self.passed else 1

    def format(self, quiet: bool = False) -> str:
        """The verdict as printed by ``fddflight check``; ``quiet``: only the failures
        (each failed requirement, its offending runs and the final line), or nothing."""
        if quiet:
            lines = [
                ln
                for ln in self.format().splitlines()
                if ln.startswith(("  FAIL", "          ", "requirements failed"))
            ]
            return "\n".join(lines)
        lines = [
            f"{self.root}: scenario {self.name}, eta {self.choice.describe()} "
            f"from {self.choice.source}"
        ]
        ev = self.evaluation
        if ev is not None:
            lines.append(
                f"  grid: J_f {ev.J_f:.6g}, J_d {ev.J_d:.6g}, C_RB {ev.C_RB:.4g}, "
                f"J_th {ev.J_th:.6g}, C_DT {_fmt_s(ev.C_DT)}"
            )
        for r in self.results:
            lines.append(f"  {r.verdict}  {r.title}: {r.message}")
            if r.passed is False:
                lines += [f"          {d}" for d in r.details[:MAX_LISTED]]
                if len(r.details) > MAX_LISTED:
                    lines.append(f"          ... {len(r.details) - MAX_LISTED} more")
        if self.others:
            lines.append("  other etas of the folder (not gated; check one with --problem LABEL):")
            for o in self.others:
                lines.append(
                    f"    {' = '.join(o.choice.labels)}: C_RB {o.C_RB:.4g}, C_DT "
                    f"{_fmt_s(o.C_DT)}, J_th {o.J_th:.6g} ({o.choice.source})"
                )
        if self.failed:
            lines.append("requirements failed: " + ", ".join(r.id for r in self.failed))
        else:
            lines.append("all requirements met")
        return "\n".join(lines)


def _fmt_s(value: float) -> str:
    return fmt_seconds(value, 3, missed="inf (a fault is missed)")


def _isnull(v: Any) -> bool:
    return v is None or (isinstance(v, float) and math.isnan(v))


def _runs_requirement(results: Results) -> RequirementResult:
    runs = results.runs
    expected_path = results.root / "run_ids.txt"
    expected: list[str] | None = None
    if expected_path.exists():
        expected = [x for x in expected_path.read_text().splitlines() if x]
    have = set(runs["run_id"].astype(str)) if len(runs) else set()
    details: list[str] = []
    expected_set = set(expected or ())
    missing = [] if expected is None else sorted(expected_set - have)
    details += [f"{rid}: missing (no record)" for rid in missing]
    bad = 0
    for rec in runs.to_dict("records"):
        if expected is not None and str(rec["run_id"]) not in expected_set:
            continue
        status = rec.get("status")
        if status != "ok":
            bad += 1
            details.append(f"{run_label(rec)}: {status}: {rec.get('reason') or ''}".rstrip(": "))
    n = len(expected) if expected is not None else len(runs)
    if not n:
        return RequirementResult("runs", "all runs flown", False, "the store holds no runs")
    if missing or bad:
        msg = (
            f"{len(missing)} of {n} runs missing, {bad} not ok (diverged, trim_failed or "
            "error; left out of the criteria, as in the tuning and the worst case)"
        )
        return RequirementResult("runs", "all runs flown", False, msg, details)
    return RequirementResult("runs", "all runs flown", True, f"{n} runs finished ok")


def continuous_values(results: Results, labels: str | Sequence[str]) -> dict[str, float] | None:
    """C_RB and C_DT over the continuous envelope for the eta named ``labels`` (one
    name or several of the same eta): columns ``C_RB_cont`` and ``C_DT_cont`` of the
    row of ``worstcase/table2.csv`` whose ``eta`` is one of them (docs/worstcase.md).
    A value the search did not report (empty) is left out; None when there is none."""
    t2 = results.table2
    if t2 is None or not len(t2) or "eta" not in t2.columns:
        return None
    wanted = [labels] if isinstance(labels, str) else list(labels)
    rows = t2[t2["eta"].astype(str).isin(wanted)]
    if not len(rows):
        return None
    row = rows.iloc[0]
    out: dict[str, float] = {}
    for want in ("C_RB", "C_DT"):
        col = f"{want}_cont"
        if col in t2.columns:
            v = pd.to_numeric(pd.Series([row[col]]), errors="coerce").iloc[0]
            if not pd.isna(v):
                out[want] = float(v)
    return out or None


def search_points(results: Results, labels: Sequence[str]) -> pd.DataFrame | None:
    """The worst-case search's own points (not grid runs) for the eta named ``labels``
    from ``worstcase/points.parquet``, with a usable value (None: no search ran)."""
    pts = results.worstcase_points
    if pts is None or not len(pts) or not {"eta", "kind"} <= set(pts.columns):
        return None
    names = pts["eta"].astype(str)
    hit = next((lab for lab in labels if (names == lab).any()), None)
    if hit is None:
        return None
    df = pts[names == hit]
    if "source" in df.columns:
        df = df[df["source"].astype(str) != "grid"]
    return df.reset_index(drop=True)


def check_requirements(
    results: Results,
    choice: LabelledEta | None = None,
    *,
    problem: str | None = None,
    eta: str | None = None,
) -> CheckReport:
    """Evaluate every requirement for the eta in use (see the module docstring).

    Raises
    ------
    ReportInputError
        No fault-free and fault runs to evaluate, an unknown problem, a bad eta.
    """
    choice = choice or choose_eta(results, problem=problem, eta=eta)
    sc = results.scenario
    req = sc.requirements
    out = [_runs_requirement(results)]
    traces = results.traces()
    if not traces.has_both:
        raise ReportInputError(
            f"{results.root}: no stored fault-free and fault traces to check "
            f"({len(traces.free_info) if len(traces.info) else 0} fault-free, "
            f"{len(traces.fault_info) if len(traces.info) else 0} fault runs with traces)"
        )
    try:
        ev = evaluate_eta(traces, choice, sc)
    except ValueError as exc:  # e.g. an eta with a pole a and a residual without k0
        raise ReportInputError(f"eta {choice.describe()}: {exc}") from None
    # the runs as rows of the per-run results table (the evidence layer's metrics)
    free = ev.table[~ev.table["is_fault"]].reset_index(drop=True)
    fault = ev.table[ev.table["is_fault"]].reset_index(drop=True)
    cont = continuous_values(results, choice.labels)
    search = search_points(results, choice.labels)

    # robustness
    worst_free = run_label(free.iloc[ev.criteria.worst_free])
    worst_fault = run_label(fault.iloc[ev.criteria.worst_fault - len(free)])
    msg = (
        f"C_RB = {ev.C_RB:.4g} on the grid (J_f {ev.J_f:.4g} from {worst_free}, J_d "
        f"{ev.J_d:.4g} from {worst_fault})"
    )
    ok = bool(ev.C_RB <= 1.0)
    details = []
    if cont is not None and "C_RB" in cont:
        msg += f"; {cont['C_RB']:.4g} over the continuous envelope"
        ok = ok and bool(cont["C_RB"] <= 1.0)
        if cont["C_RB"] > 1.0:
            details.append(
                f"continuous envelope (worstcase/table2.csv): C_RB {cont['C_RB']:.4g} > 1"
            )
    if ev.C_RB > 1.0:
        details.insert(
            0,
            f"grid: C_RB {ev.C_RB:.4g} > 1: no threshold separates the worst "
            f"fault-free run {worst_free} from the fault run {worst_fault}",
        )
    out.append(
        RequirementResult("robustness", "C_RB <= 1", ok, msg + ("" if ok else " > 1"), details)
    )

    # detection time
    limit = float(req.detection_time_s)
    times = fault["detection_time_s"].to_numpy(dtype=float)
    slow_i = int(np.argmax(times)) if times.size else 0
    slow_id = run_label(fault.iloc[slow_i]) if times.size else "-"
    msg = f"C_DT = {_fmt_s(ev.C_DT)} on the grid (slowest {slow_id}), required <= {limit:g} s"
    ok = bool(ev.C_DT <= limit)
    details = [
        f"{run_label(fault.iloc[i])}: {_fmt_s(float(times[i]))}"
        for i in np.argsort(-times, kind="stable")
        if times[i] > limit
    ]
    if cont is not None and "C_DT" in cont:
        msg += f"; {_fmt_s(cont['C_DT'])} over the continuous envelope"
        if cont["C_DT"] > limit:
            ok = False
            details.append(
                f"continuous envelope (worstcase/table2.csv): C_DT {_fmt_s(cont['C_DT'])}"
            )
    out.append(RequirementResult("detection_time", f"C_DT <= {limit:g} s", ok, msg, details))

    # false alarms
    fm = free["max_theta"].to_numpy(dtype=float)
    hits = np.flatnonzero(fm >= ev.J_th)
    details = [
        f"{run_label(free.iloc[i])}: max theta {fm[i]:.6g} >= J_th {ev.J_th:.6g}"
        for i in hits[np.argsort(-fm[hits], kind="stable")]
    ]
    msg = f"{hits.size} of {fm.size} fault-free grid runs reach J_th = {ev.J_th:.6g}"
    n_bad = hits.size
    if search is not None:
        free_pts = search[search["kind"].astype(str) == "free"]
        mt = pd.to_numeric(free_pts.get("max_theta"), errors="coerce")
        bad = free_pts[mt >= ev.J_th]
        n_bad += len(bad)
        msg += f"; {len(bad)} of {int(mt.notna().sum())} fault-free search points"
        details += [
            f"search point {run_label(r)}: max theta {float(r['max_theta']):.6g} >= J_th "
            f"{ev.J_th:.6g}"
            for r in bad.sort_values("max_theta", ascending=False).to_dict("records")
        ]
    out.append(RequirementResult("no_false_alarm", "no false alarm", not n_bad, msg, details))

    # missed detections
    missed = np.flatnonzero(~np.isfinite(times))
    details = [
        f"{run_label(fault.iloc[i])}: theta never reaches J_th {ev.J_th:.6g} after "
        f"t_f = {fault.iloc[i]['onset_s']:g} s"
        for i in missed
    ]
    msg = f"{missed.size} of {times.size} fault grid runs never reach J_th = {ev.J_th:.6g}"
    n_bad = missed.size
    if search is not None:
        fault_pts = search[search["kind"].astype(str) == "fault"]
        td = pd.to_numeric(fault_pts.get("t_det"), errors="coerce")
        bad = fault_pts[np.isinf(td.to_numpy(dtype=float))]
        n_bad += len(bad)
        msg += f"; {len(bad)} of {int(td.notna().sum())} fault search points"
        details += [
            f"search point {run_label(r)}: never reaches J_th" for r in bad.to_dict("records")
        ]
    out.append(
        RequirementResult("no_missed_detection", "no missed detection", not n_bad, msg, details)
    )
    # the Monte Carlo bounds (requirements.max_false_alarm_per_hour / max_missed_probability)
    from fddflight.report.montecarlo_check import montecarlo_verdicts

    mc = montecarlo_verdicts(results.root, sc, choice.labels, choice.eta)
    out += [RequirementResult(**v) for v in mc]
    others = []
    for other in all_etas(results):
        if other.eta == choice.eta and other.threshold == choice.threshold:
            continue
        try:
            others.append(evaluate_eta(traces, other, sc))
        except ValueError:  # an eta this residual cannot fly is not a verdict here
            continue
    return CheckReport(
        results.name, str(results.root), choice, out, ev, others, float(req.detection_time_s)
    )


def _run_cases(suite: ET.Element, report: CheckReport) -> None:
    """One ``testcase`` per grid run, named by what it is (:func:`run_name`): a fault
    run fails when missed or slower than required, a fault-free one on a false alarm
    (``classname`` ``fddflight.check.<scenario>.runs``)."""
    ev = report.evaluation
    if ev is None:
        return
    limit = report.detection_limit_s
    for row in ev.table.to_dict("records"):
        case = ET.SubElement(
            suite,
            "testcase",
            classname=f"fddflight.check.{report.name}.runs",
            name=run_name(row),
            time="0",
        )
        ET.SubElement(case, "properties").append(
            ET.Element("property", name="run_id", value=str(row["run_id"]))
        )
        if row["is_fault"]:
            t = float(row["detection_time_s"])
            if not math.isfinite(t):
                msg = f"missed: theta never reaches J_th {ev.J_th:.6g} after the onset"
            elif limit is not None and t > limit:
                msg = f"detected after {t:.3f} s > required {limit:g} s"
            else:
                ET.SubElement(case, "system-out").text = f"detected after {t:.3f} s"
                continue
        elif float(row["max_theta"]) >= ev.J_th:
            msg = f"false alarm: max theta {float(row['max_theta']):.6g} >= J_th {ev.J_th:.6g}"
        else:
            ET.SubElement(
                case, "system-out"
            ).text = f"no alarm: max theta {float(row['max_theta']):.6g} < J_th {ev.J_th:.6g}"
            continue
        fail = ET.SubElement(case, "failure", message=msg, type="RequirementFailed")
        fail.text = f"{run_label(row)}: {msg}"


def junit_xml(report: CheckReport, time_s: float = 0.0) -> str:
    """JUnit XML: one ``testsuite`` named after the scenario, one ``testcase`` per
    requirement (``classname`` ``fddflight.check.<scenario>``), ``failure`` elements
    with the message and the offending runs, ``skipped`` for unevaluated ones; then one
    ``testcase`` per grid run named by what it is (``jam_turn_left, calm, 20500 ft 290
    kt 42 t 20 %MAC``; classname ``fddflight.check.<scenario>.runs``)."""
    suite = ET.Element(
        "testsuite",
        name=f"fddflight check {report.name}",
        tests=str(len(report.results)),
        failures=str(len(report.failed)),
        errors="0",
        skipped=str(sum(r.passed is None for r in report.results)),
        time=f"{time_s:.3f}",
    )
    props = ET.SubElement(suite, "properties")
    ET.SubElement(props, "property", name="dir", value=report.root)
    ET.SubElement(props, "property", name="eta", value=report.choice.describe())
    ET.SubElement(props, "property", name="eta_source", value=report.choice.source)
    if report.evaluation is not None:
        for key in ("J_f", "J_d", "C_RB", "J_th", "C_DT"):
            ET.SubElement(
                props, "property", name=key, value=repr(float(getattr(report.evaluation, key)))
            )
    for o in report.others:
        ET.SubElement(
            props,
            "property",
            name=f"other_eta {o.choice.label}",
            value=f"C_RB {o.C_RB!r}, C_DT {o.C_DT!r}, J_th {o.J_th!r}",
        )
    for r in report.results:
        case = ET.SubElement(
            suite,
            "testcase",
            classname=f"fddflight.check.{report.name}",
            name=f"{r.id}: {r.title}",
            time="0",
        )
        if r.passed is False:
            fail = ET.SubElement(
                case, "failure", message=f"{r.title}: {r.message}", type="RequirementFailed"
            )
            fail.text = "\n".join([r.message, *r.details])
        elif r.passed is None:
            ET.SubElement(case, "skipped", message=r.message)
        else:
            out = ET.SubElement(case, "system-out")
            out.text = r.message
    _run_cases(suite, report)
    suite.set("tests", str(len(suite.findall("testcase"))))
    suite.set("failures", str(len(suite.findall("testcase/failure"))))
    root = ET.Element(
        "testsuites",
        name="fddflight check",
        tests=suite.get("tests", "0"),
        failures=suite.get("failures", "0"),
    )
    root.append(suite)
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"
