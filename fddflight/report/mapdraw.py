"""Drawing the detection-time maps planned by :func:`fddflight.report.maps.map_panels`.

:func:`draw_detection_time_map` draws the plan (matplotlib, no pyplot state): one row
of panels per disturbance (its name on the left), grid runs as squares and search
points as dots, a miss as a black cross, the envelope outline dashed, axis ranges
from the envelope; a dense panel shows the worst bin per cell (coloured cells, the
count of cases in each). :func:`figure_png` and :func:`save_figure` write a figure
once per format (one drawing, every format saved from it).
"""

from __future__ import annotations

import io
import math
import os
from collections.abc import Mapping, Sequence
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
from fddflight.store import Location, location

__all__ = [
    "draw_detection_time_map",
    "figure_png",
    "palette_png",
    "render_rgb",
    "save_figure",
]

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
    """The worst bin per cell as one image (a patch or a label per cell would cost
    seconds per map); a missed cell is black with a white cross."""
    from matplotlib.colors import to_rgba

    cells = plan.cells
    assert cells is not None and plan.xlim is not None and plan.ylim is not None
    n = int(cells.attrs.get("n", 14))
    img = np.ones((n, n, 4))
    img[..., 3] = 0.0
    for c in cells.itertuples(index=False):
        img[int(c.iy), int(c.ix)] = to_rgba(MISSED_COLOR if c.bin == MISSED else c.color)
    ax.imshow(
        img,
        extent=(*plan.xlim, *plan.ylim),
        origin="lower",
        aspect="auto",
        interpolation="nearest",
        zorder=2,
    )
    miss = cells[cells["bin"] == MISSED]
    if len(miss):
        ax.scatter(
            0.5 * (miss["x0"] + miss["x1"]),
            0.5 * (miss["y0"] + miss["y1"]),
            marker="x",
            s=14,
            c="white",
            linewidths=1.0,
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
    width, height = 3.6 * ncols, 3.1 * nrows + 1.3
    # a fixed layout (in inches): constrained layout measures every label again and
    # again and cost most of a 12-panel map's time
    fig = Figure(figsize=(width, height))
    fig.subplots_adjust(
        left=0.75 / width,
        right=1 - 0.15 / width,
        top=1 - 0.55 / height,
        bottom=1.05 / height,
        wspace=0.32,
        hspace=0.42,
    )
    axes = fig.subplots(nrows, ncols, squeeze=False)
    for k, plan in enumerate(plans):
        ax = axes[k // ncols][k % ncols]
        if plan.dense:
            _draw_cells(ax, plan)
        else:
            _draw_points(ax, plan, cluster_frac)
        if plan.outline is not None:
            ax.plot(plan.outline[:, 0], plan.outline[:, 1], ls="--", lw=0.9, color="0.4", zorder=5)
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
        loc="lower center",
        bbox_to_anchor=(0.5, 0.02 / height),
        ncol=min(len(handles), 5),
        fontsize="small",
        frameon=False,
    )
    if title:
        fig.suptitle(title, fontsize="medium", y=1 - 0.12 / height, va="top")
    return fig


def render_rgb(fig: Any, dpi: int = 110) -> np.ndarray:
    """``fig`` rendered once by Agg at ``dpi``: an ``(h, w, 3)`` uint8 array (no PNG
    encode and decode on the way)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    old = fig.dpi
    try:
        fig.set_dpi(dpi)
        canvas = FigureCanvasAgg(fig)
        canvas.draw()
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()
    finally:
        fig.set_dpi(old)


def palette_png(rgb: np.ndarray, colors: int = 256) -> bytes:
    """An RGB image as a palette PNG: the map colours, black, white and greys exact
    (a bin never changes colour), then the most frequent other colours; every pixel
    takes its nearest entry (exact colours map to themselves); no dithering."""
    import io

    from matplotlib.colors import to_rgb
    from PIL import Image

    exact = [*ALL_COLORS, "black", "white", "0.5", "0.4"]
    fixed = list(dict.fromkeys(tuple(round(255 * c) for c in to_rgb(name)) for name in exact))
    flat_rgb = rgb.reshape(-1, 3).astype(np.uint32)
    packed = (flat_rgb[:, 0] << 16) | (flat_rgb[:, 1] << 8) | flat_rgb[:, 2]
    uniq, inverse, counts = np.unique(packed, return_inverse=True, return_counts=True)
    fixed_codes = {(r << 16) | (g << 8) | b for r, g, b in fixed}
    others = [int(u) for u in uniq[np.argsort(-counts, kind="stable")] if int(u) not in fixed_codes]
    codes = [(r << 16) | (g << 8) | b for r, g, b in fixed] + others[: colors - len(fixed)]
    pal = np.array([[(c >> 16) & 255, (c >> 8) & 255, c & 255] for c in codes], dtype=np.int64)
    urgb = np.stack([(uniq >> 16) & 255, (uniq >> 8) & 255, uniq & 255], 1).astype(np.int64)
    nearest = np.empty(len(uniq), dtype=np.uint8)
    for lo in range(0, len(uniq), 4096):  # bounded memory: 4096 x 256 distances at a time
        d = ((urgb[lo : lo + 4096, None, :] - pal[None, :, :]) ** 2).sum(-1)
        nearest[lo : lo + 4096] = np.argmin(d, axis=1)
    index = nearest[inverse].reshape(rgb.shape[:2])
    img = Image.fromarray(index, mode="P")
    flat = pal.ravel().tolist()
    img.putpalette(flat + [0] * (768 - len(flat)))
    out = io.BytesIO()
    img.save(out, "PNG", compress_level=6)
    return out.getvalue()


def figure_png(fig: Any, dpi: int = 110, colors: int = 256) -> bytes:
    """``fig`` as PNG bytes on a ``colors`` palette (a third to a fifth of the RGB
    size for these plots), no metadata: one Agg rendering (:func:`render_rgb`) and
    :func:`palette_png`."""
    return palette_png(render_rgb(fig, dpi), colors)


def save_figure(
    fig: Any,
    stem: str | os.PathLike[str] | Location,
    formats: Sequence[str] = ("png",),
    dpi: int = 110,
) -> list[Location]:
    """Write ``fig`` as ``<stem>.<fmt>`` for each format (atomically); return the paths.

    ``stem`` is a local path or a key on an object store (:func:`fddflight.store.location`).
    The figure is built once and each format is one rendering of it (PNG through
    :func:`figure_png`; SVG, vector, only when asked: the report embeds PNG, and an SVG
    of a map costs as much again as its PNG), rendered in memory and published whole."""
    from fddflight.store import atomic_write_bytes

    stem = location(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    out = []
    for fmt in formats:
        path = stem.with_name(f"{stem.name}.{fmt}")
        if fmt == "png":
            atomic_write_bytes(path, figure_png(fig, dpi), durable=False)
        else:
            buf = io.BytesIO()
            fig.savefig(buf, format=fmt, dpi=dpi, metadata={"Date": None} if fmt == "svg" else None)
            atomic_write_bytes(path, buf.getvalue(), durable=False)
        out.append(path)
    return out
