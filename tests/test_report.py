"""Report: map data (bins, Mach, worst-case points), theta plot data, Pareto data,
the self-contained HTML and the campaign stage."""

from __future__ import annotations

import math
import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
from test_report_common import (
    DT,
    EPS,
    FREE_PEAKS,
    POINTS,
    add_tuning,
    add_worstcase,
    build_store,
)

from fddflight.evidence import evaluate_eta as evaluate_metrics
from fddflight.report.data import choose_eta, evaluate_eta, load_results, scenario_eta
from fddflight.report.mapdraw import draw_detection_time_map, save_figure
from fddflight.report.maps import (
    BIN_ORDER,
    bin_labels,
    detection_time_map_data,
    grid_points,
    mach_from_cas,
    worstcase_points,
)
from fddflight.report.theta import draw_pareto, draw_theta_plot, pareto_data, theta_plot_data

J_F = max(FREE_PEAKS)
J_TH = (1 + EPS) * J_F


def _points(times: list[float], **extra: list) -> pd.DataFrame:
    n = len(times)
    return pd.DataFrame(
        {
            "altitude_ft": np.linspace(15000, 20500, n),
            "cas_kt": np.full(n, 275.0),
            "mass_t": np.full(n, 62.0),
            "cg_mac": np.full(n, 25.0),
            "detection_time_s": times,
            **extra,
        }
    )


# --------------------------------------------------------------------------- bins


def test_bin_edges_are_upper_inclusive() -> None:
    times = [0.0, 1.0, 1.0000001, 2.0, 2.0000001, 3.0, 3.0000001, 6.0, 6.0000001, math.inf]
    assert bin_labels(times).tolist() == [
        "<= 1 s",
        "<= 1 s",
        "1-2 s",
        "1-2 s",
        "2-3 s",
        "2-3 s",
        "3-6 s",
        "3-6 s",
        "> 6 s",
        "missed",
    ]
    assert bin_labels(float("nan")).tolist() == ["missed"]
    with pytest.raises(ValueError):
        bin_labels([-0.1])


def test_map_data_columns_order_and_mach() -> None:
    times = [math.inf, 1.0, 1.0000001, 0.25, float("nan")]
    mach = [0.6, np.nan, 0.55, 0.5, 0.58]
    data = detection_time_map_data(_points(times, mach=mach, run_id=list("abcde")))
    # drawing order: ascending time, missed (inf and NaN) last
    assert data["run_id"].tolist()[:3] == ["d", "b", "c"]
    assert set(data["run_id"].tolist()[3:]) == {"a", "e"}
    assert dict(zip(data["run_id"], data["bin"].astype(str), strict=True)) == {
        "a": "missed",
        "b": "<= 1 s",
        "c": "1-2 s",
        "d": "<= 1 s",
        "e": "missed",
    }
    assert data["color"].tolist()[:3] == ["green", "green", "blue"]
    assert np.isinf(data.loc[data["run_id"] == "e", "detection_time_s"]).all()
    assert list(data["bin"].cat.categories) == list(BIN_ORDER)
    # a given Mach is kept, a missing one comes from CAS and altitude (ISA)
    row_b = data[data["run_id"] == "b"].iloc[0]
    assert row_b["mach"] == pytest.approx(
        float(mach_from_cas(275.0, row_b["altitude_ft"])[0]), abs=1e-12
    )
    assert data.loc[data["run_id"] == "c", "mach"].iloc[0] == 0.55
    assert data.columns[:9].tolist() == [
        "altitude_ft",
        "cas_kt",
        "mass_t",
        "cg_mac",
        "mach",
        "detection_time_s",
        "bin",
        "color",
        "source",
    ]


def test_map_data_refuses_incomplete_points() -> None:
    with pytest.raises(ValueError, match="cg_mac"):
        detection_time_map_data(_points([1.0]).drop(columns=["cg_mac"]))
    with pytest.raises(ValueError, match="2 detection times for 1"):
        detection_time_map_data(_points([1.0]), detection_time_s=[1.0, 2.0])


def test_mach_from_cas_matches_jsbsim_trim() -> None:
    # JSBSim's trim of the fdd737 at 17750 ft, 275 KCAS gave Mach 0.57391
    assert float(mach_from_cas(275.0, 17750.0)[0]) == pytest.approx(0.57391, abs=1e-3)
    # CAS equals TAS at sea level: Mach = 275 kt / 661.48 kt
    assert float(mach_from_cas(275.0, 0.0)[0]) == pytest.approx(275.0 / 661.4786, rel=1e-6)


