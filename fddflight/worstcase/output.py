"""The outputs: Table 2 (Markdown, CSV), the points table and the per-eta JSON files."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping
from typing import Any

from fddflight.evidence.encoding import csv_cell, dumps, fmt_num, fmt_seconds
from fddflight.scenario import ENVELOPE_AXES, Scenario
from fddflight.store import Location
from fddflight.worstcase.algorithm import SearchLog, WorstCaseResult
from fddflight.worstcase.space import CRITERIA

# --------------------------------------------------------------------------- outputs


def _choice_text(w: Mapping[str, Any]) -> str:
    if w.get("fault_id"):
        return f"{w['fault_id']} ({w['maneuver_id']})"
    return str(w.get("maneuver_id"))


def table2_markdown(result: WorstCaseResult, scenario: Scenario) -> str:
    """Table 2 as Markdown: criteria on Pi_N and Pi, then the worst points."""
    num, secs = fmt_num, fmt_seconds
    eps = scenario.requirements.eps
    lines = [
        f"# Table 2: worst case over the continuous envelope (scenario {scenario.name})",
        "",
        f"J_th = (1 + eps) J_f(Pi_N) with eps = {eps:g} (the grid-tuned threshold); "
        "C_RB = J_f / J_d; C_DT is the worst detection time with that J_th. Pi_N: the "
        f"campaign's grid ({len(scenario.points())} points); Pi: the continuous envelope "
        "(grid and every point the searches evaluated).",
        "",
        "| eta | alpha;beta;gamma | C_RB(Pi_N) | C_RB(Pi) | C_DT(Pi_N) | C_DT(Pi) | "
        "J_f(Pi_N) | J_f(Pi) | J_d(Pi_N) | J_d(Pi) | J_th |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in result.rows:
        spec_txt = f"{fmt_num(r['alpha'])};{fmt_num(r['beta'])};{fmt_num(r['gamma'])}"
        if r["a"] is not None:
            spec_txt += f"; a={fmt_num(r['a'])}"
        lines.append(
            f"| {r['eta']} | {spec_txt} | {num(r['C_RB_grid'], 3)} | {num(r['C_RB_cont'], 3)} | "
            f"{secs(r['C_DT_grid'])} | {secs(r['C_DT_cont'])} | {num(r['J_f_grid'])} | "
            f"{fmt_num(r['J_f_cont'])} | {fmt_num(r['J_d_grid'])} | {fmt_num(r['J_d_cont'])} | "
            f"{fmt_num(r['J_th'])} |"
        )
    lines += [
        "",
        "Worst points over Pi (value: max theta for J_f, window max of theta for J_d, "
        "detection time [s] for C_DT; found: grid, or the search that first evaluated it):",
        "",
        "| eta | criterion | value | altitude [ft] | CAS [kt] | Mach | mass [t] | CG [% MAC] | "
        "maneuver / fault | disturbance | found | run id |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in result.rows:
        for crit in CRITERIA:
            w = r["worst"].get(crit)
            if w is None:
                continue
            val = fmt_seconds(w["value"]) if crit == "C_DT" else fmt_num(w["value"])
            lines.append(
                f"| {r['eta']} | {crit} | {val} | {w['altitude_ft']:.0f} | {w['cas_kt']:.2f} | "
                f"{fmt_num(w['mach'], 3)} | {w['mass_t']:.3f} | {w['cg_mac']:.2f} | "
                f"{_choice_text(w)} | {w['disturbance_id']} | {w['found_by'] or w['source']} | "
                f"`{w['run_id']}` |"
            )
    flags = []
    for r in result.rows:
        if r["false_alarm_cont"]:
            flags.append(
                f"- {r['eta']}: J_f(Pi) = {num(r['J_f_cont'])} exceeds J_th = {num(r['J_th'])}: "
                "the grid threshold gives a false alarm somewhere in the continuous envelope."
            )
        if r["missed_cont"]:
            flags.append(
                f"- {r['eta']}: {r['missed_cont']} fault point(s) not detected with J_th "
                f"({r['missed_grid']} of them on the grid)."
            )
        if not r["searched"]:
            flags.append(f"- {r['eta']}: not searched in this call (values over the points known).")
    skipped = [s for s in result.searches if s.skipped]
    for s in skipped:
        flags.append(f"- {s.label} {s.criterion}: not searched ({s.skipped}).")
    flags += [f"- {n}" for n in result.notes]
    if flags:
        lines += ["", "Notes:", "", *flags]
    return "\n".join(lines) + "\n"


TABLE2_COLUMNS = (
    "eta",
    "alpha",
    "beta",
    "gamma",
    "a",
    "J_th",
    "C_RB_grid",
    "C_RB_cont",
    "C_DT_grid",
    "C_DT_cont",
    "J_f_grid",
    "J_f_cont",
    "J_d_grid",
    "J_d_cont",
    "false_alarm_cont",
    "missed_cont",
    "missed_grid",
)
WORST_FIELDS = (
    "value",
    "altitude_ft",
    "cas_kt",
    "mach",
    "mass_t",
    "cg_mac",
    "maneuver_id",
    "disturbance_id",
    "fault_id",
    "source",
    "found_by",
    "run_id",
)


def table2_csv(result: WorstCaseResult) -> str:
    """Table 2 as CSV: one row per eta; worst points as ``worst_<criterion>_<field>``."""
    header = list(TABLE2_COLUMNS)
    for crit in CRITERIA:
        header += [f"worst_{crit}_{f}" for f in WORST_FIELDS]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in result.rows:
        row = [csv_cell(r.get(c)) for c in TABLE2_COLUMNS]
        for crit in CRITERIA:
            pt = r["worst"].get(crit) or {}
            row += [csv_cell(pt.get(f)) for f in WORST_FIELDS]
        w.writerow(row)
    return buf.getvalue()


POINT_COLUMNS = (
    "run_id",
    "kind",
    "source",
    "found_by",
    "status",
    "reason",
    "altitude_ft",
    "cas_kt",
    "mass_t",
    "cg_mac",
    "mach",
    "maneuver_id",
    "disturbance_id",
    "fault_id",
    "eta",
    "alpha",
    "beta",
    "gamma",
    "a",
    "J_th",
    "max_theta",
    "max_theta_pre",
    "window_max",
    "t_det",
    "detected",
)


def points_table(result: WorstCaseResult) -> Any:
    """``points.parquet`` as an Arrow table: one row per (point, eta); see docs/worstcase.md."""
    import pyarrow as pa

    cols: dict[str, list[Any]] = {c: [] for c in POINT_COLUMNS}
    etas = result.archive.etas
    jth = result.archive.jth
    for p in sorted(result.archive.points.values(), key=lambda p: (p.kind, p.source, p.run_id)):
        for spec in etas:
            m = p.metrics.get(spec.label, {})
            cols["run_id"].append(p.run_id)
            cols["kind"].append(p.kind)
            cols["source"].append(p.source)
            cols["found_by"].append(p.found_by)
            cols["status"].append(p.status)
            cols["reason"].append(p.reason or None)
            for ax in ENVELOPE_AXES:
                cols[ax].append(float(p.labels[ax]))
            cols["mach"].append(p.mach)
            cols["maneuver_id"].append(p.labels["maneuver_id"])
            cols["disturbance_id"].append(p.labels["disturbance_id"])
            cols["fault_id"].append(p.labels["fault_id"])
            cols["eta"].append(spec.label)
            cols["alpha"].append(spec.alpha)
            cols["beta"].append(spec.beta)
            cols["gamma"].append(spec.gamma)
            cols["a"].append(spec.a)
            cols["J_th"].append(_finite_or_none(jth.get(spec.label)))
            for k in ("max_theta", "max_theta_pre", "window_max", "t_det"):
                v = m.get(k)
                cols[k].append(
                    None if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)
                )
            t = m.get("t_det")
            cols["detected"].append(
                None if p.kind == "free" or t is None or math.isnan(t) else bool(math.isfinite(t))
            )
    types = {
        "altitude_ft": pa.float64(),
        "cas_kt": pa.float64(),
        "mass_t": pa.float64(),
        "cg_mac": pa.float64(),
        "mach": pa.float64(),
        "alpha": pa.float64(),
        "beta": pa.float64(),
        "gamma": pa.float64(),
        "a": pa.float64(),
        "J_th": pa.float64(),
        "max_theta": pa.float64(),
        "max_theta_pre": pa.float64(),
        "window_max": pa.float64(),
        "t_det": pa.float64(),
        "detected": pa.bool_(),
    }
    arrays = {c: pa.array(v, type=types.get(c, pa.string())) for c, v in cols.items()}
    return pa.table(arrays)


def results_table(result: WorstCaseResult, scenario: Scenario) -> Any:
    """Every point under every eta as the evidence layer's per-run results table
    (:mod:`fddflight.evidence.table`; ``source`` grid or search)."""
    import pandas as pd

    from fddflight.evidence.table import RESULT_COLUMNS

    kinds = {f.id: (f.kind, float(f.onset_s)) for f in scenario.faults}
    rows = []
    archive = result.archive
    for spec in archive.etas:
        thr = archive.jth.get(spec.label)
        thr = math.nan if thr is None else float(thr)
        for p in sorted(archive.points.values(), key=lambda q: (q.kind, q.run_id)):
            m = p.metrics.get(spec.label, {})
            fault = p.kind == "fault"
            kind, onset = kinds.get(p.labels.get("fault_id"), (None, math.nan))
            t_det = m.get("t_det", math.nan) if fault else math.nan
            mt = m.get("max_theta", math.nan)
            rows.append(
                {
                    "eta": spec.label,
                    **spec.as_dict(),
                    "J_th": thr,
                    "run_id": p.run_id,
                    "source": p.source,
                    **{ax: p.labels.get(ax) for ax in ENVELOPE_AXES},
                    "mach": math.nan if p.mach is None else p.mach,
                    "maneuver_id": p.labels.get("maneuver_id"),
                    "disturbance_id": p.labels.get("disturbance_id"),
                    "fault_id": p.labels.get("fault_id"),
                    "fault_kind": kind if fault else None,
                    "onset_s": onset if fault else math.nan,
                    "is_fault": fault,
                    "max_theta": mt,
                    "max_theta_pre": m.get("max_theta_pre", math.nan) if fault else mt,
                    "window_max": m.get("window_max", math.nan) if fault else math.nan,
                    "detection_time_s": t_det,
                    "alarm": bool(math.isfinite(t_det)) if fault else bool(mt >= thr),
                }
            )
    return pd.DataFrame(rows, columns=list(RESULT_COLUMNS))


def _finite_or_none(v: Any) -> float | None:
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def write_outputs(
    result: WorstCaseResult, scenario: Scenario, out_dir: Location, summary: Mapping[str, Any]
) -> dict[str, str]:
    """table2.md/csv, points.parquet, etas/<label>.json and summary.json (atomically;
    ``out_dir`` a folder or an object-store prefix: one PUT per file there)."""
    import pyarrow.parquet as pq

    from fddflight.store import atomic_write_bytes, atomic_write_with

    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {
        "table2_md": out_dir / "table2.md",
        "table2_csv": out_dir / "table2.csv",
        "points": out_dir / "points.parquet",
        "summary": out_dir / "summary.json",
    }
    atomic_write_bytes(paths["table2_md"], table2_markdown(result, scenario).encode())
    atomic_write_bytes(paths["table2_csv"], table2_csv(result).encode())
    from fddflight.evidence.table import write_results_table

    runs_pq, runs_csv = write_results_table(results_table(result, scenario), out_dir)
    paths["per_run"], paths["per_run_csv"] = runs_pq, runs_csv
    table = points_table(result)
    atomic_write_with(paths["points"], lambda tmp: pq.write_table(table, tmp, compression="zstd"))
    etas_dir = out_dir / "etas"
    etas_dir.mkdir(exist_ok=True)
    by_label: dict[str, list[SearchLog]] = {}
    for s in result.searches:
        by_label.setdefault(s.label, []).append(s)
    for row in result.rows:
        data = {**row, "searches": [s.as_dict() for s in by_label.get(row["eta"], [])]}
        path = etas_dir / f"{row['eta']}.json"  # a named tuning's "name/problem": a subfolder
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(path, dumps(data).encode())
        paths[f"eta_{row['eta']}"] = path
    atomic_write_bytes(paths["summary"], dumps(dict(summary)).encode())
    return {k: str(v) for k, v in paths.items()}
