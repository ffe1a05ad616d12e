"""Detection-time envelope maps (the paper's Fig. 2 and 3): the data.

The detection time ``t_det`` of every evaluated fault case (grid runs and worst-case
search points) for one ``eta``, placed in the flight domain in panels (altitude against
Mach, altitude against CAS, mass against CG, mass against Mach), one row of panels per
disturbance (so calm air and turbulence never share a dot), coloured by bins that
follow the requirement (:func:`requirement_bins`)::

    t_det <= t_req / 2        green   (well within the requirement)
    t_req / 2 < t_det <= t_req   blue
    t_req < t_det <= t_d        orange  (late: over the requirement, inside the window)
    t_det > t_d                 red     (after the detectability window)
    missed (inf/NaN)            black x

or the paper's bins (:data:`PAPER_BINS`: 1, 2, 3, 6 s) as an option; colours are dark
enough to read on white. Every panel has the envelope's outline and axis ranges from
the envelope (Mach axes from the CAS and altitude ranges, ISA), and a panel with more
points than ``dense`` shows the worst bin per cell of a 2-D grid instead of a cloud.

This module computes (pure pandas/numpy, tested): :func:`detection_time_map_data`,
:func:`map_panels` (the whole drawing plan: facets, ranges, outlines, points or cells),
:func:`worst_per_cell`, :func:`envelope_outline`, :func:`axis_range`, :func:`dodge`;
:mod:`fddflight.report.mapdraw` draws the plan.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

__all__ = [
    "BINS",
    "DEFAULT_PANELS",
    "MISSED",
    "PAPER_BINS",
    "Bin",
    "PanelPlan",
    "axis_range",
    "bin_counts",
    "bin_labels",
    "detection_time_map_data",
    "dodge",
    "envelope_outline",
    "grid_points",
    "mach_from_cas",
    "map_panels",
    "requirement_bins",
    "worst_per_cell",
    "worstcase_points",
]


@dataclass(frozen=True)
class Bin:
    """A colour bin: times in ``(previous upper, upper]`` get ``label`` and ``color``."""

    label: str
    upper_s: float
    color: str


#: the paper's bins (Fig. 2/3), upper edges inclusive; colours darkened to read on
#: white (the paper's cyan and yellow are not)
PAPER_BINS: tuple[Bin, ...] = (
    Bin("<= 1 s", 1.0, "green"),
    Bin("1-2 s", 2.0, "blue"),
    Bin("2-3 s", 3.0, "#0097a7"),
    Bin("3-6 s", 6.0, "#d08c00"),
    Bin("> 6 s", math.inf, "#c62828"),
)
#: the default bins of :func:`bin_labels` (the paper's)
BINS = PAPER_BINS
#: colours of the requirement bins, in order (green, blue, orange, red: readable on
#: white and distinct for the common colour-vision deficiencies by lightness too)
REQUIREMENT_COLORS = ("#1b7837", "#2166ac", "#e08214", "#b2182b")
#: the label of a missed detection (infinite or missing time)
MISSED = "missed"
MISSED_COLOR = "black"
BIN_ORDER: tuple[str, ...] = (*(b.label for b in BINS), MISSED)
BIN_COLORS: dict[str, str] = {**{b.label: b.color for b in BINS}, MISSED: MISSED_COLOR}
#: every colour a map can use (the PNG palette keeps them exact)
ALL_COLORS: tuple[str, ...] = (*dict.fromkeys((*BIN_COLORS.values(), *REQUIREMENT_COLORS)),)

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


def _s(x: float) -> str:
    return f"{x:g}"


def requirement_bins(t_req_s: float, t_d_s: float) -> tuple[Bin, ...]:
    """Bins that follow the requirement: up to ``t_req/2``, up to ``t_req``, up to
    ``t_d``, over ``t_d`` (an edge not above the previous one is dropped).

    Examples
    --------
    >>> [b.label for b in requirement_bins(2.0, 5.0)]
    ['<= 1 s (t_req/2)', '1-2 s (t_req)', '2-5 s (t_d)', '> 5 s']
    >>> [b.label for b in requirement_bins(5.0, 5.0)]
    ['<= 2.5 s (t_req/2)', '2.5-5 s (t_req)', '> 5 s']
    """
    t_req, t_d = float(t_req_s), float(t_d_s)
    edges = [(t_req / 2.0, "t_req/2"), (t_req, "t_req"), (t_d, "t_d")]
    out: list[Bin] = []
    lo = 0.0
    colors = list(REQUIREMENT_COLORS)
    for edge, name in edges:
        if edge <= lo:
            continue
        label = f"<= {_s(edge)} s ({name})" if lo == 0.0 else f"{_s(lo)}-{_s(edge)} s ({name})"
        out.append(Bin(label, edge, colors[len(out)]))
        lo = edge
    out.append(Bin(f"> {_s(lo)} s", math.inf, colors[-1]))
    return tuple(out)


def bin_labels(times: Iterable[float] | float, bins: Sequence[Bin] = BINS) -> np.ndarray:
    """The bin label of each detection time [s] (default the paper's :data:`BINS`).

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
    edges = np.array([b.upper_s for b in bins[:-1]])
    # searchsorted side="left": t == edge goes to that edge's bin (upper edge inclusive)
    idx = np.searchsorted(edges, t[finite], side="left")
    labels = np.array([b.label for b in bins], dtype=object)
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
    *,
    bins: Sequence[Bin] = BINS,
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
    bins : sequence of Bin
        The colour bins (default the paper's; :func:`requirement_bins` for the
        requirement's). ``data.attrs["bin_colors"]`` keeps their colours in order.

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
    order = [*(b.label for b in bins), MISSED]
    colors = {**{b.label: b.color for b in bins}, MISSED: MISSED_COLOR}
    df["bin"] = pd.Categorical(bin_labels(t, bins) if len(df) else [], categories=order)
    df["color"] = df["bin"].map(colors).astype(object)
    if "source" not in df.columns:
        df["source"] = "grid"
    first = [*POINT_COLUMNS, "mach", "detection_time_s", "bin", "color", "source"]
    df = df[first + [c for c in df.columns if c not in first]]
    rank = np.argsort(t, kind="stable")  # inf sorts last
    out = df.iloc[rank].reset_index(drop=True)
    out.attrs["bin_colors"] = colors
    return out


def bin_counts(data: pd.DataFrame) -> dict[str, int]:
    """Number of points per bin label, in the data's bin order."""
    order = list(data["bin"].cat.categories) if "bin" in data else list(BIN_ORDER)
    counts = data["bin"].value_counts() if len(data) else pd.Series(dtype=int)
    return {label: int(counts.get(label, 0)) for label in order}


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


# --------------------------------------------------------------------------- panels


def _mach_range(envelope: Mapping[str, tuple[float, float]]) -> tuple[float, float] | None:
    if "cas_kt" not in envelope or "altitude_ft" not in envelope:
        return None
    (c0, c1), (h0, h1) = envelope["cas_kt"], envelope["altitude_ft"]
    # Mach grows with CAS and with altitude at a fixed CAS
    return float(mach_from_cas(c0, h0)[0]), float(mach_from_cas(c1, h1)[0])


def axis_range(
    col: str, envelope: Mapping[str, tuple[float, float]], pad: float = 0.06
) -> tuple[float, float] | None:
    """The drawn range of an axis: the envelope's (Mach: from its CAS and altitude
    ranges), padded by ``pad`` of its width; a fixed axis (lo == hi) gets +-10 % (at
    least +-0.5, Mach +-0.02) around its value. None when the envelope does not say."""
    rng = _mach_range(envelope) if col == "mach" else envelope.get(col)
    if rng is None:
        return None
    lo, hi = float(rng[0]), float(rng[1])
    if hi - lo <= 1e-9 * max(1.0, abs(hi)):
        half = 0.02 if col == "mach" else max(abs(hi) * 0.1, 0.5)
        return hi - half, hi + half
    w = hi - lo
    return lo - pad * w, hi + pad * w


def envelope_outline(
    xcol: str, ycol: str, envelope: Mapping[str, tuple[float, float]], n: int = 24
) -> np.ndarray | None:
    """The envelope's outline in a panel, a closed polygon ``(k, 2)`` of (x, y).

    A box for two envelope axes; with Mach on one axis against altitude, the curves of
    constant CAS (the range's ends) closed by the altitude limits (ISA); against any
    other axis a box over the envelope's Mach range. None when the envelope lacks an
    axis.

    Examples
    --------
    >>> env = {"altitude_ft": (15000, 20500), "cas_kt": (260, 290), "mass_t": (42, 82)}
    >>> envelope_outline("cas_kt", "altitude_ft", env)[:, 0].tolist()
    [260.0, 290.0, 290.0, 260.0, 260.0]
    """
    if "mach" not in (xcol, ycol):
        if xcol not in envelope or ycol not in envelope:
            return None
        (x0, x1), (y0, y1) = envelope[xcol], envelope[ycol]
        return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]], dtype=float)
    other = ycol if xcol == "mach" else xcol
    if other == "altitude_ft" and "cas_kt" in envelope and "altitude_ft" in envelope:
        (c0, c1), (h0, h1) = envelope["cas_kt"], envelope["altitude_ft"]
        h = np.linspace(h0, h1, n)
        m_lo, m_hi = mach_from_cas(np.full(n, c0), h), mach_from_cas(np.full(n, c1), h)
        mach = np.concatenate([m_lo, m_hi[::-1], m_lo[:1]])
        alt = np.concatenate([h, h[::-1], h[:1]])
        pts = np.stack([mach, alt], 1)
    else:
        mr = _mach_range(envelope)
        if mr is None or other not in envelope:
            return None
        (o0, o1) = envelope[other]
        pts = np.array(
            [[mr[0], o0], [mr[1], o0], [mr[1], o1], [mr[0], o1], [mr[0], o0]], dtype=float
        )
    return pts if xcol == "mach" else pts[:, ::-1].copy()