def test_worstcase_points_from_points_parquet(tmp_path: Path) -> None:
    root = tmp_path / "r"
    root.mkdir()
    add_worstcase(root, "nominal", search=(("fault", 1.5), ("fault", math.inf), ("free", 0.1)))
    pts = pd.read_parquet(root / "worstcase" / "points.parquet")
    # fault rows of the search only: the grid run f-0 and the fault-free point are left out
    got = worstcase_points(pts, ["scenario", "nominal"])
    assert got["run_id"].tolist() == ["wc-f-0", "wc-f-1"]
    assert got["detection_time_s"].tolist() == [1.5, math.inf]
    assert (got["source"] == "search").all()
    data = detection_time_map_data(got)
    assert data["bin"].astype(str).tolist() == ["1-2 s", "missed"]
    assert data["mach"].notna().all()  # from CAS and altitude where the point has none
    # another eta, an excluded run id, a point without t_det (trim failure)
    assert worstcase_points(pts, "min_cdt").empty
    assert worstcase_points(pts, "nominal", exclude_run_ids={"wc-f-0"})["run_id"].tolist() == [
        "wc-f-1"
    ]
    pts.loc[pts["run_id"] == "wc-f-1", "t_det"] = np.nan
    assert worstcase_points(pts, "nominal")["run_id"].tolist() == ["wc-f-0"]
    assert worstcase_points(None, "nominal").empty


