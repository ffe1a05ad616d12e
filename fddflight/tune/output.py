"""The tuning's files under ``results/<name>/tuning/`` (documented in ``docs/tuning.md``).

A named tuning (``fddflight tune DIR --name NAME``) writes the same files under
``results/<name>/tunings/<NAME>/``. A tuning's folder is written whole into a hidden
staging folder beside it and then swapped in (:func:`publish_dir`), so a folder never
mixes files of two tunings and no stale ``<problem>.json`` survives a re-tune.

    tuning/nominal.json        the scenario's own eta (the paper's "none" row)
    tuning/<problem>.json      one per solved problem (min_crb, min_cdt, min_clf, weighted)
    tuning/table1.md           Table 1 as Markdown
    tuning/table1.csv          Table 1 as CSV
    tuning/pareto.csv          non-dominated (C_RB, C_DT[, C_LF]) points of the search

    tuning/per_run.parquet     every grid run under every eta of Table 1 (and .csv):
                               :mod:`fddflight.evidence.table`

Every file is written atomically (temporary name, fsync, rename), in the one encoding
of :mod:`fddflight.evidence.encoding`: strict JSON with infinity as ``"inf"`` (``C_DT:
"inf"`` means a fault run was missed) and NaN as ``null`` (``C_LF: null``: not
computed or, with ``C_LF_detail`` status ``above_bracket``, not detected at the
bracket's top); CSV cells empty for none, ``inf``, every digit of a float.
"""

from __future__ import annotations

import csv
import ctypes
import datetime as _dt
import io
import math
import os
import secrets
import shutil
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fddflight.evidence.encoding import csv_cell, dumps, fmt_num
from fddflight.fdd.criteria import Criteria, Eta, TraceSet
from fddflight.store import ObjectPath, atomic_write_bytes, location, mirror_dir, software_versions
from fddflight.tune.clf import ClfResult

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "PARETO_COLUMNS",
    "TABLE_COLUMNS",
    "TUNING_DIR",
    "criteria_document",
    "format_table1",
    "publish_dir",
    "staging_dir",
    "table_row",
    "write_json",
    "write_pareto",
    "write_table1",
]

TUNING_DIR = "tuning"
FORMAT = "fddflight-tuning"
FORMAT_VERSION = 1
#: columns of table1.csv, in order
TABLE_COLUMNS = (
    "opt",
    "problem",
    "criteria",
    "alpha_beta_gamma",
    "alpha",
    "beta",
    "gamma",
    "a",
    "beta_over_alpha",
    "C_RB",
    "C_DT_s",
    "C_LF",
    "C_LF_status",
    "feasible",
    "missed",
    "J_f",
    "J_d",
    "J_th",
)
#: columns of pareto.csv, in order
PARETO_COLUMNS = (
    "front",
    "source",
    "alpha",
    "beta",
    "gamma",
    "a",
    "beta_over_alpha",
    "C_RB",
    "C_DT_s",
    "C_LF",
    "missed",
    "feasible",
)
TOP = 5


def _f(x: Any) -> float | None:
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _label(ts: TraceSet, row: int) -> dict[str, Any]:
    lab = dict(ts.labels[row]) if ts.labels is not None else {}
    lab["run_id"] = ts.run_ids[row]
    return lab


def _short(lab: Mapping[str, Any]) -> dict[str, Any]:
    keys = (
        "run_id",
        "maneuver_id",
        "disturbance_id",
        "fault_id",
        "altitude_ft",
        "cas_kt",
        "mass_t",
        "cg_mac",
    )
    return {k: lab.get(k) for k in keys if k in lab}


def _group_max(ts: TraceSet, rows: np.ndarray, values: np.ndarray, key: str) -> dict[str, float]:
    out: dict[str, float] = {}
    if ts.labels is None:
        return out
    for r, v in zip(rows.tolist(), values.tolist(), strict=True):
        k = str(ts.labels[r].get(key))
        out[k] = max(out.get(k, -math.inf), v)
    return dict(sorted(out.items()))


def eta_dict(eta: Eta) -> dict[str, float | None]:
    return {"alpha": eta.alpha, "beta": eta.beta, "gamma": eta.gamma, "a": eta.a}


def beta_over_alpha(eta: Eta) -> float | None:
    return eta.beta / eta.alpha if eta.alpha > 0 else None