def worst_per_cell(
    data: pd.DataFrame,
    xcol: str,
    ycol: str,
    xlim: tuple[float, float],
    ylim: tuple[float, float],
    n: int = 14,
) -> pd.DataFrame:
    """The worst case of each cell of an ``n x n`` grid over ``xlim x ylim``.

    Returns one row per non-empty cell: its indices ``ix, iy`` (``attrs["n"]`` cells a
    side), ``x0, x1, y0, y1``, ``count``, the worst
    ``detection_time_s`` (a miss is worst), its ``bin`` and ``color``, and the
    ``run_id`` of the worst case when the data has one.
    """
    cols = [
        "ix",
        "iy",
        "x0",
        "x1",
        "y0",
        "y1",
        "count",
        "detection_time_s",
        "bin",
        "color",
        "run_id",
    ]
    if not len(data):
        return pd.DataFrame(columns=cols)
    x = data[xcol].to_numpy(dtype=float)
    y = data[ycol].to_numpy(dtype=float)
    ex = np.linspace(xlim[0], xlim[1], n + 1)
    ey = np.linspace(ylim[0], ylim[1], n + 1)
    ix = np.clip(np.searchsorted(ex, x, side="right") - 1, 0, n - 1)
    iy = np.clip(np.searchsorted(ey, y, side="right") - 1, 0, n - 1)
    df = data.assign(_ix=ix, _iy=iy, _t=data["detection_time_s"].to_numpy(dtype=float))
    # the data is sorted by time ascending (misses last): the last row of a cell is worst
    worst = df.groupby(["_ix", "_iy"], sort=True).tail(1).set_index(["_ix", "_iy"])
    counts = df.groupby(["_ix", "_iy"], sort=True).size()
    out = pd.DataFrame(
        {
            "ix": worst.index.get_level_values(0).to_numpy(),
            "iy": worst.index.get_level_values(1).to_numpy(),
            "x0": ex[worst.index.get_level_values(0)],
            "x1": ex[worst.index.get_level_values(0) + 1],
            "y0": ey[worst.index.get_level_values(1)],
            "y1": ey[worst.index.get_level_values(1) + 1],
            "count": counts.loc[worst.index].to_numpy(),
            "detection_time_s": worst["_t"].to_numpy(),
            "bin": worst["bin"].astype(str).to_numpy(),
            "color": worst["color"].to_numpy(),
            "run_id": worst["run_id"].to_numpy() if "run_id" in worst else None,
        }
    )
    out = out.reset_index(drop=True)
    out.attrs["n"] = n
    return out


