"""Hand-made results folders for the report and check tests (no simulation).

The scenario's residual is ``r = y`` (a transfer function 1/1 on y, 0 on u) and the
evaluation ``alpha = 1, beta = 0``, so ``theta = |y|`` exactly and every criterion
is known by construction:

- fault-free runs: y = 0 with one spike of FREE_PEAKS (0.1, 0.2) -> J_f = 0.2,
  J_th = (1 + eps) J_f = 0.21 with eps = 0.05;
- fault runs: y = 0 before the onset (2 s), then steps to ``level`` after
  ``delay_s`` (default 1.0 at 0.5 s) -> detection time ``delay_s``, J_d = level.

dt = 1/16 s (exact in binary), 10 s runs (160 rows).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fddflight.scenario import canonical_json, parse_scenario, scenario_hash
from fddflight.store import Store, consolidate, write_record, write_trace

DT = 1.0 / 16.0
DURATION = 10.0
ONSET = 2.0
N = int(DURATION / DT)
FREE_PEAKS = (0.1, 0.2)
EPS = 0.05

POINTS = (
    {"altitude_ft": 15000.0, "cas_kt": 260.0, "mass_t": 62.0, "cg_mac": 25.0, "mach": 0.52},
    {"altitude_ft": 20500.0, "cas_kt": 290.0, "mass_t": 62.0, "cg_mac": 25.0, "mach": 0.64},
)


def scenario_data(**overrides: Any) -> dict[str, Any]:
    data: dict[str, Any] = {
        "name": "hand",
        "seed": 1,
        "aircraft": "fdd737",
        "reference": {"altitude_ft": 17750, "cas_kt": 275, "mass_t": 62, "cg_mac": 25},
        "envelope": {
            "altitude_ft": [15000, 20500],
            "cas_kt": [260, 290],
            "mass_t": [62, 62],
            "cg_mac": [25, 25],
        },
        "sampling": {"plan": "corners"},
        "sim": {"duration_s": DURATION, "dt_s": DT},
        "maneuvers": [
            {"id": "level", "kind": "level"},
            {
                "id": "turn_left_30",
                "kind": "turn",
                "bank_deg": 30,
                "direction": "left",
                "start_s": 1.0,
            },
        ],
        "disturbances": [{"id": "calm"}],
        "faults": [{"id": "jam", "kind": "jam", "onset_s": ONSET, "maneuver": "turn_left_30"}],
        "fdd": {
            "residual": {
                "kind": "transfer_function",
                "y_num": [1.0],
                "y_den": [1.0],
                "u_num": [0.0],
                "u_den": [1.0],
            },
            "evaluation": {"alpha": 1.0, "beta": 0.0, "gamma_1ps": 0.1},
            "threshold": None,
        },
        "requirements": {"t_d_s": 5.0, "eps": EPS, "detection_time_s": 1.0},
        "stages": ["simulate", "report"],
    }
    data.update(overrides)
    return data


def free_trace(peak: float, at_row: int = 40) -> np.ndarray:
    y = np.zeros(N)
    y[at_row] = peak
    return y


def fault_trace(level: float = 1.0, delay_s: float = 0.5) -> np.ndarray:
    y = np.zeros(N)
    start = int(round((ONSET + delay_s) / DT))
    if start < N:
        y[start:] = level
    return y


def _columns(y: np.ndarray, mach: float) -> dict[str, np.ndarray]:
    t = np.arange(len(y)) * DT
    u = np.sin(t)  # ignored by r = y
    return {
        "t_s": t,
        "u_deg": u,
        "x_deg": y.copy(),
        "y_deg": y,
        "altitude_ft": np.full(len(y), 17000.0),
        "cas_kt": np.full(len(y), 275.0),
        "mach": np.full(len(y), mach),
        "theta": np.abs(y),
        "alarm": np.zeros(len(y), dtype=bool),
    }


def build_store(
    root: Path,
    *,
    fault_levels: Sequence[float] = (1.0, 1.0),
    fault_delays: Sequence[float] = (0.5, 0.5),
    free_peaks: Sequence[float] = FREE_PEAKS,
    statuses: dict[str, str] | None = None,
    missing: Sequence[str] = (),
    **scenario_overrides: Any,
) -> Path:
    """A results folder: one fault-free run per free peak at point 0 ``ff-<i>``
    (alternating points), one fault run per (level, delay) ``f-<i>`` at point i % 2.
    ``statuses`` overrides a run's status; ``missing`` ids are expected but have no
    record."""
    sc = parse_scenario(scenario_data(**scenario_overrides))
    name, data, digest = sc.name, json.loads(canonical_json(sc)), scenario_hash(sc)
    store = Store.open_for(root, name=name, scenario=data, scenario_hash=digest)
    runs: list[tuple[str, np.ndarray, dict[str, Any] | None, dict[str, float]]] = []
    for i, peak in enumerate(free_peaks):
        runs.append((f"ff-{i}", free_trace(peak), None, POINTS[i % 2]))
    for i, (level, delay) in enumerate(zip(fault_levels, fault_delays, strict=True)):
        fault = {"fault_id": "jam", "fault_kind": "jam", "fault_onset_s": ONSET}
        runs.append((f"f-{i}", fault_trace(level, delay), fault, POINTS[i % 2]))
    statuses = statuses or {}
    for rid, y, fault, point in runs:
        path, rows, nbytes, _ = write_trace(root, rid, _columns(y, point["mach"]), {"run": rid})
        rec = {
            "run_id": rid,
            "status": statuses.get(rid, "ok"),
            "reason": "" if rid not in statuses else "hand-made failure",
            **{k: v for k, v in point.items() if k != "mach"},
            "maneuver_id": "turn_left_30" if fault else "level",
            "disturbance_id": "calm",
            "fault_id": None,
            "fault_kind": None,
            "fault_onset_s": None,
            **(fault or {}),
            "sim_dt_s": DT,
            "trace_file": f"traces/{path.name}",
            "trace_rows": rows,
            "trace_bytes": nbytes,
        }
        write_record(root, rec)
    store.write_run_ids([r[0] for r in runs] + list(missing))
    consolidate(root)
    return root


def add_tuning(root: Path, problems: dict[str, dict[str, float]] | None = None) -> None:
    """tuning/<problem>.json, nominal.json, table1.md/csv and pareto.csv as the tuning
    stage writes them (docs/tuning.md)."""
    tdir = root / "tuning"
    tdir.mkdir(exist_ok=True)
    problems = problems or {"min_cdt": {"alpha": 1.0, "beta": 0.0, "gamma": 0.5}}
    nominal = {
        "eta": {"alpha": 1.0, "beta": 0.0, "gamma": 0.1},
        "criteria": {"C_RB": 0.2, "C_DT": 0.5, "J_f": 0.2, "J_d": 1.0, "J_th": 0.21},
    }
    (tdir / "nominal.json").write_text(json.dumps(nominal))
    for name, eta in problems.items():
        obj = {
            "eta": eta,
            "criteria": {"C_RB": 0.2, "C_DT": 0.5, "J_f": 0.2, "J_d": 1.0, "J_th": 0.21},
            "optimizer": {"nfev": 10},
        }
        (tdir / f"{name}.json").write_text(json.dumps(obj))
    (tdir / "table1.csv").write_text(
        "opt,criteria,alpha;beta;gamma,C_RB(Pi_N),C_DT(Pi_N)\n"
        "-,none,1;0;-,0.2,0.5\n1,C_RB C_DT,1;0;0.5,0.2,0.5\n"
    )
    (tdir / "table1.md").write_text("| opt | C_RB |\n|---|---|\n| - | 0.2 |\n")
    (tdir / "pareto.csv").write_text(
        "alpha,beta,gamma,C_RB,C_DT\n1,0,0.1,0.2,0.5\n0.5,0.5,0.2,0.3,0.4\n0.5,0.5,0.3,0.4,0.6\n"
    )


def test_hand_made_store_reads_back(tmp_path: Path) -> None:
    from fddflight.report.data import load_results

    res = load_results(build_store(tmp_path / "r"))
    assert len(res.runs) == len(FREE_PEAKS) + 2
    lt = res.traces()
    assert lt.trace_set is not None
    assert (lt.trace_set.n_free, lt.trace_set.n_fault) == (2, 2)
    # the residual is y itself
    np.testing.assert_allclose(lt.trace_set.abs_residual()[1], free_trace(0.2), atol=1e-12)


def add_worstcase(
    root: Path,
    label: str = "nominal",
    *,
    crb_cont: float = 0.25,
    cdt_cont: float = 0.75,
    search: Sequence[tuple[str, float]] = (("fault", 0.75), ("free", 0.15)),
) -> None:
    """worstcase/table2.csv and points.parquet as the worst-case stage writes them
    (docs/worstcase.md): the grid runs (source grid) and ``search`` points
    ``(kind, value)``: a fault point's t_det or a fault-free point's max_theta."""
    import pandas as pd

    wdir = root / "worstcase"
    wdir.mkdir(exist_ok=True)
    (wdir / "table2.csv").write_text(
        "eta,alpha,beta,gamma,a,J_th,C_RB_grid,C_RB_cont,C_DT_grid,C_DT_cont\n"
        f"{label},1.0,0.0,0.1,,0.21,0.2,{crb_cont!r},0.5,{cdt_cont!r}\n"
    )
    (wdir / "table2.md").write_text(f"| eta | C_RB(Pi) |\n|---|---|\n| {label} | {crb_cont} |\n")
    rows = []
    base = {
        "eta": label,
        "alpha": 1.0,
        "beta": 0.0,
        "gamma": 0.1,
        "a": None,
        "J_th": 0.21,
        "status": "ok",
        "reason": None,
        "maneuver_id": "turn_left_30",
        "disturbance_id": "calm",
        "mass_t": 62.0,
        "cg_mac": 25.0,
        "mach": None,
    }
    rows.append(
        {
            **base,
            "run_id": "f-0",
            "kind": "fault",
            "source": "grid",
            "found_by": "grid",
            "altitude_ft": 15000.0,
            "cas_kt": 260.0,
            "fault_id": "jam",
            "t_det": 0.5,
            "max_theta": 1.0,
            "window_max": 1.0,
            "detected": True,
        }
    )
    for i, (kind, value) in enumerate(search):
        point = {"altitude_ft": 16000.0 + 500 * i, "cas_kt": 270.0 + i}
        if kind == "fault":
            rows.append(
                {
                    **base,
                    **point,
                    "run_id": f"wc-f-{i}",
                    "kind": "fault",
                    "source": "search",
                    "found_by": "C_DT",
                    "fault_id": "jam",
                    "t_det": value,
                    "max_theta": 1.0,
                    "window_max": 1.0,
                    "detected": bool(np.isfinite(value)),
                }
            )
        else:
            rows.append(
                {
                    **base,
                    **point,
                    "run_id": f"wc-ff-{i}",
                    "kind": "free",
                    "source": "search",
                    "found_by": "J_f",
                    "fault_id": None,
                    "t_det": None,
                    "max_theta": value,
                    "window_max": None,
                    "detected": None,
                }
            )
    pd.DataFrame(rows).to_parquet(wdir / "points.parquet")
