"""The campaign report: one self-contained HTML file, ``results/<name>/report.html``.

:func:`build_report` reads a results folder (:func:`fddflight.report.data.load_results`),
draws the figures (detection-time maps and theta plots for the nominal and every
tuned eta, the worst runs, the Pareto front), writes them as files under ``report/``
(PNG, each figure rendered once; maps also as SVG with ``svg=True``) and renders the
HTML with every image embedded as a base64 PNG, the CSS inline and no reference to any
other file or site: the file can be mailed or archived alone.

Contents, in order: the verdict of the requirements for the eta in use (as
``fddflight check``), run counts per status and the failed runs, the criteria of
every eta on the grid, Table 1 (tuning), Table 2 (worst case), the maps, the theta
plots, the Pareto front, the scenario as run (YAML) and the software versions. A
stage that has not run is shown as "not run"; a part that fails to draw is shown
with its error, the rest of the report is still written.
"""

from __future__ import annotations

import datetime as _dt
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from fddflight.evidence import LabelledEta
from fddflight.progress import Progress
from fddflight.report.data import (
    EtaEvaluation,
    ReportInputError,
    Results,
    all_etas,
    choose_eta,
    evaluate_eta,
    load_results,
)
from fddflight.report.htmlbits import (
    CSS,
    _error,
    _esc,
    _img,
    _not_run,
    _png_b64,
    _slug,
    _table,
)
from fddflight.report.sections import (
    _runs_section,
    _scenario_yaml,
    _verdict_section,
    _versions_section,
)
from fddflight.store import Location, as_disk_full, location

__all__ = ["ReportOutput", "build_report", "render_html", "report_etas"]

REPORT_FILE = "report.html"
FIG_DIR = "report"


@dataclass
class ReportOutput:
    """What :func:`build_report` wrote."""

    html: Location
    figures: list[Location] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)  # parts not drawn, and why
    excluded: list[str] = field(default_factory=list)  # runs left out of the criteria, why

    def summary(self) -> str:
        extra = f", {len(self.notes)} part(s) not drawn" if self.notes else ""
        return f"{self.html.name}, {len(self.figures)} figure files{extra}"


# --------------------------------------------------------------------------- pieces


def _raise_if_disk_full(exc: BaseException) -> None:
    """A full disk stops the report (one line, exit 3) instead of becoming a note."""
    full = as_disk_full(exc)
    if full is not None:
        raise full from None
    if getattr(exc, "stop_execution", False):
        raise exc  # the store cannot be reached (object store): nothing more can be drawn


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


# --------------------------------------------------------------------------- build


