"""Detection-time envelope maps (the paper's Fig. 2 and 3).

The detection time ``t_det`` of every evaluated fault case (grid runs and
worst-case search points) for one ``eta``, placed in the flight domain in panels
(altitude against Mach, altitude against CAS, mass against CG, mass against Mach),
coloured by the paper's bins::

    t_det <= 1 s        green      (1 s itself is green)
    1 s < t_det <= 2 s  blue
    2 s < t_det <= 3 s  cyan
    3 s < t_det <= 6 s  yellow
    t_det > 6 s         red
    missed (inf/NaN)    black x

:func:`detection_time_map_data` computes the table (pure pandas/numpy, tested);
:func:`draw_detection_time_map` draws it (matplotlib, no pyplot state);
:func:`save_figure` writes PNG and SVG. :func:`grid_points` and
:func:`worstcase_points` gather the inputs from a results folder.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

__all__ = [
    "BINS",
    "DEFAULT_PANELS",
    "MISSED",
    "Bin",
    "bin_counts",
    "bin_labels",
    "detection_time_map_data",
    "dodge",
    "figure_png",
    "draw_detection_time_map",
    "grid_points",
    "mach_from_cas",
    "save_figure",
    "worstcase_points",
]


@dataclass(frozen=True)
class Bin:
    """A colour bin: times in ``(previous upper, upper]`` get ``label`` and ``color``."""

    label: str
    upper_s: float
    color: str


#: the paper's bins, upper edges inclusive
BINS: tuple[Bin, ...] = (
    Bin("<= 1 s", 1.0, "green"),
    Bin("1-2 s", 2.0, "blue"),
    Bin("2-3 s", 3.0, "cyan"),
    Bin("3-6 s", 6.0, "yellow"),
    Bin("> 6 s", math.inf, "red"),
)
#: the label of a missed detection (infinite or missing time)
MISSED = "missed"
MISSED_COLOR = "black"
BIN_ORDER: tuple[str, ...] = (*(b.label for b in BINS), MISSED)
BIN_COLORS: dict[str, str] = {**{b.label: b.color for b in BINS}, MISSED: MISSED_COLOR}

AXIS_LABELS = {
    "altitude_ft": "altitude [ft]",
    "cas_kt": "CAS [kt]",
    "mach": "Mach [-]",
    "mass_t": "mass [t]",
    "cg_mac": "CG [% MAC]",
}
#: (x, y) of each panel
DEFAULT_PANELS: tuple[tuple[str, str], ...] = (
    ("mach", "altitude_ft"),
    ("cas_kt", "altitude_ft"),
    ("cg_mac", "mass_t"),
    ("mach", "mass_t"),
)
POINT_COLUMNS = ("altitude_ft", "cas_kt", "mass_t", "cg_mac")


def bin_labels(times: Iterable[float] | float) -> np.ndarray:
    """The bin label of each detection time [s] (see :data:`BINS`).

    Upper edges are inclusive: 1.0 s is ``'<= 1 s'``, 1.0000001 s ``'1-2 s'``;
    ``inf`` and NaN are ``'missed'``. Negative times (an alarm already on at the
    onset row cannot give one; they are refused) raise ``ValueError``.

    Examples
    --------
    >>> bin_labels([0.5, 1.0, 1.0000001, 6.0, 6.5, float("inf")]).tolist()
    ['<= 1 s', '<= 1 s', '1-2 s', '3-6 s', '> 6 s', 'missed']
    """
    t = np.atleast_1d(np.asarray(times, dtype=float))
    if np.any(t < 0):
        raise ValueError("detection times must be >= 0")
    out = np.full(t.shape, MISSED, dtype=object)
    finite = np.isfinite(t)
    edges = np.array([b.upper_s for b in BINS[:-1]])
    # searchsorted side="left": t == edge goes to that edge's bin (upper edge inclusive)
    idx = np.searchsorted(edges, t[finite], side="left")
    labels = np.array([b.label for b in BINS], dtype=object)
    out[finite] = labels[idx]
    return out


def mach_from_cas(cas_kt: Any, altitude_ft: Any) -> np.ndarray:
    """Mach of a calibrated airspeed at a pressure altitude, ISA (troposphere and
    the isothermal layer up to 65 617 ft), subsonic compressible flow.

    Used only where a point carries no Mach of its own (a trace's trimmed Mach is
    preferred); it agrees with JSBSim's trim to about 3e-4.

    Examples
    --------
    >>> round(float(mach_from_cas(275.0, 17750.0)[0]), 3)
    0.574
    """
    cas = np.atleast_1d(np.asarray(cas_kt, dtype=float))
    h = np.atleast_1d(np.asarray(altitude_ft, dtype=float))
    p0, a0 = 2116.22, 661.4786  # psf, kt
    p_trop = p0 * np.power(np.clip(1.0 - 6.8755856e-6 * h, 1e-9, None), 5.2558797)
    p_11 = p0 * (1.0 - 6.8755856e-6 * 36089.24) ** 5.2558797
    p = np.where(h <= 36089.24, p_trop, p_11 * np.exp(-(h - 36089.24) / 20805.8))
    qc = p0 * ((1.0 + 0.2 * (cas / a0) ** 2) ** 3.5 - 1.0)
    return np.sqrt(5.0 * ((qc / p + 1.0) ** (2.0 / 7.0) - 1.0))


def detection_time_map_data(
    points: pd.DataFrame | Sequence[Mapping[str, Any]],
    detection_time_s: Sequence[float] | None = None,
) -> pd.DataFrame:
    """The table a detection-time map draws: one row per evaluated fault case.

    Parameters
    ----------
    points : DataFrame or sequence of mappings
        Columns ``altitude_ft, cas_kt, mass_t, cg_mac``; optional ``mach`` (NaN
        or missing: from CAS and altitude by :func:`mach_from_cas`),
        ``detection_time_s`` (inf or NaN: missed), ``source`` (``grid``,
        ``search``, ...) and any other columns (kept, e.g. ``run_id``).
    detection_time_s : sequence of float, optional
        Detection times, overriding the column.

    Returns
    -------
    pandas.DataFrame
        The point columns, ``mach``, ``detection_time_s`` (missed as ``inf``),
        ``bin`` (a label of :data:`BIN_ORDER`, categorical in that order),
        ``color``, ``source``, then the other input columns; rows in drawing order:
        by detection time ascending, missed last, so the worst cases end on top.
    """
    df = pd.DataFrame(points).copy()
    missing = [c for c in POINT_COLUMNS if c not in df.columns]
    if missing:
        raise ValueError(f"points lack column(s) {', '.join(missing)}")
    if detection_time_s is not None:
        if len(detection_time_s) != len(df):
            raise ValueError(f"{len(detection_time_s)} detection times for {len(df)} points")
        df["detection_time_s"] = np.asarray(detection_time_s, dtype=float)
    if "detection_time_s" not in df.columns:
        raise ValueError("no detection_time_s column and no detection times given")
    for col in POINT_COLUMNS:
        df[col] = pd.to_numeric(df[col], errors="raise").astype(float)
    t = pd.to_numeric(df["detection_time_s"], errors="coerce").to_numpy(dtype=float, copy=True)
    t = np.where(np.isnan(t), np.inf, t)
    df["detection_time_s"] = t
    mach = (
        pd.to_numeric(df["mach"], errors="coerce").to_numpy(dtype=float, copy=True)
        if "mach" in df.columns
        else np.full(len(df), np.nan)
    )
    fill = np.isnan(mach)
    if fill.any():
        mach[fill] = mach_from_cas(
            df["cas_kt"].to_numpy()[fill], df["altitude_ft"].to_numpy()[fill]
        )
    df["mach"] = mach
    df["bin"] = pd.Categorical(bin_labels(t) if len(df) else [], categories=list(BIN_ORDER))
    df["color"] = df["bin"].map(BIN_COLORS).astype(object)
    if "source" not in df.columns:
        df["source"] = "grid"
    first = [*POINT_COLUMNS, "mach", "detection_time_s", "bin", "color", "source"]
    df = df[first + [c for c in df.columns if c not in first]]
    order = np.argsort(t, kind="stable")  # inf sorts last
    return df.iloc[order].reset_index(drop=True)


def bin_counts(data: pd.DataFrame) -> dict[str, int]:
    """Number of points per bin label, in :data:`BIN_ORDER`."""
    counts = data["bin"].value_counts() if len(data) else pd.Series(dtype=int)
    return {label: int(counts.get(label, 0)) for label in BIN_ORDER}


# --------------------------------------------------------------------------- gathering


def grid_points(rows: pd.DataFrame) -> pd.DataFrame:
    """Fault runs of the grid as map points, from their rows of the per-run results table
    (:mod:`fddflight.evidence.table`; fault-free rows are dropped)."""
    keep = [
        c
        for c in (*POINT_COLUMNS, "mach", "run_id", "fault_id", "maneuver_id", "disturbance_id")
        if c in rows.columns
    ]
    fault = rows[rows["is_fault"].astype(bool)] if "is_fault" in rows.columns else rows
    df = fault[keep].reset_index(drop=True).copy()
    df["detection_time_s"] = fault["detection_time_s"].to_numpy(dtype=float)
    df["source"] = "grid"
    return df


def worstcase_points(
    points: pd.DataFrame | None,
    label: str | Sequence[str],
    exclude_run_ids: Iterable[str] = (),
) -> pd.DataFrame:
    """Fault points of ``worstcase/points.parquet`` for the eta named ``label`` (a
    tuning problem or ``nominal``; or several names of the same eta: the first that
    has rows is used), as map points with ``source`` ``search``.

    ``points.parquet`` (docs/worstcase.md) has one row per (point, eta): ``eta``
    names the eta, ``kind`` is ``free`` or ``fault``, ``source`` ``grid`` (a
    campaign run) or another origin, ``t_det`` the detection time for the eta's
    ``J_th`` (inf: missed; null: not evaluated, e.g. a trim failure). Kept: fault
    rows with a ``t_det``, not from the grid and not in ``exclude_run_ids`` (the
    grid runs the map already holds). An empty frame when nothing matches.
    """
    cols = [*POINT_COLUMNS, "mach", "run_id", "fault_id", "detection_time_s", "source"]
    empty = pd.DataFrame(columns=cols)
    need = {*POINT_COLUMNS, "eta", "t_det"}
    if points is None or not len(points) or not need <= set(points.columns):
        return empty
    names = points["eta"].astype(str)
    labels = [label] if isinstance(label, str) else list(label)
    hit = next((lab for lab in labels if (names == lab).any()), None)
    if hit is None:
        return empty
    df = points[names == hit]
    if "kind" in df.columns:
        df = df[df["kind"].astype(str) == "fault"]
    elif "fault_id" in df.columns:
        df = df[df["fault_id"].notna()]
    if "source" in df.columns:
        df = df[df["source"].astype(str) != "grid"]
    if "run_id" in df.columns:
        df = df[~df["run_id"].astype(str).isin(set(map(str, exclude_run_ids)))]
    t = pd.to_numeric(df["t_det"], errors="coerce")
    df = df[t.notna()]
    keep = [
        c
        for c in (*POINT_COLUMNS, "mach", "run_id", "fault_id", "maneuver_id", "disturbance_id")
        if c in df.columns
    ]
    out = df[keep].reset_index(drop=True).copy()
    out["detection_time_s"] = pd.to_numeric(df["t_det"], errors="coerce").to_numpy(dtype=float)
    out["source"] = "search"
    return out


# --------------------------------------------------------------------------- drawing


def dodge(
    x: Sequence[float], y: Sequence[float], span: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Spread points that share a place over a small square lattice around it.

    Points closer than a third of ``span`` on both axes share a place (its centre is
    their mean). The ``k`` points of a place (in input order: the map data's order,
    fastest first) fill a ``m x m`` lattice, ``m = ceil(sqrt(k))``, row by row from
    the top left, centred on the place, ``span`` wide and high at most (data units).
    A lone point stays where it is.

    Returns
    -------
    (x, y, m) : numpy.ndarray
        The new coordinates and each point's lattice size (1 for a lone point).

    Examples
    --------
    >>> xs, ys, m = dodge([0, 0, 0, 0, 5], [0, 0, 0, 0, 5], span=(1.0, 1.0))
    >>> xs.tolist(), ys.tolist(), m.tolist()
    ([-0.25, 0.25, -0.25, 0.25, 5.0], [0.25, 0.25, -0.25, -0.25, 5.0], [2, 2, 2, 2, 1])
    """
    xa = np.asarray(x, dtype=float)
    ya = np.asarray(y, dtype=float)
    ox, oy = xa.copy(), ya.copy()
    side = np.ones(len(xa), dtype=np.int64)
    qx, qy = span[0] / 3.0, span[1] / 3.0
    groups: dict[tuple[int, int], list[int]] = {}
    for i in range(len(xa)):
        key = (int(np.floor(xa[i] / qx + 0.5)), int(np.floor(ya[i] / qy + 0.5)))
        groups.setdefault(key, []).append(i)
    for idx in groups.values():
        k = len(idx)
        if k == 1:
            continue
        m = math.ceil(math.sqrt(k))
        cx, cy = float(xa[idx].mean()), float(ya[idx].mean())
        step_x, step_y = span[0] / m, span[1] / m
        for j, i in enumerate(idx):
            r, c = divmod(j, m)
            ox[i] = cx + (c - (m - 1) / 2) * step_x
            oy[i] = cy - (r - (m - 1) / 2) * step_y
            side[i] = m
    return ox, oy, side