def criteria_document(
    problem: str,
    eta: Eta,
    crit: Criteria,
    ts: TraceSet,
    *,
    equation: int | None = None,
    title: str = "",
    criteria_used: Sequence[str] = (),
    feasible: bool | None = None,
    crb_max: float = 1.0,
    clf: ClfResult | None = None,
    clf_info: Mapping[str, Any] | None = None,
    parameters: Mapping[str, Any] | None = None,
    at_bounds: Mapping[str, str] | None = None,
    optimizer: Mapping[str, Any] | None = None,
    traces: Mapping[str, Any] | None = None,
    scenario: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The JSON document of one ``eta`` (``tuning/<problem>.json``; keys in ``docs/tuning.md``)."""
    nf = ts.n_free
    free_rows = np.arange(nf)
    fault_rows = np.arange(nf, ts.n_runs)
    times = np.asarray(crit.detection_times)
    free_max = np.asarray(crit.free_max)
    wmax = np.asarray(crit.window_max)
    top_free = np.argsort(-free_max, kind="stable")[:TOP]
    low_fault = np.argsort(wmax, kind="stable")[:TOP]
    slow = np.argsort(-np.where(np.isfinite(times), times, np.inf), kind="stable")[:TOP]
    by_fault: dict[str, dict[str, Any]] = {}
    if ts.labels is not None:
        for j, r in enumerate(fault_rows.tolist()):
            fid = str(ts.labels[r].get("fault_id"))
            ent = by_fault.setdefault(fid, {"J_d": math.inf, "C_DT": 0.0, "missed": 0, "runs": 0})
            ent["J_d"] = min(ent["J_d"], float(wmax[j]))
            ent["C_DT"] = max(ent["C_DT"], float(times[j]))
            ent["missed"] += int(not math.isfinite(times[j]))
            ent["runs"] += 1
    if feasible is None:
        feasible = bool(crit.C_RB <= crb_max)
    doc: dict[str, Any] = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "problem": problem,
        "equation": equation,
        "title": title,
        "criteria_used": list(criteria_used),
        "scenario": dict(scenario or {}),
        "eta": eta_dict(eta),
        "beta_over_alpha": beta_over_alpha(eta),
        "parameters": None if parameters is None else dict(parameters),
        "at_bounds": None if at_bounds is None else dict(at_bounds),
        "feasible": bool(feasible),
        "crb_max": float(crb_max),
        "criteria": {
            "J_f": crit.J_f,
            "J_d": crit.J_d,
            "J_th": crit.J_th,
            "C_RB": crit.C_RB,
            "C_DT": crit.C_DT,
            "missed": crit.missed,
            "n_free": ts.n_free,
            "n_fault": ts.n_fault,
            "t_d_s": crit.t_d,
            "eps": crit.eps,
            "C_LF": None if clf is None else clf.C_LF,
            "C_LF_detail": None if clf is None else {**clf.as_dict(), **dict(clf_info or {})},
        },
        "worst_runs": {
            "J_f": {**_short(_label(ts, crit.worst_free)), "max_theta": crit.J_f},
            "J_d": {**_short(_label(ts, crit.worst_fault)), "window_max_theta": crit.J_d},
            "C_DT": {
                **_short(_label(ts, crit.slowest_fault)),
                "detection_time_s": crit.C_DT,
            },
            "free_top": [
                {**_short(_label(ts, int(free_rows[i]))), "max_theta": float(free_max[i])}
                for i in top_free
            ],
            "fault_bottom": [
                {**_short(_label(ts, int(fault_rows[i]))), "window_max_theta": float(wmax[i])}
                for i in low_fault
            ],
            "slowest": [
                {**_short(_label(ts, int(fault_rows[i]))), "detection_time_s": float(times[i])}
                for i in slow
            ],
        },
        "missed_runs": [
            ts.run_ids[int(fault_rows[i])] for i in np.flatnonzero(~np.isfinite(times))
        ],
        "by_maneuver": _group_max(ts, free_rows, free_max, "maneuver_id"),
        "by_disturbance": _group_max(ts, free_rows, free_max, "disturbance_id"),
        "by_fault": by_fault,
        "traces": dict(traces or {}),
        "optimizer": None if optimizer is None else dict(optimizer),
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "versions": software_versions(),
    }
    return doc


def write_json(path: Path, doc: Mapping[str, Any]) -> Path:
    """Strict JSON in the one encoding (``inf`` as ``"inf"``), written atomically."""
    path = location(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, dumps(dict(doc)).encode())
    return path


# --------------------------------------------------------------------------- Table 1


def _num(x: Any, digits: int = 3) -> str:
    """A Table 1 cell: :func:`~fddflight.evidence.encoding.fmt_num`, empty when none."""
    return "" if x is None or (isinstance(x, float) and math.isnan(x)) else fmt_num(x, digits)


def abg(eta: Eta) -> str:
    """``alpha;beta;gamma`` as in the paper's Table 1 (gamma ``-`` when beta is 0)."""
    gamma = "-" if eta.beta == 0 else _num(eta.gamma)
    text = f"{_num(eta.alpha)};{_num(eta.beta)};{gamma}"
    return text


def table_row(opt: str, doc: Mapping[str, Any]) -> dict[str, Any]:
    """One row of Table 1 from a criteria document."""
    c = doc["criteria"]
    e = Eta.coerce(doc["eta"])
    return {
        "opt": opt,
        "problem": doc["problem"],
        "criteria": ", ".join(doc["criteria_used"]) or "none",
        "alpha_beta_gamma": abg(e) + ("" if e.a is None else f" (a {_num(e.a)})"),
        "alpha": e.alpha,
        "beta": e.beta,
        "gamma": e.gamma,
        "a": e.a,
        "beta_over_alpha": doc.get("beta_over_alpha"),
        "C_RB": c["C_RB"],
        "C_DT_s": c["C_DT"],
        "C_LF": c.get("C_LF"),
        "C_LF_status": (c.get("C_LF_detail") or {}).get("status"),
        "feasible": doc["feasible"],
        "missed": c["missed"],
        "J_f": c["J_f"],
        "J_d": c["J_d"],
        "J_th": c["J_th"],
    }


def format_table1(rows: Sequence[Mapping[str, Any]], *, unit: str = "") -> str:
    """Table 1 as Markdown (what ``table1.md`` holds, without its notes)."""
    has_clf = any(r.get("C_LF") is not None and not _isnan(r.get("C_LF")) for r in rows)
    head = ["Opt.", "problem", "criteria", "alpha;beta;gamma", "C_RB(Pi_N)", "C_DT(Pi_N)"]
    if has_clf:
        head.append(f"C_LF(Pi_N){' [' + unit + ']' if unit else ''}")
    head.append("C_RB <= 1")
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for r in rows:
        cdt = r["C_DT_s"]
        cdt_s = f"na (missed {r['missed']})" if cdt is None or math.isinf(cdt) else f"{cdt:.3g} s"
        cells = [
            str(r["opt"]),
            r["problem"],
            r["criteria"],
            r["alpha_beta_gamma"],
            _num(r["C_RB"]),
            cdt_s,
        ]
        if has_clf:
            cells.append(_clf_cell(r))
        cells.append("yes" if r["C_RB"] is not None and r["C_RB"] <= 1 else "no")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _clf_cell(r: Mapping[str, Any]) -> str:
    status = r.get("C_LF_status")
    if status == "below_bracket":
        return f"<= {_num(r.get('C_LF'))} (bracket low end)"
    if status == "above_bracket":
        return "not detected at the bracket top"
    return _num(r.get("C_LF"))


def _isnan(x: Any) -> bool:
    return isinstance(x, float) and math.isnan(x)


def write_table1(
    out_dir: Path, rows: Sequence[Mapping[str, Any]], *, notes: Sequence[str] = (), unit: str = ""
) -> tuple[Path, Path]:
    """``table1.md`` (table + notes) and ``table1.csv`` (:data:`TABLE_COLUMNS`)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    md = "# Table 1: tuning on the grid Pi_N\n\n" + format_table1(rows, unit=unit) + "\n"
    if notes:
        md += "\n" + "\n".join(f"- {n}" for n in notes) + "\n"
    md_path = out_dir / "table1.md"
    atomic_write_bytes(md_path, md.encode())
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(TABLE_COLUMNS), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: csv_cell(r.get(k)) for k in TABLE_COLUMNS})
    csv_path = out_dir / "table1.csv"
    atomic_write_bytes(csv_path, buf.getvalue().encode())
    return md_path, csv_path


def write_pareto(out_dir: Path, rows: Sequence[Mapping[str, Any]]) -> Path:
    """``pareto.csv`` (:data:`PARETO_COLUMNS`), rows as given."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(PARETO_COLUMNS), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: csv_cell(r.get(k)) for k in PARETO_COLUMNS})
    path = Path(out_dir) / "pareto.csv"
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, buf.getvalue().encode())
    return path