def build_report(
    root: str | os.PathLike[str] | Location,
    out: str | os.PathLike[str] | Location | None = None,
    *,
    problem: str | None = None,
    eta: str | None = None,
    dpi: int = 110,
    bins: str = "requirement",
    quiet: bool = True,
    svg: bool = False,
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
    svg : bool
        Also write each map as SVG (vector; the report embeds PNG either way).
    quiet : bool
        No progress (a bar on a terminal, a line every few seconds in a log).
    bins : "requirement" or "paper"
        The maps' colour bins: the requirement's (up to t_req/2, t_req, t_d, over t_d,
        missed) or the paper's (1, 2, 3, 6 s).

    Raises
    ------
    ReportInputError
        The folder is not a results folder, or an unknown problem / bad eta.
    """
    from fddflight.report.mapdraw import draw_detection_time_map, save_figure
    from fddflight.report.maps import (
        DEFAULT_PANELS,
        PAPER_BINS,
        bin_counts,
        detection_time_map_data,
        grid_points,
        requirement_bins,
        worstcase_points,
    )
    from fddflight.report.requirements import check_requirements
    from fddflight.report.theta import draw_pareto, draw_theta_plot, pareto_data, theta_plot_data
    from fddflight.store import atomic_write_bytes

    results = load_results(root)
    root = results.root
    figdir = root / FIG_DIR
    output = ReportOutput(location(out) if out is not None else root / REPORT_FILE)
    sc = results.scenario
    traces = results.traces()
    output.excluded = [e.text() for e in traces.excluded]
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
    try:
        from fddflight.report.montecarlo import montecarlo_section

        mc_html, mc_files, mc_notes = montecarlo_section(root, sc, figdir / "montecarlo", dpi)
        output.figures += mc_files
        output.notes += mc_notes
    except Exception as exc:  # noqa: BLE001 - one section must not sink the report
        output.notes.append(f"montecarlo: {exc}")
        mc_html = _error("The Monte Carlo section", exc)
    sections.append(("montecarlo", "Monte Carlo: probabilities with confidence bounds", mc_html))

    # figures: maps (all faults, then one per class), theta plots, worst runs, Pareto
    n_kinds = len({f.kind for f in sc.faults})
    n_figs = 2 * len(evals) + (n_kinds if n_kinds > 1 else 0) + 3 + len(results.tunings)
    bar = Progress(n_figs, f"report {results.name}", unit="figure", quiet=quiet)

    def _saved(files: list[Location]) -> None:
        output.figures.extend(files)
        bar.update(1)

    # maps
    env = {ax: sc.envelope.range(ax) for ax in ("altitude_ft", "cas_kt", "mass_t", "cg_mac")}
    kind_of = {f.id: f.kind for f in sc.faults}
    kinds = list(
        dict.fromkeys(kind_of[f] for f in traces.fault_info.get("fault_id", []) if f in kind_of)
    )
    req = sc.requirements
    if bins == "paper":
        map_bins, bins_text = PAPER_BINS, "the paper's bins (Fig. 2/3: 1, 2, 3, 6 s)"
    else:
        map_bins = requirement_bins(float(req.detection_time_s), float(req.t_d_s))
        bins_text = (
            f"bins that follow the requirement (t_req = {req.detection_time_s:g} s, "
            f"t_d = {req.t_d_s:g} s; the paper's 1-2-3-6 s bins with "
            "<code>fddflight report --bins paper</code>)"
        )
    map_parts = [
        "<p>Detection time of every evaluated fault case (grid runs: squares; worst-case "
        f"search points: dots; a miss: black cross) for each eta, in {bins_text}. One row "
        "of panels per disturbance, so calm air and turbulence never share a point; "
        "dashed: the envelope (on the Mach panels its constant-CAS limits), axis ranges "
        "from the envelope. Cases at one place (the grid's maneuvers and faults at one "
        "envelope point) are spread over a small lattice around it, fastest top left; a "
        "panel with more than 400 cases shows the worst case per cell (its bin, and the "
        "number of cases in the cell). One map over all fault runs (the set C_DT is "
        "taken over) for each eta"
        + (", then one per fault class for the eta in use" if len(kinds) > 1 else "")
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
            all_pts = detection_time_map_data(pd.concat(pts, ignore_index=True), bins=map_bins)
            all_pts["fault_kind"] = all_pts["fault_id"].map(kind_of) if len(all_pts) else []
        except Exception as exc:  # noqa: BLE001 - one figure must not sink the report
            _raise_if_disk_full(exc)
            output.notes.append(f"map {label}: {exc}")
            map_parts.append(_error(f"The map for {label}", exc))
            continue
        per_class = len(kinds) > 1 and ev.choice.eta == in_use.eta  # figures cost time
        subsets = [("all faults", None)] + ([(k, k) for k in kinds] if per_class else [])
        for what, kind in subsets:
            try:
                data = all_pts if kind is None else all_pts[all_pts["fault_kind"] == kind]
                data.attrs = dict(all_pts.attrs)
                worst = float(data["detection_time_s"].max()) if len(data) else math.nan
                worst_txt = "a miss" if worst == math.inf else f"{worst:.3g} s"
                title = (
                    f"Detection times ({what}), eta {ev.choice.describe()}: "
                    f"J_th {ev.J_th:.4g}, worst {worst_txt}, {len(data)} cases"
                )
                fig = draw_detection_time_map(
                    data,
                    DEFAULT_PANELS,
                    title,
                    envelope=env,
                    facet_order=[d.id for d in sc.disturbances],
                )
                stem = f"detection_time_{_slug(label)}" + ("" if kind is None else f"_{kind}")
                formats = ("png", "svg") if svg else ("png",)
                files = save_figure(fig, figdir / "maps" / stem, formats, dpi=dpi)
                _saved(files)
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
                _raise_if_disk_full(exc)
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
            _saved(files)
            theta_parts.append(
                f"<figure>{_img(_png_b64(files[0]), 'theta ' + label)}<figcaption>"
                f"J_f {ev.J_f:.4g}, J_d {ev.J_d:.4g}, J_th {ev.J_th:.4g}</figcaption></figure>"
            )
        except Exception as exc:  # noqa: BLE001
            _raise_if_disk_full(exc)
            output.notes.append(f"theta plot {label}: {exc}")
            theta_parts.append(_error(f"The theta plot for {label}", exc))
    if not evals:
        theta_parts.append("<p class='na'>No criteria evaluated: no theta plots.</p>")
    sections.append(("theta", "theta plots", "".join(theta_parts)))

    # the worst runs of the eta in use, signal by signal
    worst_parts = []
    ev_use = next((ev for ev in evals if ev.choice.eta == in_use.eta), None)
    if ev_use is not None:
        from fddflight.report.runplot import plot_run_file, worst_rows

        by_id = {str(r["run_id"]): r for r in results.runs.to_dict("records")}
        for role, row in worst_rows(ev_use.table):
            rec = by_id.get(str(row["run_id"]))
            try:
                if rec is None:
                    raise ReportInputError(f"run {row['run_id']} has no record")
                files = plot_run_file(
                    results,
                    rec,
                    ev_use.choice,
                    ev_use.J_th,
                    figdir / "runs" / _slug(str(row["run_id"])),
                    dpi=dpi,
                )
                _saved(files)
                alt = f"{role}: {row['run']}"
                worst_parts.append(
                    f"<figure>{_img(_png_b64(files[0]), alt)}<figcaption>"
                    f"{_esc(role)}: {_esc(row['run'])} (eta {_esc(ev_use.choice.label)}, "
                    f"J_th {ev_use.J_th:.4g}; <code>fddflight plot DIR {_esc(row['run_id'])}"
                    "</code>)</figcaption></figure>"
                )
            except Exception as exc:  # noqa: BLE001
                output.notes.append(f"run plot {row['run_id']}: {exc}")
                worst_parts.append(_error(f"The run plot of {row['run']}", exc))
    if not worst_parts:
        worst_parts.append("<p class='na'>No criteria evaluated: no run plots.</p>")
    sections.append(("worst_runs", "Worst runs of the eta in use", "".join(worst_parts)))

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
            _saved(files)
            front = pdata[pdata["front"]]
            pareto_parts.append(
                f"<h3>{_esc(folder.title)}</h3><figure>"
                f"{_img(_png_b64(files[0]), 'Pareto front ' + folder.rel)}"
                f"<figcaption>{len(front)} non-dominated of {len(pdata)} points"
                "</figcaption></figure>"
                "<details><summary>front points</summary>" + _table(front) + "</details>"
            )
        except Exception as exc:  # noqa: BLE001
            _raise_if_disk_full(exc)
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

    bar.close()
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
