"""The campaign report: one self-contained HTML file, ``results/<name>/report.html``.

:func:`build_report` reads a results folder (:func:`fddflight.report.data.load_results`),
draws the figures (detection-time maps and theta plots for the nominal and every
tuned eta, the Pareto front), writes them as files under ``report/`` (maps as PNG
and SVG) and renders the HTML with every image embedded as a base64 PNG, the CSS
inline and no reference to any other file or site: the file can be mailed or
archived alone.

Contents, in order: the verdict of the requirements for the eta in use (as
``fddflight check``), run counts per status and the failed runs, the criteria of
every eta on the grid, Table 1 (tuning), Table 2 (worst case), the maps, the theta
plots, the Pareto front, the scenario as run (YAML) and the software versions. A
stage that has not run is shown as "not run"; a part that fails to draw is shown
with its error, the rest of the report is still written.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from fddflight.evidence import LabelledEta
from fddflight.evidence.encoding import fmt_num
from fddflight.report.data import (
    EtaEvaluation,
    ReportInputError,
    Results,
    all_etas,
    choose_eta,
    evaluate_eta,
    load_results,
)

__all__ = ["ReportOutput", "build_report", "render_html", "report_etas"]

REPORT_FILE = "report.html"
FIG_DIR = "report"


@dataclass
class ReportOutput:
    """What :func:`build_report` wrote."""

    html: Path
    figures: list[Path] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)  # parts not drawn, and why

    def summary(self) -> str:
        extra = f", {len(self.notes)} part(s) not drawn" if self.notes else ""
        return f"{self.html.name}, {len(self.figures)} figure files{extra}"


# --------------------------------------------------------------------------- pieces


def _esc(x: Any) -> str:
    return html.escape(str(x), quote=True)


def _png_b64(path: Path) -> str:
    return base64.b64encode(path.read_bytes()).decode("ascii")


def _img(b64: str, alt: str) -> str:
    return f'<img alt="{_esc(alt)}" src="data:image/png;base64,{b64}">'


def _table(df: pd.DataFrame | None, *, digits: int = 4) -> str:
    if df is None or not len(df.columns):
        return "<p class='na'>empty</p>"

    def fmt(v: Any) -> str:
        if isinstance(v, float | np.floating):
            return fmt_num(v, digits, nan="-")  # the one number format of every output
        return str(v)

    head = "".join(f"<th>{_esc(c)}</th>" for c in df.columns)
    body = []
    for row in df.itertuples(index=False):
        body.append("<tr>" + "".join(f"<td>{_esc(fmt(v))}</td>" for v in row) + "</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def _not_run(what: str, how: str = "") -> str:
    return f"<p class='na'>{_esc(what)}: not run{(' (' + _esc(how) + ')') if how else ''}.</p>"


def _error(what: str, exc: BaseException) -> str:
    return (
        f"<p class='err'>{_esc(what)} could not be drawn: {_esc(type(exc).__name__)}: "
        f"{_esc(str(exc).splitlines()[0] if str(exc) else '')}</p>"
    )


def _slug(label: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in label)


CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:2em auto;
max-width:1200px;padding:0 1em;color:#222;line-height:1.4}
h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:2em}
table{border-collapse:collapse;margin:.5em 0;font-size:.88em}
th,td{border:1px solid #ccc;padding:.2em .5em;text-align:right}
th{background:#f0f0f0}td:first-child,th:first-child{text-align:left}
.pass{color:#0a6b0a;font-weight:bold}.fail{color:#b00;font-weight:bold}.skip{color:#777}
.na{color:#777;font-style:italic}.err{color:#b00}
pre{background:#f7f7f7;border:1px solid #ddd;padding:.6em;overflow:auto;font-size:.8em;
max-height:40em}img{max-width:100%;height:auto;border:1px solid #eee}
nav a{margin-right:1em}figure{margin:1em 0}figcaption{font-size:.85em;color:#555}
"""


def _inline(text: str) -> str:
    """Escaped text with Markdown `code` and **bold** spans."""
    out = _esc(text)
    out = re.sub(r"`([^`]+)`", r"<code>\1</code>", out)
    return re.sub(r"\*\*([^*]+)\*\*", r"<b>\1</b>", out)


#: the columns of a stage's CSV table the report shows first (all columns follow,
#: collapsed); the stage writes data, the report renders it
TABLE1_SHOWN = ("opt", "problem", "criteria", "alpha_beta_gamma", "C_RB", "C_DT_s", "C_LF")
TABLE2_SHOWN = (
    "eta",
    "alpha",
    "beta",
    "gamma",
    "C_RB_grid",
    "C_RB_cont",
    "C_DT_grid",
    "C_DT_cont",
    "J_f_grid",
    "J_f_cont",
    "J_th",
)