# --------------------------------------------------------------------------- the folder


def staging_dir(final: Path) -> Path:
    """A new empty hidden folder beside ``final`` to write a tuning into; stale staging
    and old folders of ``final`` from a crashed call are removed first."""
    if isinstance(final, ObjectPath):
        # an object store: staged on this machine, then copied up (see publish_dir)
        return Path(tempfile.mkdtemp(prefix=f"fddflight-{final.name}-"))
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    for old in final.parent.glob(f".{final.name}.old-*"):
        shutil.rmtree(old, ignore_errors=True)
    tmp = final.parent / f".{final.name}.tmp-{os.getpid()}-{secrets.token_hex(4)}"
    tmp.mkdir()
    return tmp


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux ``renameat2(RENAME_EXCHANGE)``); False when the
    system cannot."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    rc = fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange)
    return rc == 0


def publish_dir(tmp: Path, final: Path) -> Path:
    """Replace folder ``final`` by ``tmp`` (only that name; siblings are untouched).

    Readers see the old folder or the new one whole: on Linux the two are swapped in
    one ``renameat2(RENAME_EXCHANGE)``; elsewhere the old folder is renamed aside and
    the new one renamed in (a reader in between finds no folder, never a mix).
    """
    if isinstance(final, ObjectPath):
        mirror_dir(Path(tmp), final)  # no folder swap there: file by file, then old ones go
        shutil.rmtree(tmp, ignore_errors=True)
        return final
    tmp, final = Path(tmp), Path(final)
    if not final.exists():
        os.replace(tmp, final)
        return final
    old = final.parent / f".{final.name}.old-{os.getpid()}-{secrets.token_hex(4)}"
    if _exchange(tmp, final):
        os.replace(tmp, old)  # tmp now holds the previous folder
    else:
        os.replace(final, old)
        os.replace(tmp, final)
    shutil.rmtree(old, ignore_errors=True)
    return final
