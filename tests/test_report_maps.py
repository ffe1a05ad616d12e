"""Maps that show why: requirement bins, a row per disturbance, envelope outlines and
axis ranges on every panel (Mach included), the worst case per cell of a dense cloud.
The data is tested; the drawing is only checked to run."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from fddflight.report.mapdraw import draw_detection_time_map
from fddflight.report.maps import (
    ALL_COLORS,
    DEFAULT_PANELS,
    MISSED,
    PAPER_BINS,
    axis_range,
    bin_counts,
    bin_labels,
    detection_time_map_data,
    envelope_outline,
    mach_from_cas,
    map_panels,
    requirement_bins,
    worst_per_cell,
)

ENV = {
    "altitude_ft": (15000.0, 20500.0),
    "cas_kt": (260.0, 290.0),
    "mass_t": (42.0, 82.0),
    "cg_mac": (20.0, 30.0),
}


def _cloud(n: int, seed: int = 0, dists=("calm", "light_turbulence")) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    t = rng.uniform(0, 8, n)
    t[:3] = np.inf
    return pd.DataFrame(
        {
            "altitude_ft": rng.uniform(*ENV["altitude_ft"], n),
            "cas_kt": rng.uniform(*ENV["cas_kt"], n),
            "mass_t": rng.uniform(*ENV["mass_t"], n),
            "cg_mac": rng.uniform(*ENV["cg_mac"], n),
            "detection_time_s": t,
            "disturbance_id": [dists[i % len(dists)] for i in range(n)],
            "run_id": [f"r{i}" for i in range(n)],
            "source": "search",
        }
    )


def test_requirement_bins_follow_t_req_and_t_d():
    bins = requirement_bins(2.0, 5.0)
    assert [b.upper_s for b in bins] == [1.0, 2.0, 5.0, math.inf]
    labels = bin_labels([0.5, 1.0, 1.5, 2.0, 4.9, 5.0, 5.1, math.inf], bins).tolist()
    assert labels == [
        "<= 1 s (t_req/2)",
        "<= 1 s (t_req/2)",
        "1-2 s (t_req)",
        "1-2 s (t_req)",
        "2-5 s (t_d)",
        "2-5 s (t_d)",
        "> 5 s",
        MISSED,
    ]
    # t_d not above t_req: that bin is dropped, the rest keep their meaning
    assert [b.upper_s for b in requirement_bins(5.0, 5.0)] == [2.5, 5.0, math.inf]
    data = detection_time_map_data(_cloud(30), bins=bins)
    assert list(data["bin"].cat.categories) == [*(b.label for b in bins), MISSED]
    assert list(bin_counts(data)) == [*(b.label for b in bins), MISSED]
    assert sum(bin_counts(data).values()) == 30
    assert data.attrs["bin_colors"][bins[0].label] == bins[0].color


def test_colours_are_readable_on_white():
    """Every bin colour has a WCAG contrast ratio of at least 2.5 against white (the
    paper's yellow and cyan have 1.1 and 1.3)."""
    from matplotlib.colors import to_rgb

    def lum(c):
        lin = [v / 12.92 if v <= 0.03928 else ((v + 0.055) / 1.055) ** 2.4 for v in to_rgb(c)]
        return 0.2126 * lin[0] + 0.7152 * lin[1] + 0.0722 * lin[2]

    for c in ALL_COLORS:
        assert 1.05 / (lum(c) + 0.05) >= 2.5, c
    assert 1.05 / (lum("yellow") + 0.05) < 2.5  # the test can fail


def test_axis_ranges_and_outlines_come_from_the_envelope():
    lo, hi = axis_range("cas_kt", ENV)
    assert lo < 260 and hi > 290 and (260 - lo) == pytest.approx(0.06 * 30)
    m0, m1 = float(mach_from_cas(260, 15000)[0]), float(mach_from_cas(290, 20500)[0])
    mlo, mhi = axis_range("mach", ENV)
    assert mlo < m0 < m1 < mhi
    assert axis_range("cg_mac", {"cg_mac": (25.0, 25.0)}) == (22.5, 27.5)  # a fixed axis
    box = envelope_outline("cg_mac", "mass_t", ENV)
    assert box.tolist() == [[20, 42], [30, 42], [30, 82], [20, 82], [20, 42]]
    # Mach against altitude: constant-CAS curves, every vertex on one of the limits
    poly = envelope_outline("mach", "altitude_ft", ENV)
    assert np.allclose(poly[0], poly[-1])
    on_cas = [
        np.isclose(m, mach_from_cas(260, h)[0]) or np.isclose(m, mach_from_cas(290, h)[0])
        for m, h in poly
    ]
    assert all(on_cas)
    assert poly[:, 1].min() == 15000 and poly[:, 1].max() == 20500
    # Mach against mass: a box over the envelope's Mach range; axes swap with the panel
    mm = envelope_outline("mass_t", "mach", ENV)
    assert mm[:, 1].min() == pytest.approx(m0) and mm[:, 1].max() == pytest.approx(m1)


def test_map_panels_one_row_per_disturbance_with_envelope_on_every_panel():
    data = detection_time_map_data(_cloud(40), bins=requirement_bins(2, 5))
    plans = map_panels(data, DEFAULT_PANELS, ENV)
    assert len(plans) == 2 * len(DEFAULT_PANELS)
    assert [p.facet for p in plans[:: len(DEFAULT_PANELS)]] == ["calm", "light_turbulence"]
    for p in plans:
        assert p.outline is not None and p.xlim is not None and p.ylim is not None
        assert set(p.points["disturbance_id"]) == {p.facet}
        assert not p.dense
        # ranges from the envelope, not the data's spread
        assert p.xlim == axis_range(p.xcol, ENV)
    # no facet column: one row
    assert len(map_panels(data.drop(columns="disturbance_id"), DEFAULT_PANELS, ENV)) == 4


def test_dense_panels_show_the_worst_case_per_cell():
    data = detection_time_map_data(_cloud(2000, dists=("calm",)), bins=requirement_bins(2, 5))
    (plan, *_) = map_panels(data, DEFAULT_PANELS, ENV, dense=400, cells=10)
    assert plan.dense and plan.cells["count"].sum() == 2000
    cells = worst_per_cell(data, "cas_kt", "altitude_ft", (260, 290), (15000, 20500), 10)
    assert cells["count"].sum() == 2000 and len(cells) <= 100
    for c in cells.to_dict("records"):
        inside = data[
            (data["cas_kt"] >= c["x0"])
            & (data["cas_kt"] <= c["x1"])
            & (data["altitude_ft"] >= c["y0"])
            & (data["altitude_ft"] <= c["y1"])
        ]
        assert c["detection_time_s"] == inside["detection_time_s"].max()
    assert (cells["bin"] == MISSED).sum() >= 1  # the misses are never averaged away


def test_drawing_runs_for_sparse_dense_and_paper_bins():
    for n, bins in ((40, requirement_bins(2, 5)), (900, PAPER_BINS)):
        data = detection_time_map_data(_cloud(n), bins=bins)
        fig = draw_detection_time_map(data, DEFAULT_PANELS, "t", envelope=ENV)
        assert len([a for a in fig.axes if a.get_visible()]) == 8