def _stage_table(csv: pd.DataFrame | None, shown: Sequence[str], csv_name: str) -> str | None:
    """A stage's table rendered from its CSV: the ``shown`` columns, then every column in
    a collapsed block; None when the stage did not write it."""
    if csv is None:
        return None
    cols = [c for c in shown if c in csv.columns]
    if "C_LF" in cols and csv["C_LF"].isna().all():
        cols.remove("C_LF")
    out = _table(csv[cols]) if cols else ""
    return (
        out + f"<details><summary>all columns ({_esc(csv_name)})</summary>{_table(csv)}</details>"
    )


# --------------------------------------------------------------------------- etas


def report_etas(results: Results) -> list[LabelledEta]:
    """The etas the report draws: the scenario's, the nominal one, then every tuned
    one (:func:`fddflight.report.data.all_etas`: equal ones merged)."""
    return all_etas(results)


def _criteria_table(evals: Sequence[EtaEvaluation], n_free: int, n_fault: int) -> pd.DataFrame:
    rows = []
    for ev in evals:
        e = ev.choice.eta
        n_false = int(np.count_nonzero(np.asarray(ev.free_max) >= ev.J_th))
        n_missed = int(np.count_nonzero(~np.isfinite(ev.detection_times)))
        rows.append(
            {
                "eta": " = ".join(ev.choice.labels),
                "alpha": e.alpha,
                "beta": e.beta,
                "gamma [1/s]": e.gamma,
                "a [1/s]": math.nan if e.a is None else e.a,
                "J_f": ev.J_f,
                "J_d": ev.J_d,
                "C_RB": ev.C_RB,
                "J_th": ev.J_th,
                "C_DT [s]": ev.C_DT,
                "false alarms": f"{n_false}/{n_free}",
                "missed": f"{n_missed}/{n_fault}",
                "source": ev.choice.source,
            }
        )
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------- sections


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
        parts.append(f"<h3>Runs not ok ({len(bad)})</h3>")
        parts.append(_table(bad[cols].head(200)))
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


# --------------------------------------------------------------------------- build


