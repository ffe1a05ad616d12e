"""Report sections that only format what a results folder holds: runs, the
requirement verdict, the scenario as run, the versions."""

from __future__ import annotations

from typing import Any

import pandas as pd

from fddflight.report.data import Results
from fddflight.report.htmlbits import _esc, _table
from fddflight.scenario.naming import run_name

__all__: list[str] = []


def _runs_section(results: Results, traces_skipped: list[str]) -> str:
    runs = results.runs
    expected_path = results.root / "run_ids.txt"
    expected = (
        len([x for x in expected_path.read_text().splitlines() if x])
        if expected_path.exists()
        else None
    )
    counts = runs["status"].value_counts().to_dict() if len(runs) else {}
    statuses = ["ok", "diverged", "trim_failed", "error"]
    row = {s: int(counts.get(s, 0)) for s in statuses}
    row["missing"] = "?" if expected is None else max(0, expected - len(runs))
    row["expected"] = "?" if expected is None else expected
    kinds = {}
    if len(runs):
        is_fault = runs["fault_id"].notna()
        kinds = {"fault-free runs": int((~is_fault).sum()), "fault runs": int(is_fault.sum())}
    parts = [_table(pd.DataFrame([{**kinds, **row}]))]
    bad = runs[runs["status"] != "ok"] if len(runs) else runs
    if len(bad):
        cols = [c for c in ("run_id", "status", "reason") if c in bad.columns]
        shown = bad[cols].head(200).copy()
        shown.insert(0, "run", [run_name(r) for r in bad.head(200).to_dict("records")])
        parts.append(f"<h3>Runs not ok ({len(bad)})</h3>")
        parts.append(_table(shown))
        if len(bad) > 200:
            parts.append(f"<p>... {len(bad) - 200} more (fddflight campaign status DIR)</p>")
    else:
        parts.append("<p>Every run finished ok.</p>")
    if traces_skipped:
        parts.append(
            f"<p>Left out of the criteria ({len(traces_skipped)}):</p><pre>"
            + _esc("\n".join(traces_skipped[:200]))
            + "</pre>"
        )
    last = results.manifest.get("last_campaign") or {}
    if last:
        parts.append(
            "<p>Last campaign: finished "
            + _esc(last.get("finished", "?"))
            + f", {_esc(last.get('ran', '?'))} runs flown in "
            f"{_esc(last.get('wall_time_s', '?'))} s on {_esc(last.get('jobs', '?'))} jobs; "
            "stages: "
            + _esc("; ".join(f"{k} {v}" for k, v in (last.get("stages") or {}).items()))
            + "</p>"
        )
    return "".join(parts)


def _verdict_section(report: Any) -> str:
    rows = []
    for r in report.results:
        cls = {True: "pass", False: "fail", None: "skip"}[r.passed]
        detail = ""
        if r.details:
            shown = r.details[:20]
            more = f"\n... {len(r.details) - 20} more" if len(r.details) > 20 else ""
            detail = (
                f"<details><summary>{len(r.details)} item(s)</summary><pre>"
                + _esc("\n".join(shown) + more)
                + "</pre></details>"
            )
        rows.append(
            f"<tr><td class='{cls}'>{r.verdict}</td><td>{_esc(r.title)}</td>"
            f"<td style='text-align:left'>{_esc(r.message)}{detail}</td></tr>"
        )
    verdict = (
        "<p class='pass'>All requirements met.</p>"
        if report.passed
        else "<p class='fail'>Requirements failed: "
        + _esc(", ".join(r.id for r in report.failed))
        + "</p>"
    )
    return (
        f"<p>For eta {_esc(report.choice.describe())} from {_esc(report.choice.source)} "
        f"(as <code>fddflight check</code>).</p>{verdict}"
        "<table><thead><tr><th>verdict</th><th>requirement</th><th>value</th></tr></thead>"
        f"<tbody>{''.join(rows)}</tbody></table>"
    )


def _scenario_yaml(results: Results) -> str:
    import yaml

    data = results.manifest.get("scenario") or {}
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=100)


def _versions_section(results: Results) -> str:
    m = results.manifest
    v = dict(m.get("versions") or {})
    rows = [{"software": k, "version": "-" if val is None else val} for k, val in v.items()]
    parts = [_table(pd.DataFrame(rows)) if rows else "<p class='na'>no versions recorded</p>"]
    seen = m.get("versions_seen") or []
    if seen:
        parts.append("<p>Also written by:</p><pre>" + _esc("\n".join(map(str, seen))) + "</pre>")
    meta = {
        k: m.get(k)
        for k in ("scenario_hash", "created", "updated", "expand_version", "format_version")
        if m.get(k) is not None
    }
    parts.append(_table(pd.DataFrame([meta])) if meta else "")
    return "".join(parts)