def test_grid_map_from_stored_traces(tmp_path: Path) -> None:
    # fault runs detected 0.5 s and 1.5 s after the onset (theta = |y| steps to 1)
    root = build_store(tmp_path / "r", fault_delays=(0.5, 1.5))
    res = load_results(root)
    traces = res.traces()
    ev = evaluate_eta(traces, scenario_eta(res.scenario), res.scenario)
    np.testing.assert_allclose(ev.detection_times, [0.5, 1.5], atol=1e-12)
    data = detection_time_map_data(grid_points(ev.table))
    assert data["bin"].astype(str).tolist() == ["<= 1 s", "1-2 s"]
    assert data["run_id"].tolist() == ["f-0", "f-1"]
    # coordinates and Mach from the records and traces of each run
    assert data["altitude_ft"].tolist() == [POINTS[0]["altitude_ft"], POINTS[1]["altitude_ft"]]
    assert data["mach"].tolist() == [POINTS[0]["mach"], POINTS[1]["mach"]]
    fig = draw_detection_time_map(data, title="t")
    paths = save_figure(fig, tmp_path / "m" / "map", ("png", "svg"))
    assert [p.suffix for p in paths] == [".png", ".svg"]
    assert paths[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert 1_000 < paths[0].stat().st_size < 200_000
    assert b"<svg" in paths[1].read_bytes()[:2000]


# --------------------------------------------------------------------------- theta


def test_theta_plot_data_lines_and_runs(tmp_path: Path) -> None:
    root = build_store(tmp_path / "r", fault_levels=(0.6, 1.0), fault_delays=(0.5, 1.0))
    res = load_results(root)
    ts = res.traces().trace_set
    crit, metrics = evaluate_metrics(ts, (1.0, 0.0, 0.1), 5.0, EPS)
    data = theta_plot_data(ts, crit, metrics)
    assert data.lines["J_f"] == pytest.approx(J_F, abs=1e-12)
    assert data.lines["J_d"] == pytest.approx(0.6, abs=1e-12)  # the lower fault level
    assert data.lines["J_th"] == pytest.approx(J_TH, abs=1e-12)
    free = data.free
    assert [s.run_id for s in free] == ["ff-1"]  # the 0.2 spike attains J_f
    assert free[0].max_theta == pytest.approx(J_F, abs=1e-12)
    roles = {s.role: s for s in data.fault}
    # f-0 (level 0.6, 0.5 s) attains J_d and is the fastest: one series, both roles
    jd = "J_d: least theta in the window; fastest"
    assert set(roles) == {jd, "slowest"}
    assert roles[jd].run_id == "f-0"
    assert roles[jd].max_theta == pytest.approx(0.6, abs=1e-12)
    assert roles[jd].detection_time_s == pytest.approx(0.5, abs=1e-12)
    assert roles["slowest"].run_id == "f-1"
    assert roles["slowest"].detection_time_s == pytest.approx(1.0, abs=1e-12)
    for s in data.fault:
        assert s.onset_s == pytest.approx(2.0, abs=1e-12)
        assert s.t_s[1] - s.t_s[0] == pytest.approx(DT)
        np.testing.assert_allclose(s.theta, np.abs(ts.y[ts.run_ids.index(s.run_id)]), atol=1e-12)
    # a fixed threshold replaces J_th and the detection times
    crit9, fixed_metrics = evaluate_metrics(ts, (1.0, 0.0, 0.1), 5.0, EPS, threshold=0.9)
    fixed = theta_plot_data(ts, crit9, fixed_metrics)
    assert fixed.lines["J_th"] == 0.9
    assert next(s for s in fixed.fault if s.run_id == "f-0").role.endswith("; missed")
    assert next(s for s in fixed.fault if s.run_id == "f-0").detection_time_s == math.inf
    draw_theta_plot(data)  # draws without error


def test_pareto_front_flags() -> None:
    df = pd.DataFrame(
        {
            "c_rb": [0.4, 0.2, 0.3, 0.5, np.nan],
            "C_DT_s": [0.6, 0.5, 0.4, 0.3, 0.1],
            "alpha": [1, 2, 3, 4, 5],
        }
    )
    data = pareto_data(df)
    assert data["C_RB"].tolist()[:4] == [0.2, 0.3, 0.4, 0.5]
    assert data["front"].tolist() == [True, True, False, True, False]
    assert data["alpha"].tolist()[:4] == [2, 3, 1, 4]
    draw_pareto(data, required_cdt_s=1.0, marked={"min_cdt": (0.3, 0.4)})
    with pytest.raises(ValueError, match="C_DT"):
        pareto_data(pd.DataFrame({"C_RB": [1.0]}))


# --------------------------------------------------------------------------- HTML

EXTERNAL = re.compile(
    r"""(?:src|href)\s*=\s*["'](?!data:|#)|<link\b|<script[^>]+src|url\(\s*['"]?(?!data:)|@import""",
    re.IGNORECASE,
)


def _assert_self_contained(text: str) -> None:
    bad = EXTERNAL.findall(text)
    assert not bad, f"external references: {bad[:5]}"
    assert 'src="http' not in text and "src='http" not in text


def test_html_report_is_self_contained_with_tables(tmp_path: Path) -> None:
    from fddflight.report.html import build_report

    root = build_store(tmp_path / "r")
    add_tuning(root)
    out = build_report(root)
    assert out.html == root / "report.html"
    assert not out.notes, out.notes
    files = sorted(p.name for p in root.iterdir() if p.suffix == ".html")
    assert files == ["report.html"]
    text = out.html.read_text()
    _assert_self_contained(text)
    assert text.count('src="data:image/png;base64,') >= 5  # 2 maps, 2 theta, Pareto
    assert "C_RB(Pi_N)" in text  # table 1 from tuning/table1.csv
    assert "Worst-case search: not run" in text  # table 2 absent
    assert "tuning/min_cdt.json" in text
    assert "All requirements met" in text
    for part in ("Versions", "Scenario hand", "jsbsim", "python", "transfer_function"):
        assert part in text
    # one rendering per figure: PNG only unless --svg
    assert not (root / "report" / "maps" / "detection_time_nominal.svg").exists()
    assert (root / "report" / "maps" / "detection_time_min_cdt.png").exists()


def test_html_report_with_worst_case(tmp_path: Path) -> None:
    from fddflight.report.html import build_report

    root = build_store(tmp_path / "r")
    add_tuning(root)
    add_worstcase(root, "nominal", search=(("fault", 0.75), ("fault", 2.5), ("free", 0.1)))
    out = build_report(root, bins="paper")
    text = out.html.read_text()
    _assert_self_contained(text)
    assert "C_RB_cont" in text  # table 2 from worstcase/table2.csv
    assert "Worst-case search: not run" not in text
    # the nominal eta's map holds the 2 search points beside the 2 grid runs
    assert "&lt;= 1 s 3, 1-2 s 0, 2-3 s 1" in text and "; 2 search points." in text
    assert "Requirements failed: detection_time" not in text  # min_cdt is the eta in use


def test_html_report_says_not_run(tmp_path: Path) -> None:
    from fddflight.report.html import build_report

    root = build_store(tmp_path / "r", fault_levels=(1.0, 0.1))
    text = build_report(root).html.read_text()
    _assert_self_contained(text)
    assert "Tuning: not run" in text
    assert "Worst-case search: not run" in text
    assert "Pareto front (tuning/pareto.csv): not run" in text
    assert "Requirements failed: robustness, detection_time, no_missed_detection" in text


def test_report_stage_and_campaign(tmp_path: Path) -> None:
    from _campaign_common import write_scenario

    from fddflight.execution.fake import FakePlant
    from fddflight.pipeline import run_pipeline
    from fddflight.report.stage import run_stage
    from fddflight.store import Store

    root = build_store(tmp_path / "r")
    msg = run_stage(SimpleNamespace(store=Store.open(root), quiet=True))
    assert msg.startswith("report.html, ") and (root / "report.html").exists()

    path = write_scenario(tmp_path, stages=["simulate", "report"])
    summary = run_pipeline(path, tmp_path / "camp", jobs=1, quiet=True, simulate=FakePlant())
    assert summary.stages["report"].startswith("done (report.html"), summary.stages
    _assert_self_contained((tmp_path / "camp" / "report.html").read_text())


def test_choose_eta_prefers_tuned(tmp_path: Path) -> None:
    root = build_store(tmp_path / "r")
    res = load_results(root)
    assert choose_eta(res).labels == ("nominal", "scenario")
    add_tuning(
        root,
        {
            "min_crb": {"alpha": 0.5, "beta": 1.0, "gamma": 0.1},
            "min_cdt": {"alpha": 0.2, "beta": 2.0, "gamma": 0.3},
        },
    )
    res = load_results(root)
    c = choose_eta(res)
    assert (c.label, c.eta.beta, c.source) == ("min_cdt", 2.0, "tuning/min_cdt.json")
    assert choose_eta(res, problem="min_crb").eta.alpha == 0.5
    # nominal.json equals the scenario's eta: one choice with both names
    assert choose_eta(res, problem="nominal").labels == ("nominal", "scenario")
    assert choose_eta(res, eta="0.1;0.2;0.3").eta.gamma == 0.3


def test_dodge_spreads_shared_places_only() -> None:
    from fddflight.report.maps import dodge

    x = [1.0] * 9 + [5.0, 1.0 + 1e-4]
    y = [2.0] * 9 + [7.0, 2.0]
    xs, ys, side = dodge(x, y, span=(0.3, 0.6))
    # the 10 points at (1, 2) (one of them 1e-4 off) fill a 4 x 4 lattice around it
    assert side.tolist() == [4] * 9 + [1, 4]
    shared = [i for i in range(11) if i != 9]
    pos = {(round(xs[i], 12), round(ys[i], 12)) for i in shared}
    assert len(pos) == 10  # every case visible
    assert np.mean(x[:9] + [x[10]]) - 0.15 <= min(xs[shared])
    assert max(xs[shared]) <= np.mean(x[:9] + [x[10]]) + 0.15
    assert max(abs(ys[shared] - 2.0)) <= 0.3 + 1e-12
    # input order fills the lattice row by row from the top left: fastest first
    assert xs[0] < xs[1] < xs[2] < xs[3] and ys[0] == ys[3] > ys[4]
    assert (xs[9], ys[9]) == (5.0, 7.0)  # a lone point stays


def test_png_palette_keeps_bin_colours_exact(tmp_path: Path) -> None:
    from matplotlib.colors import to_rgb
    from PIL import Image

    from fddflight.report.mapdraw import figure_png
    from fddflight.report.maps import BIN_COLORS

    times = [0.5, 1.5, 2.5, 4.0, 7.0, math.inf] * 20
    data = detection_time_map_data(_points(times).assign(source="search"))
    fig = draw_detection_time_map(data)
    png = figure_png(fig, dpi=80)
    path = tmp_path / "m.png"
    path.write_bytes(png)
    img = Image.open(path)
    assert img.mode == "P"
    colours = {c for _, c in img.convert("RGB").getcolors(1 << 20)}
    for name in BIN_COLORS.values():
        assert tuple(round(255 * v) for v in to_rgb(name)) in colours, name
    full = tmp_path / "full.png"
    fig.savefig(full, dpi=80)
    assert len(png) < 0.6 * full.stat().st_size