def build_report(
    root: str | Path,
    out: str | Path | None = None,
    *,
    problem: str | None = None,
    eta: str | None = None,
    dpi: int = 110,
) -> ReportOutput:
    """Draw every figure and write the self-contained HTML report.

    Parameters
    ----------
    root : path
        The results folder.
    out : path, optional
        The HTML file (default ``<root>/report.html``). Figure files go to
        ``<root>/report/`` either way.
    problem, eta : str, optional
        The eta whose requirement verdict heads the report (as ``fddflight check``).
    dpi : int
        Resolution of the PNG files.

    Raises
    ------
    ReportInputError
        The folder is not a results folder, or an unknown problem / bad eta.
    """
    from fddflight.report.maps import (
        DEFAULT_PANELS,
        bin_counts,
        detection_time_map_data,
        draw_detection_time_map,
        grid_points,
        save_figure,
        worstcase_points,
    )
    from fddflight.report.requirements import check_requirements
    from fddflight.report.theta import draw_pareto, draw_theta_plot, pareto_data, theta_plot_data
    from fddflight.store import atomic_write_bytes

    results = load_results(root)
    root = results.root
    figdir = root / FIG_DIR
    output = ReportOutput(Path(out) if out is not None else root / REPORT_FILE)
    sc = results.scenario
    traces = results.traces()
    sections: list[tuple[str, str, str]] = []  # (anchor, title, html)

    # verdict
    in_use = choose_eta(results, problem=problem, eta=eta)
    try:
        check = check_requirements(results, in_use)
        verdict_html = _verdict_section(check)
    except ReportInputError as exc:
        verdict_html = f"<p class='fail'>Not checked: {_esc(exc)}</p>"
    sections.append(("verdict", "Requirements", verdict_html))
    sections.append(("runs", "Runs", _runs_section(results, [e.text() for e in traces.excluded])))

    # criteria of every eta on the grid
    evals: list[EtaEvaluation] = []
    etas = report_etas(results)
    if all(in_use.eta != c.eta for c in etas):
        etas.append(in_use)
    if traces.has_both:
        for c in etas:
            try:
                evals.append(evaluate_eta(traces, c, sc))
            except (ValueError, ReportInputError) as exc:
                output.notes.append(f"criteria for {c.label}: {exc}")
        n_free, n_fault = len(traces.free_info), len(traces.fault_info)
        crit_html = (
            "<p>Recomputed offline from the stored traces (theta from y and u for each eta; "
            f"J_th = (1 + eps) J_f of the grid, eps = {sc.requirements.eps:g}; t_d = "
            f"{sc.requirements.t_d_s:g} s; {n_free} fault-free and {n_fault} fault runs).</p>"
            + _table(_criteria_table(evals, n_free, n_fault))
        )
    else:
        crit_html = "<p class='na'>No fault-free and fault traces to evaluate.</p>"
    sections.append(("criteria", "Criteria on the grid", crit_html))

    # tables 1 (one per tuning), the tunings side by side, table 2
    t1_parts = []
    for folder in results.tunings:
        part = _stage_table(folder.table1, TABLE1_SHOWN, f"{folder.rel}/table1.csv")
        if part is not None:
            t1_parts.append(f"<h3>{_esc(folder.title)}</h3>{part}")
    if not t1_parts:
        t1_parts.append(_not_run("Tuning", "stage 'tune'; or fddflight tune DIR [--name NAME]"))
    sections.append(("table1", "Table 1: tuning on the grid", "".join(t1_parts)))
    if evals:
        from fddflight.report.tunings import comparison_table

        n_tunings = len(results.tunings)
        cmp_html = (
            f"<p>Every eta of the folder side by side ({n_tunings} tuning folder(s): "
            "<code>tuning/</code> and <code>tunings/NAME/</code> of <code>fddflight tune DIR "
            "--name NAME</code>); grid criteria recomputed from the stored traces, C_LF from "
            "the tuning file, continuous values from Table 2 when the worst case ran.</p>"
            + _table(comparison_table(results, evals))
        )
        sections.append(("tunings", "Tunings side by side", cmp_html))
    t2 = _stage_table(results.table2, TABLE2_SHOWN, "worstcase/table2.csv")
    if t2 is None:
        t2 = _not_run("Worst-case search", "stage 'worstcase'; or fddflight worstcase DIR")
    sections.append(("table2", "Table 2: worst case over the continuous envelope", t2))

    # maps
    env = {ax: sc.envelope.range(ax) for ax in ("altitude_ft", "cas_kt", "mass_t", "cg_mac")}
    kind_of = {f.id: f.kind for f in sc.faults}
    kinds = list(
        dict.fromkeys(kind_of[f] for f in traces.fault_info.get("fault_id", []) if f in kind_of)
    )
    map_parts = [
        "<p>Detection time of every evaluated fault case (grid runs: squares; worst-case "
        "search points: dots) for each eta, in the paper's bins (Fig. 2/3): green &le; 1 s, "
        "blue 1-2 s, cyan 2-3 s, yellow 3-6 s, red &gt; 6 s, black x missed. Cases at one "
        "place (the grid's maneuvers, disturbances and faults at one envelope point, "
        "points differing only in the axes not shown) are spread over a small lattice "
        "around it, fastest top left. Dashed: the envelope. One map over all fault runs "
        "(the set C_DT is taken over)"
        + (", then one per fault class" if len(kinds) > 1 else "")
        + ".</p>"
    ]
    grid_ids = set(traces.fault_info["run_id"].astype(str)) if len(traces.info) else set()
    for ev in evals:
        label = ev.choice.label
        try:
            pts = [grid_points(ev.table)]
            search = worstcase_points(results.worstcase_points, ev.choice.labels, grid_ids)
            if len(search):
                pts.append(search)
            all_pts = detection_time_map_data(pd.concat(pts, ignore_index=True))
            all_pts["fault_kind"] = all_pts["fault_id"].map(kind_of) if len(all_pts) else []
        except Exception as exc:  # noqa: BLE001 - one figure must not sink the report
            output.notes.append(f"map {label}: {exc}")
            map_parts.append(_error(f"The map for {label}", exc))
            continue
        subsets = [("all faults", None)] + ([(k, k) for k in kinds] if len(kinds) > 1 else [])
        for what, kind in subsets:
            try:
                data = all_pts if kind is None else all_pts[all_pts["fault_kind"] == kind]
                worst = float(data["detection_time_s"].max()) if len(data) else math.nan
                worst_txt = "a miss" if worst == math.inf else f"{worst:.3g} s"
                title = (
                    f"Detection times ({what}), eta {ev.choice.describe()}: "
                    f"J_th {ev.J_th:.4g}, worst {worst_txt}, {len(data)} cases"
                )
                fig = draw_detection_time_map(data, DEFAULT_PANELS, title, envelope=env)
                stem = f"detection_time_{_slug(label)}" + ("" if kind is None else f"_{kind}")
                files = save_figure(fig, figdir / "maps" / stem, dpi=dpi)
                output.figures += files
                names = ", ".join(str(p.relative_to(root)) for p in files)
                counts = bin_counts(data)
                n_search = int((data["source"] == "search").sum())
                map_parts.append(
                    f"<figure>{_img(_png_b64(files[0]), f'map {label} {what}')}"
                    f"<figcaption>{_esc(ev.choice.describe())}, {_esc(what)}: "
                    + _esc(", ".join(f"{k} {v}" for k, v in counts.items()))
                    + f"; {n_search} search points. Files: {_esc(names)}</figcaption></figure>"
                )
            except Exception as exc:  # noqa: BLE001
                output.notes.append(f"map {label} {what}: {exc}")
                map_parts.append(_error(f"The map for {label} ({what})", exc))
    if not evals:
        map_parts.append("<p class='na'>No criteria evaluated: no maps.</p>")
    if results.worstcase_points is None:
        map_parts.append(_not_run("Worst-case search points", "grid runs only"))
    sections.append(("maps", "Detection-time envelope maps", "".join(map_parts)))

    # theta plots
    theta_parts = []
    for ev in evals:
        label = ev.choice.label
        try:
            data = theta_plot_data(
                traces.trace_set, ev.criteria, ev.runs, title=f"theta, eta {ev.choice.describe()}"
            )
            fig = draw_theta_plot(data)
            files = save_figure(fig, figdir / "theta" / f"theta_{_slug(label)}", ("png",), dpi=dpi)
            output.figures += files
            theta_parts.append(
                f"<figure>{_img(_png_b64(files[0]), 'theta ' + label)}<figcaption>"
                f"J_f {ev.J_f:.4g}, J_d {ev.J_d:.4g}, J_th {ev.J_th:.4g}</figcaption></figure>"
            )
        except Exception as exc:  # noqa: BLE001
            output.notes.append(f"theta plot {label}: {exc}")
            theta_parts.append(_error(f"The theta plot for {label}", exc))
    if not evals:
        theta_parts.append("<p class='na'>No criteria evaluated: no theta plots.</p>")
    sections.append(("theta", "theta plots", "".join(theta_parts)))

    # Pareto front of each tuning
    pareto_parts = []
    marked = {ev.choice.label: (ev.C_RB, ev.C_DT) for ev in evals}
    for folder in results.tunings:
        if folder.pareto is None:
            continue
        try:
            pdata = pareto_data(folder.pareto)
            fig = draw_pareto(
                pdata,
                required_cdt_s=float(sc.requirements.detection_time_s),
                marked=marked,
                title=f"Pareto front C_RB against C_DT (grid), {folder.title}",
            )
            stem = "pareto" if folder.name is None else f"pareto_{_slug(folder.name)}"
            files = save_figure(fig, figdir / stem, ("png",), dpi=dpi)
            output.figures += files
            front = pdata[pdata["front"]]
            pareto_parts.append(
                f"<h3>{_esc(folder.title)}</h3><figure>"
                f"{_img(_png_b64(files[0]), 'Pareto front ' + folder.rel)}"
                f"<figcaption>{len(front)} non-dominated of {len(pdata)} points"
                "</figcaption></figure>"
                "<details><summary>front points</summary>" + _table(front) + "</details>"
            )
        except Exception as exc:  # noqa: BLE001
            output.notes.append(f"pareto {folder.rel}: {exc}")
            pareto_parts.append(_error(f"The Pareto front of {folder.title}", exc))
    if not pareto_parts:
        pareto_parts.append(_not_run("Pareto front (tuning/pareto.csv)"))
    sections.append(("pareto", "Pareto front", "".join(pareto_parts)))

    # scenario and versions
    try:
        scen = f"<pre>{_esc(_scenario_yaml(results))}</pre>"
    except Exception as exc:  # noqa: BLE001
        scen = _error("The scenario", exc)
    sections.append(("scenario", f"Scenario {results.name} (as run)", scen))
    sections.append(("versions", "Versions", _versions_section(results)))

    text = render_html(results, sections)
    output.html.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(output.html, text.encode("utf-8"))
    return output


def render_html(results: Results, sections: Sequence[tuple[str, str, str]]) -> str:
    """The page around the sections ``(anchor, title, body html)``."""
    now = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    desc = results.scenario.description or ""
    nav = "".join(f'<a href="#{_esc(a)}">{_esc(t)}</a>' for a, t, _ in sections)
    body = "".join(
        f'<section id="{_esc(a)}"><h2>{_esc(t)}</h2>{h}</section>' for a, t, h in sections
    )
    return (
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        f"<title>fddflight report: {_esc(results.name)}</title><style>{CSS}</style></head>"
        f"<body><h1>fddflight report: {_esc(results.name)}</h1>"
        f"<p>{_esc(desc)}</p><p>Results folder <code>{_esc(results.root)}</code>; "
        f"report written {now}.</p><nav>{nav}</nav>{body}</body></html>\n"
    )
