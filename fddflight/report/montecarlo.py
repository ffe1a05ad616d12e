"""The report's Monte Carlo section: estimates per eta and the two figures per eta.

:func:`montecarlo_section` reads ``results/<name>/montecarlo/`` (``estimates.json``,
``draws.parquet``) and returns the section's HTML (images embedded), the figure files
written and notes on parts not drawn. Without estimates it says how to make them.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
from typing import Any

import pandas as pd

from fddflight.evidence.layout import MONTECARLO_DIR as MC_DIR
from fddflight.report.montecarlo_plots import (
    detection_time_data,
    draw_detection_time,
    draw_max_theta,
    max_theta_data,
)
from fddflight.store import Location, atomic_write_bytes, location

__all__ = ["montecarlo_section", "overall_table"]

#: columns of the overall table, with their headings
OVERALL_COLUMNS = {
    "eta": "eta",
    "J_th": "J_th",
    "fault_free_draws": "fault-free draws",
    "false_alarm_runs": "alarmed",
    "false_alarm_per_hour_upper": "FA/h upper",
    "tail_by_case_per_hour": "tail FA/h at J_th (per case)",
    "tail_by_case_expected": "alarms the fits expect",
    "tail_worst_case": "worst case",
    "tail_preferred": "pooled tail law",
    "gumbel_ad_pvalue": "pooled Gumbel AD p",
    "tail_gumbel_per_hour": "pooled Gumbel FA/h",
    "tail_gev_per_hour": "pooled GEV FA/h",
    "fault_draws": "fault draws",
    "missed": "missed in t_d",
    "p_missed_upper": "P(missed) upper",
    "t50_s": "t50 [s]",
    "t95_s": "t95 [s]",
    "t99_s": "t99 [s]",
    "t95_upper_exact_s": "t95 upper (exact) [s]",
}


def overall_table(flat: pd.DataFrame) -> pd.DataFrame:
    """The headline numbers of every eta (overall group), with readable headings, from
    the stage's ``estimates.parquet`` (one row per eta and group)."""
    flat = flat[flat["group"] == "overall"]
    return flat[list(OVERALL_COLUMNS)].rename(columns=OVERALL_COLUMNS)


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        if math.isnan(v):
            return "-"
        return "inf" if math.isinf(v) else f"{v:.4g}"
    return html.escape(str(v))


def _table(df: pd.DataFrame) -> str:
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in df.columns)
    body = "".join(
        "<tr>" + "".join(f"<td>{_fmt(v)}</td>" for v in row) + "</tr>"
        for row in df.itertuples(index=False)
    )
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def montecarlo_section(
    root: str | Location, scenario: Any, figdir: Location, dpi: int = 110
) -> tuple[str, list[Location], list[str]]:
    """(HTML, figure files, notes) of the Monte Carlo section of the report."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mc_root = location(root) / MC_DIR
    path = mc_root / "estimates.json"
    if not path.exists():
        return (
            "<p class='na'>Monte Carlo: not run (stage 'montecarlo'; or fddflight "
            "montecarlo DIR).</p>",
            [],
            [],
        )
    notes: list[str] = []
    files: list[Location] = []
    data = json.loads(path.read_text())
    estimates = data["estimates"]
    # parsed from the bytes the store's location reads (a folder or an object store)
    draws = pd.read_parquet(io.BytesIO((mc_root / "draws.parquet").read_bytes()))
    flat = pd.read_parquet(io.BytesIO((mc_root / "estimates.parquet").read_bytes()))
    mc = data["montecarlo"]
    conf = 100 * float(mc["confidence"])
    req = scenario.requirements
    parts = [
        f"<p>{data['draws']} draws ({mc['draws']} per point and case; {data['used']} ok, "
        f"excluded: {html.escape(json.dumps(data['excluded']))}); a new turbulence seed, "
        "sensor-noise stream and gust per draw. Each eta keeps its grid threshold "
        "J_th = (1 + eps) J_f(grid). Bounds are one-sided upper bounds at "
        f"{conf:g} % (Clopper-Pearson); false alarms per flight hour from the per-run "
        f"probability, one run = {float(scenario.sim.duration_s):g} s. Tail: Gumbel/GEV fits "
        "of the per-run max theta extrapolated to J_th, per case (maneuver x disturbance) "
        "and combined with the draw weights, and one fit of the pooled sample (a mixture: "
        "see its Anderson-Darling p-value).</p>",
        _table(overall_table(flat)),
    ]
    figdir.mkdir(parents=True, exist_ok=True)
    for entry in data["etas"]:
        label = entry["label"]
        overall = next(
            (r for r in estimates if r["eta"] == label and r["group"] == "overall"), None
        )
        if overall is None:
            continue
        sub = draws[draws["eta"] == label]
        try:
            fig, axes = plt.subplots(1, 2, figsize=(11, 4))
            draw_max_theta(max_theta_data(sub, overall), axes[0])
            draw_detection_time(
                detection_time_data(
                    sub,
                    overall,
                    t_d=float(req.t_d_s),
                    required_s=float(req.detection_time_s),
                ),
                axes[1],
            )
            fig.tight_layout()
            out = figdir / f"montecarlo_{label}.png"
            png = io.BytesIO()
            fig.savefig(png, format="png", dpi=dpi)
            plt.close(fig)
            atomic_write_bytes(out, png.getvalue(), durable=False)
            files.append(out)
            b64 = base64.b64encode(png.getvalue()).decode("ascii")
            parts.append(
                f"<figure><img src='data:image/png;base64,{b64}' alt='Monte Carlo {label}'>"
                f"<figcaption>eta {html.escape(label)}: max theta of the fault-free draws "
                "with the fitted tails and J_th (left); detection times of the fault draws "
                "against the requirement (right).</figcaption></figure>"
            )
        except Exception as exc:  # noqa: BLE001 - one figure must not sink the report
            notes.append(f"montecarlo figure {label}: {exc}")
            parts.append(f"<p class='fail'>The figure for {html.escape(label)}: {exc}</p>")
    per_point = flat[flat["group"] != "overall"]
    parts.append(
        "<details><summary>per flight condition and disturbance</summary>"
        + _table(per_point)
        + "</details>"
    )
    return "".join(parts), files, notes