@dataclass
class PanelPlan:
    """One panel of a map: what to draw and where (see :func:`map_panels`)."""

    facet: str  # the disturbance (or "all")
    xcol: str
    ycol: str
    xlim: tuple[float, float] | None
    ylim: tuple[float, float] | None
    outline: np.ndarray | None
    points: pd.DataFrame  # the facet's map data (drawing order)
    cells: pd.DataFrame | None = None  # worst per cell when dense, else None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def dense(self) -> bool:
        return self.cells is not None


def map_panels(
    data: pd.DataFrame,
    panels: Sequence[tuple[str, str]] = DEFAULT_PANELS,
    envelope: Mapping[str, tuple[float, float]] | None = None,
    *,
    facet: str | None = "disturbance_id",
    facet_order: Sequence[str] = (),
    dense: int = 400,
    cells: int = 14,
) -> list[PanelPlan]:
    """The drawing plan of a map: one row of ``panels`` per value of ``facet`` (the
    disturbance; None or a missing column: one row; rows in ``facet_order``, e.g. the
    scenario's disturbances, then the others by name), each panel with its axis ranges
    and outline from ``envelope`` and, above ``dense`` points, the worst per cell.

    Axis ranges come from the envelope (:func:`axis_range`), widened only to keep a
    point that lies outside it; without an envelope, from the data.
    """
    env = dict(envelope or {})
    if facet and facet in data.columns and len(data):
        present = set(data[facet].astype(str))
        values = [v for v in facet_order if v in present]
        values += sorted(present - set(values))
        groups = [(v, data[data[facet].astype(str) == v]) for v in values]
    else:
        groups = [("all", data)]
    out: list[PanelPlan] = []
    for value, sub in groups:
        for xcol, ycol in panels:
            lims = []
            for col in (xcol, ycol):
                rng = axis_range(col, env)
                vals = sub[col].to_numpy(dtype=float) if len(sub) else np.array([])
                if rng is None and vals.size:
                    lo, hi = float(vals.min()), float(vals.max())
                    w = hi - lo if hi > lo else max(abs(hi) * 0.1, 0.5)
                    rng = (lo - 0.06 * w, hi + 0.06 * w)
                elif rng is not None and vals.size:
                    rng = (min(rng[0], float(vals.min())), max(rng[1], float(vals.max())))
                lims.append(rng)
            plan = PanelPlan(
                value,
                xcol,
                ycol,
                lims[0],
                lims[1],
                envelope_outline(xcol, ycol, env),
                sub.reset_index(drop=True),
            )
            if len(sub) > dense and lims[0] is not None and lims[1] is not None:
                plan.cells = worst_per_cell(sub, xcol, ycol, lims[0], lims[1], cells)
            out.append(plan)
    return out
