"""Report speed: the cost of one figure, and the turn campaign's report estimated.

1. One turn-sized detection-time map (3 disturbances x 4 panels, 144 grid fault runs
   and ``--search`` worst-case points) saved the report's way (one Agg rendering,
   palette PNG: ``figure_png``) against matplotlib's own ``savefig(png)`` of the same
   figure (the floor, measured in the same run), and against the old way (PNG by
   ``savefig`` decoded and quantized by PIL, plus an SVG of the same map). Ratios.
2. A run plot (6 panels, 7200 samples) and a theta plot, saved the report's way.
3. The turn campaign's report estimated from those times and its figure count: 5 etas
   (nominal + 4 problems) -> 5 maps + 2 per-fault-class maps of the eta in use, 5 theta
   plots, 3 worst-run plots, 1 Pareto front; plus ``--load-s`` for loading and
   evaluating the 624 traces (measured on results/turn during development: ~2 s).

    python benchmarks/bench_report.py [--search 2000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import io
import time

import numpy as np
import pandas as pd


def _best(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def _map_data(n_search: int):
    from fddflight.report.maps import detection_time_map_data, requirement_bins

    rng = np.random.default_rng(1)
    corners = [
        (a, c, m, g) for a in (15000, 20500) for c in (260, 290) for m in (42, 82) for g in (20, 30)
    ]
    rows = []
    for dist in ("calm", "light_turbulence", "moderate_turbulence"):
        for a, c, m, g in corners:
            for fault in ("jam_turn_left", "jam_turn_right", "bias_turn_left"):
                rows.append((a, c, m, g, dist, fault, rng.uniform(0, 6), "grid"))
        for _ in range(n_search // 3):
            rows.append(
                (
                    rng.uniform(15000, 20500),
                    rng.uniform(260, 290),
                    rng.uniform(42, 82),
                    rng.uniform(20, 30),
                    dist,
                    "jam_turn_left",
                    rng.uniform(0, 8),
                    "search",
                )
            )
    df = pd.DataFrame(
        rows,
        columns=[
            "altitude_ft",
            "cas_kt",
            "mass_t",
            "cg_mac",
            "disturbance_id",
            "fault_id",
            "detection_time_s",
            "source",
        ],
    )
    return detection_time_map_data(df, bins=requirement_bins(2.0, 5.0))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--search", type=int, default=2000, help="worst-case points on the map")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--load-s", type=float, default=2.0, help="trace loading + criteria [s]")
    args = ap.parse_args()

    from PIL import Image

    from fddflight.report.mapdraw import draw_detection_time_map, figure_png
    from fddflight.report.runplot import RunPlotData, draw_run_plot

    env = {
        "altitude_ft": (15000, 20500),
        "cas_kt": (260, 290),
        "mass_t": (42, 82),
        "cg_mac": (20, 30),
    }
    data = _map_data(args.search)
    fig = draw_detection_time_map(data, title="bench", envelope=env)

    def floor() -> None:
        fig.savefig(io.BytesIO(), format="png", dpi=110)

    def old() -> None:
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110)
        Image.open(io.BytesIO(buf.getvalue())).convert("RGB").quantize(255)
        fig.savefig(io.BytesIO(), format="svg")

    t_floor = _best(floor, args.repeat)
    t_new = _best(lambda: figure_png(fig, 110), args.repeat)
    t_old = _best(old, args.repeat)
    t_build = _best(lambda: draw_detection_time_map(data, title="b", envelope=env), args.repeat)
    print(f"map ({len(data)} cases, 12 panels): build {t_build:.3f} s")
    print(
        f"  savefig png (floor) {t_floor:.3f} s; report's PNG {t_new:.3f} s "
        f"(ratio {t_new / t_floor:.2f}); old PNG+quantize+SVG {t_old:.3f} s "
        f"(ratio {t_old / t_floor:.2f})"
    )

    from fddflight.evidence import LabelledEta
    from fddflight.fdd.criteria import Eta

    n = 7200
    t = np.arange(n) / 120.0
    sig = {
        k: np.sin(t / (i + 1))
        for i, k in enumerate(
            ("u_deg", "x_deg", "y_deg", "r_deg", "theta", "altitude_ft", "bank_deg", "cas_kt")
        )
    }
    sig["theta"] = np.abs(sig["theta"]) + 1e-3
    rp = RunPlotData(
        "r",
        "jam_turn_left, calm, 20500 ft",
        LabelledEta("x", Eta(1, 0, 1)),
        0.1,
        t,
        sig,
        10.0,
        14.0,
    )
    t_run = _best(lambda: figure_png(draw_run_plot(rp), 110), args.repeat)
    print(f"run plot (6 panels x {n}): build + PNG {t_run:.3f} s")

    map_s = t_build + t_new
    n_maps, n_theta, n_runs, n_pareto = 7, 5, 3, 1
    small = t_run  # a theta plot or Pareto front is smaller than a run plot
    total = args.load_s + n_maps * map_s + (n_theta + n_runs + n_pareto) * small
    old_total = args.load_s + 15 * (t_build + t_old) + (5 + 1) * small
    print(
        f"turn report estimate: {n_maps} maps x {map_s:.2f} s + "
        f"{n_theta + n_runs + n_pareto} plots x {small:.2f} s + load {args.load_s:.1f} s "
        f"= {total:.1f} s (before: 15 maps as PNG+SVG, 6 plots: {old_total:.1f} s)"
    )


if __name__ == "__main__":
    main()
