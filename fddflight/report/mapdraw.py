"""Drawing the detection-time maps planned by :func:`fddflight.report.maps.map_panels`.

:func:`draw_detection_time_map` draws the plan (matplotlib, no pyplot state): one row
of panels per disturbance (its name on the left), grid runs as squares and search
points as dots, a miss as a black cross, the envelope outline dashed, axis ranges
from the envelope; a dense panel shows the worst bin per cell (coloured cells, the
count of cases in each). :func:`figure_png` and :func:`save_figure` write a figure
once per format (one drawing, every format saved from it).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from fddflight.report.maps import (
    ALL_COLORS,
    AXIS_LABELS,
    BIN_COLORS,
    DEFAULT_PANELS,
    MISSED,
    MISSED_COLOR,
    PanelPlan,
    bin_counts,
    dodge,
    map_panels,
)

__all__ = ["draw_detection_time_map", "figure_png", "save_figure"]

MARKERS = {"grid": ("s", 60.0), "search": ("o", 16.0)}


def _draw_points(ax: Any, plan: PanelPlan, cluster_frac: float) -> None:
    data = plan.points
    if not len(data):
        return
    xcol, ycol = plan.xcol, plan.ycol
    spans = []
    for lim, col in ((plan.xlim, xcol), (plan.ylim, ycol)):
        if lim is None:
            v = data[col].to_numpy(dtype=float)
            lim = (float(v.min()), float(v.max()) or 1.0)
        spans.append(cluster_frac * max(lim[1] - lim[0], 1e-12))
    source = data["source"].astype(str).to_numpy()
    labels = data["bin"].astype(str).to_numpy()
    colors = data["color"].astype(str).to_numpy()
    xs = data[xcol].to_numpy(dtype=float, copy=True)
    ys = data[ycol].to_numpy(dtype=float, copy=True)
    side = np.ones(len(data), dtype=np.int64)
    grid = source == "grid"
    if grid.any():  # only grid runs share places by construction
        xs[grid], ys[grid], side[grid] = dodge(xs[grid], ys[grid], (spans[0], spans[1]))
    order = list(data["bin"].cat.categories)
    for src in dict.fromkeys(source):
        marker, base = MARKERS.get(src, ("o", 16.0))
        for label in order:
            for m in np.unique(side[(source == src) & (labels == label)]):
                sel = (source == src) & (labels == label) & (side == m)
                size = max(base / float(m) ** 1.3, 6.0)  # one size per call: compact SVG
                if label == MISSED:
                    ax.scatter(
                        xs[sel],
                        ys[sel],
                        marker="x",
                        s=size * 1.2,
                        c=MISSED_COLOR,
                        linewidths=1.0 + 0.6 / float(m),
                        zorder=4,
                    )
                else:
                    ax.scatter(
                        xs[sel],
                        ys[sel],
                        marker=marker,
                        s=size,
                        c=colors[sel][0],
                        edgecolors="black",
                        linewidths=0.3,
                        zorder=3,
                    )


def _draw_cells(ax: Any, plan: PanelPlan) -> None:
    from matplotlib.patches import Rectangle

    cells = plan.cells
    assert cells is not None
    for c in cells.to_dict("records"):
        missed = c["bin"] == MISSED
        ax.add_patch(
            Rectangle(
                (c["x0"], c["y0"]),
                c["x1"] - c["x0"],
                c["y1"] - c["y0"],
                fc="white" if missed else c["color"],
                ec="0.4",
                lw=0.3,
                hatch="xx" if missed else None,
                zorder=2,
            )
        )
        ax.text(
            0.5 * (c["x0"] + c["x1"]),
            0.5 * (c["y0"] + c["y1"]),
            str(int(c["count"])),
            ha="center",
            va="center",
            fontsize=5.5,
            color="black" if missed else "white",
            zorder=3,
        )


def draw_detection_time_map(
    data: pd.DataFrame,
    panels: Sequence[tuple[str, str]] = DEFAULT_PANELS,
    title: str | None = None,
    *,
    envelope: Mapping[str, tuple[float, float]] | None = None,
    facet: str | None = "disturbance_id",
    facet_order: Sequence[str] = (),
    dense: int = 400,
    cluster_frac: float = 0.09,
) -> Any:
    """Draw :func:`~fddflight.report.maps.detection_time_map_data` output as planned by
    :func:`~fddflight.report.maps.map_panels`; returns a matplotlib Figure."""
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    plans = map_panels(data, panels, envelope, facet=facet, facet_order=facet_order, dense=dense)
    ncols = len(panels)
    nrows = max(1, math.ceil(len(plans) / ncols))
    fig = Figure(figsize=(3.6 * ncols, 3.1 * nrows + 1.0), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False)
    for k, plan in enumerate(plans):
        ax = axes[k // ncols][k % ncols]
        if plan.dense:
            _draw_cells(ax, plan)
        else:
            _draw_points(ax, plan, cluster_frac)
        if plan.outline is not None:
            ax.plot(plan.outline[:, 0], plan.outline[:, 1], ls="--", lw=0.9, color="0.4", zorder=1)
        if plan.xlim is not None:
            ax.set_xlim(*plan.xlim)
        if plan.ylim is not None:
            ax.set_ylim(*plan.ylim)
        ax.set_xlabel(AXIS_LABELS.get(plan.xcol, plan.xcol), fontsize="small")
        ax.set_ylabel(AXIS_LABELS.get(plan.ycol, plan.ycol), fontsize="small")
        ax.tick_params(labelsize="x-small")
        ax.grid(True, lw=0.3, alpha=0.6)
        if k % ncols == 0:
            n = len(plan.points)
            what = f"{plan.facet} ({n} cases{', worst per cell' if plan.dense else ''})"
            ax.set_title(what, loc="left", fontsize="small", fontweight="bold")
    for k in range(len(plans), nrows * ncols):
        axes[k // ncols][k % ncols].set_visible(False)
    counts = bin_counts(data) if len(data) else {}
    colors = dict(data.attrs.get("bin_colors") or BIN_COLORS)
    handles = []
    for label, count in counts.items():
        if label == MISSED:
            h = Line2D([], [], ls="", marker="x", color=MISSED_COLOR, mew=1.6, ms=7)
        else:
            h = Patch(fc=colors.get(label, "0.5"), ec="black", lw=0.3)
        handles.append((h, f"{label} ({count})"))
    for s in sorted(set(data["source"].astype(str))) if len(data) else []:
        m, _ = MARKERS.get(s, ("o", 18))
        handles.append((Line2D([], [], ls="", marker=m, mfc="white", mec="black", ms=7), s))
    handles.append((Line2D([], [], ls="--", color="0.4"), "envelope"))
    fig.legend(
        [h for h, _ in handles],
        [t for _, t in handles],
        loc="outside lower center",
        ncol=min(len(handles), 5),
        fontsize="small",
        frameon=False,
    )
    if title:
        fig.suptitle(title, fontsize="medium")
    return fig


def figure_png(fig: Any, dpi: int = 110, colors: int = 256) -> bytes:
    """``fig`` as PNG bytes on a ``colors`` palette (a third to a fifth of the RGB
    size for these plots), no timestamp metadata.

    The palette holds the bin colours, black, white and grey exactly (a bin must
    never change colour), the rest is a median cut of the image; no dithering.
    """
    import io

    from matplotlib.colors import to_rgb
    from PIL import Image

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    img = Image.open(io.BytesIO(buf.getvalue())).convert("RGB")
    exact = [*ALL_COLORS, "white", "0.5", "0.4"]
    fixed = list(dict.fromkeys(tuple(round(255 * c) for c in to_rgb(name)) for name in exact))
    rest = img.quantize(colors=max(1, colors - len(fixed)), method=Image.Quantize.MEDIANCUT)
    cut = np.array(rest.getpalette()[: 3 * (colors - len(fixed))], dtype=np.int64).reshape(-1, 3)
    palette = np.vstack([np.array(fixed, dtype=np.int64), cut])
    pal = Image.new("P", (1, 1))
    flat = palette.ravel().tolist()
    pal.putpalette(flat + [0] * (768 - len(flat)))
    index = np.array(img.quantize(palette=pal, dither=Image.Dither.NONE), dtype=np.uint8)
    # PIL's palette mapping is approximate (it moves even pure white and red): pixels
    # of an exact colour get its exact entry
    rgb = np.asarray(img)
    for k, colour in enumerate(fixed):
        index[np.all(rgb == np.array(colour, dtype=rgb.dtype), axis=2)] = k
    out_img = Image.fromarray(index, mode="P")
    out_img.putpalette(flat + [0] * (768 - len(flat)))
    out = io.BytesIO()
    out_img.save(out, "PNG", optimize=True)
    return out.getvalue()


def save_figure(
    fig: Any, stem: str | Path, formats: Sequence[str] = ("png", "svg"), dpi: int = 110
) -> list[Path]:
    """Write ``fig`` as ``<stem>.<fmt>`` for each format (atomically); return the paths.
    PNG goes through :func:`figure_png`."""
    from fddflight.store import atomic_write_bytes, atomic_write_with

    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    out = []
    for fmt in formats:
        path = stem.with_name(f"{stem.name}.{fmt}")
        if fmt == "png":
            atomic_write_bytes(path, figure_png(fig, dpi), durable=False)
        else:

            def write(tmp: Path, fmt: str = fmt) -> None:
                fig.savefig(
                    tmp, format=fmt, dpi=dpi, metadata={"Date": None} if fmt == "svg" else None
                )

            atomic_write_with(path, write, durable=False)
        out.append(path)
    return out