def _extent(values: pd.Series, rng: tuple[float, float] | None) -> tuple[float, float, bool]:
    """(lo, hi, fixed) of an axis over the data and the envelope; a fixed axis (one
    value) gets a window of +-10 % of its value (at least +-0.5) around it."""
    lo, hi = (float(values.min()), float(values.max())) if len(values) else (0.0, 1.0)
    if rng is not None:
        lo, hi = min(lo, rng[0]), max(hi, rng[1])
    if hi - lo > 1e-9 * max(1.0, abs(hi)):
        return lo, hi, False
    half = max(abs(hi) * 0.1, 0.5)
    return hi - half, hi + half, True


def draw_detection_time_map(
    data: pd.DataFrame,
    panels: Sequence[tuple[str, str]] = DEFAULT_PANELS,
    title: str | None = None,
    *,
    envelope: Mapping[str, tuple[float, float]] | None = None,
    cluster_frac: float = 0.09,
) -> Any:
    """Draw :func:`detection_time_map_data` output; returns a matplotlib Figure.

    Grid runs are squares, search points dots, missed detections black crosses.
    Cases that share a place in a panel (the grid's runs: every maneuver,
    disturbance and fault at one envelope point, and points that differ only in
    the axes not shown) are spread by :func:`dodge` over a small lattice around
    it, fastest top left, slowest bottom right, so every case stays visible.
    ``envelope`` (``{axis: (lo, hi)}``) draws the envelope box (dashed) in panels
    whose both axes it names; ``cluster_frac`` is a cluster's size as a fraction
    of the axis range.
    """
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Rectangle

    n = len(panels)
    ncols = 2 if n > 1 else 1
    nrows = math.ceil(n / ncols)
    fig = Figure(figsize=(5.2 * ncols, 4.0 * nrows + 0.9), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    markers = {"grid": ("s", 60.0), "search": ("o", 16.0)}
    source = data["source"].astype(str).to_numpy() if len(data) else np.array([], dtype=str)
    labels = data["bin"].astype(str).to_numpy() if len(data) else np.array([], dtype=str)
    for ax, (xcol, ycol) in zip(axes, panels, strict=False):
        env = envelope or {}
        ext = [_extent(data[c], env.get(c)) for c in (xcol, ycol)]
        span = (cluster_frac * (ext[0][1] - ext[0][0]), cluster_frac * (ext[1][1] - ext[1][0]))
        # only grid runs share places by construction; search points stay where they are
        xs = data[xcol].to_numpy(dtype=float, copy=True)
        ys = data[ycol].to_numpy(dtype=float, copy=True)
        side = np.ones(len(data), dtype=np.int64)
        grid = source == "grid"
        if grid.any():
            xs[grid], ys[grid], side[grid] = dodge(xs[grid], ys[grid], span)
        for src in dict.fromkeys(source):
            marker, base = markers.get(src, ("o", 16.0))
            for label in BIN_ORDER:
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
                            c=BIN_COLORS[label],
                            edgecolors="black",
                            linewidths=0.3,
                            zorder=3,
                        )
        if envelope and xcol in envelope and ycol in envelope:
            (x0, x1), (y0, y1) = envelope[xcol], envelope[ycol]
            ax.add_patch(
                Rectangle(
                    (x0, y0), x1 - x0, y1 - y0, fill=False, ls="--", lw=0.8, ec="0.4", zorder=1
                )
            )
        ax.set_xlabel(AXIS_LABELS.get(xcol, xcol))
        ax.set_ylabel(AXIS_LABELS.get(ycol, ycol))
        ax.grid(True, lw=0.3, alpha=0.6)
        ax.margins(0.08)
        for (lo, hi, fixed), setlim in zip(ext, (ax.set_xlim, ax.set_ylim), strict=True):
            if fixed:  # one value: a window around it, not a zoom onto the lattice
                setlim(lo, hi)
    for ax in axes[n:]:
        ax.set_visible(False)
    counts = bin_counts(data)
    handles = []
    for label in BIN_ORDER:
        if label == MISSED:
            h = Line2D([], [], ls="", marker="x", color=MISSED_COLOR, mew=1.6, ms=7)
        else:
            h = Line2D([], [], ls="", marker="o", mfc=BIN_COLORS[label], mec="black", ms=7)
        handles.append((h, f"{label} ({counts[label]})"))
    sources = sorted(set(data["source"].astype(str))) if len(data) else []
    for s in sources:
        m, _ = markers.get(s, ("o", 18))
        handles.append((Line2D([], [], ls="", marker=m, mfc="white", mec="black", ms=7), s))
    fig.legend(
        [h for h, _ in handles],
        [t for _, t in handles],
        loc="outside lower center",
        ncol=min(len(handles), 8),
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
    exact = [*BIN_COLORS.values(), "white", "0.5"]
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
