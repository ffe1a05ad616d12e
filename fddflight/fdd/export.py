"""Export a tuned detector: its exact discrete recursion as JSON and as C99.

An exported detector is what :class:`~fddflight.fdd.detector.OnlineDetector` runs in
the simulation loop, written down so another program can run it without Python:

- :func:`detector_document` the JSON document (coefficients, steady-state start,
  ``eta``, ``J_th``, where they came from);
- :func:`c_sources` a C99 header and source (no dependency beyond the C standard
  headers, no ``libm``): a state struct, ``<prefix>_init(state, y0, u0)`` and
  ``<prefix>_step(state, y, u) -> {r, theta, alarm}``;
- :func:`export_files` the three files' names and texts.

The recursion, per row ``n`` (``docs/architecture.md``'s sampling convention), with
the residual on a common denominator ``a`` of order ``N`` in direct form I::

    r_n     = sum_{k=0..N} b_y[k] y_{n-k} + sum_{k=1..N} b_u[k] u_{n-k}
              - sum_{k=1..N} a[k] r_{n-k}
    theta_n = alpha |r_n| + beta I_n
    I_{n+1} = g |r_n| + e I_n,          I_0 = 0
    alarm_n = theta_n >= J_th

with ``e = exp(-gamma dt)`` and ``g = (1 - e)/gamma`` (``dt`` for ``gamma = 0``).
``init(y0, u0)`` puts the residual filter at rest as if ``y0, u0`` had been applied
forever: every past ``y`` is ``y0``, every past ``u`` is ``u0``, every past ``r`` is
``r_ss = (ss_y y0 + ss_u u0) / ss_den``. The C code evaluates every sum in the same
order as the Python stepper, with the same constants (written as exact hexadecimal
floating literals), so compiled without floating-point contraction (``-std=c99``, or
``-ffp-contract=off``) it gives the Python detector's numbers bit for bit.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from typing import Any

from fddflight.fdd.evaluation import Narendra
from fddflight.fdd.residual import LinearResidual

__all__ = [
    "EXPORT_FORMAT",
    "EXPORT_FORMAT_VERSION",
    "c_sources",
    "detector_document",
    "detector_from_document",
    "export_files",
]

EXPORT_FORMAT = "fddflight-detector"
EXPORT_FORMAT_VERSION = 1

_PREFIX = re.compile(r"^[A-Za-z_][A-Za-z0-9_]{0,40}$")


def _steady_state_constants(residual: LinearResidual) -> tuple[float, float, float]:
    """``(ss_y, ss_u, ss_den)`` with ``r_ss = (ss_y y0 + ss_u u0) / ss_den``.

    Computed the way :meth:`OnlineDetector.reset` does: order 1 through
    :meth:`LinearResidual.steady_state` (numpy sums), higher orders through
    :meth:`ResidualStepper.reset` (Python sums of the coefficients and of ``-a``).
    """
    by, bu, a = residual.common
    if residual.order == 1:
        import numpy as np

        return float(np.sum(by)), float(np.sum(bu)), float(np.sum(a))
    na = [-float(c) for c in a]
    return sum(float(c) for c in by), sum(float(c) for c in bu), 1.0 - sum(na[1:])


def detector_document(
    residual: LinearResidual,
    narendra: Narendra,
    threshold: float,
    *,
    source: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The JSON document of a detector (``detector.json``).

    Parameters
    ----------
    residual : LinearResidual
        Residual generator.
    narendra : Narendra
        Evaluation filter; its ``dt`` must equal ``residual.dt``.
    threshold : float
        ``J_th``, finite.
    source : mapping, optional
        Where the detector comes from (results folder, scenario, tuning file, ...);
        stored as given under ``"source"``.

    Returns
    -------
    dict
        Strict-JSON-serialisable; see the module docstring for the recursion its
        ``residual.common`` and ``evaluation`` coefficients define.

    Raises
    ------
    ValueError
        For a non-finite threshold or mismatched sample times.

    Examples
    --------
    >>> res = LinearResidual.actuator_first_order(a=10.0, k0=15.7, dt=0.01)
    >>> doc = detector_document(res, Narendra(1.0, 0.0, 0.0, 0.01), 0.1)
    >>> doc["residual"]["order"], doc["threshold"]["J_th"]
    (1, 0.1)
    """
    threshold = float(threshold)
    if not math.isfinite(threshold):
        raise ValueError(f"J_th must be finite to export a detector, got {threshold!r}")
    if not math.isclose(residual.dt, narendra.dt, rel_tol=1e-12):
        raise ValueError(
            f"residual.dt = {residual.dt!r} differs from narendra.dt = {narendra.dt!r}"
        )
    by, bu, a = residual.common
    ss_y, ss_u, ss_den = _steady_state_constants(residual)
    design = residual.actuator_design
    return {
        "format": EXPORT_FORMAT,
        "format_version": EXPORT_FORMAT_VERSION,
        "dt_s": residual.dt,
        "residual": {
            "design": None
            if design is None
            else {"kind": "actuator_first_order", "a_1ps": design[0], "k0_1ps": design[1]},
            "paths": {
                "b_y": list(residual.b_y),
                "a_y": list(residual.a_y),
                "b_u": list(residual.b_u),
                "a_u": list(residual.a_u),
            },
            "order": residual.order,
            "common": {
                "b_y": [float(c) for c in by],
                "b_u": [float(c) for c in bu],
                "a": [float(c) for c in a],
            },
            "steady_state": {"ss_y": ss_y, "ss_u": ss_u, "ss_den": ss_den},
            "recursion": "r_n = sum_{k=0..N} b_y[k] y_{n-k} + sum_{k=1..N} b_u[k] u_{n-k} "
            "- sum_{k=1..N} a[k] r_{n-k}; before row 0: y = y0, u = u0, "
            "r = (ss_y y0 + ss_u u0) / ss_den",
        },
        "evaluation": {
            "alpha": narendra.alpha,
            "beta": narendra.beta,
            "gamma_1ps": narendra.gamma,
            "decay": narendra.decay,
            "gain": narendra.gain,
            "recursion": "theta_n = alpha |r_n| + beta I_n; I_{n+1} = gain |r_n| + decay I_n; "
            "I_0 = 0 (decay = exp(-gamma dt), gain = (1 - decay)/gamma, dt for gamma = 0)",
        },
        "threshold": {"J_th": threshold, "decision": "alarm_n = theta_n >= J_th"},
        "source": dict(source or {}),
    }


def detector_from_document(doc: Mapping[str, Any]) -> Any:
    """Rebuild the :class:`~fddflight.fdd.detector.OnlineDetector` a document describes.

    Uses the document's per-path coefficients, so a round trip gives an equal
    residual (``LinearResidual.__eq__``) and evaluation filter.

    Raises
    ------
    ValueError
        For a document of another format or missing keys.
    """
    from fddflight.fdd.detector import OnlineDetector

    if doc.get("format") != EXPORT_FORMAT:
        raise ValueError(f"not an exported detector (format {doc.get('format')!r})")
    try:
        p = doc["residual"]["paths"]
        dt = float(doc["dt_s"])
        res = LinearResidual(p["b_y"], p["a_y"], p["b_u"], p["a_u"], dt)
        ev = doc["evaluation"]
        nar = Narendra(ev["alpha"], ev["beta"], ev["gamma_1ps"], dt)
        return OnlineDetector(res, nar, float(doc["threshold"]["J_th"]))
    except (KeyError, TypeError) as exc:
        raise ValueError(f"exported detector: missing or malformed key {exc}") from None


# --------------------------------------------------------------------------- C


def _lit(x: float) -> str:
    """An exact C99 hexadecimal floating literal with the decimal value as a comment."""
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"cannot write a non-finite constant {x!r} as C")
    return f"{x.hex()} /* {x!r} */"


def _array(values: list[float], indent: str = "    ") -> str:
    return "{\n" + "".join(f"{indent}{_lit(v)},\n" for v in values) + "}"


def c_sources(doc: Mapping[str, Any], prefix: str = "fdd_detector") -> tuple[str, str]:
    """C99 header and source of an exported detector.

    Parameters
    ----------
    doc : mapping
        A :func:`detector_document`.
    prefix : str
        Prefix of every public name (``<prefix>_state``, ``<prefix>_init``,
        ``<prefix>_step``, ``<PREFIX>_ORDER``) and of the file names; a C identifier.

    Returns
    -------
    header, source : str
        ``<prefix>.h`` and ``<prefix>.c``. The source includes the header by that
        name.

    Raises
    ------
    ValueError
        For a prefix that is not a C identifier.
    """
    if not _PREFIX.match(prefix):
        raise ValueError(f"prefix {prefix!r} is not a C identifier (letters, digits, _)")
    upper = prefix.upper()
    res, ev, thr = doc["residual"], doc["evaluation"], doc["threshold"]
    n = int(res["order"])
    by, bu, a = res["common"]["b_y"], res["common"]["b_u"], res["common"]["a"]
    na = [-float(c) for c in a]  # the stepper adds -a[k] r_{n-k}
    ss = res["steady_state"]
    src = doc.get("source") or {}
    what = ", ".join(f"{k} {v}" for k, v in src.items() if isinstance(v, str | int | float))
    header = f"""\
/* {prefix}.h -- fault detector exported by fddflight ({EXPORT_FORMAT} v{EXPORT_FORMAT_VERSION}).
 * {what or "no source recorded"}
 *
 * Residual generator (order {n}), Narendra evaluation and threshold of the
 * elevator actuator, sampled every {doc["dt_s"]!r} s. Per row n, with y the
 * measured rod position and u the command (deg; u_n enters r from row n+1 on):
 *
 *   r_n     = sum_k b_y[k] y_(n-k) + sum_(k>=1) b_u[k] u_(n-k) - sum_(k>=1) a[k] r_(n-k)
 *   theta_n = alpha |r_n| + beta I_n,   I_(n+1) = gain |r_n| + decay I_n,   I_0 = 0
 *   alarm_n = theta_n >= J_th
 *
 * Usage: {prefix}_init(&s, y0, u0) once with row 0's values (the trimmed steady
 * state), then {prefix}_step(&s, y_n, u_n) for every row n = 0, 1, ... (row 0 too).
 * Plain C99, no library beyond the compiler. Compile without floating-point
 * contraction (-std=c99, or -ffp-contract=off) to match fddflight bit for bit.
 */
#ifndef {upper}_H
#define {upper}_H

#ifdef __cplusplus
extern "C" {{
#endif

#define {upper}_ORDER {n}

typedef struct {{
    double y[{upper}_ORDER]; /* y_(n-1), y_(n-2), ... */
    double u[{upper}_ORDER]; /* u_(n-1), u_(n-2), ... */
    double r[{upper}_ORDER]; /* r_(n-1), r_(n-2), ... */
    double integral;        /* I_n */
}} {prefix}_state;

typedef struct {{
    double r;     /* residual r_n [deg] */
    double theta; /* evaluation theta_n */
    int alarm;    /* 1 when theta_n >= J_th */
}} {prefix}_output;

/* J_th, the alarm threshold */
extern const double {prefix}_threshold;

/* Start in the steady state of constant y0, u0 (row 0's values). */
void {prefix}_init({prefix}_state *s, double y0, double u0);

/* One row: r_n, theta_n and the alarm from y_n and u_n. */
{prefix}_output {prefix}_step({prefix}_state *s, double y, double u);

#ifdef __cplusplus
}}
#endif

#endif /* {upper}_H */
"""
    source = f"""\
/* {prefix}.c -- see {prefix}.h. Generated by fddflight; constants are exact
 * hexadecimal literals (the decimal value in the comment). */
#include "{prefix}.h"

static const double B_Y[{n} + 1] = {_array(by)};
static const double B_U[{n} + 1] = {_array(bu)};
/* -a[k]: the recursion adds NA[k] r_(n-k); NA[0] is unused */
static const double NA[{n} + 1] = {_array(na)};
static const double SS_Y = {_lit(ss["ss_y"])};
static const double SS_U = {_lit(ss["ss_u"])};
static const double SS_DEN = {_lit(ss["ss_den"])};
static const double ALPHA = {_lit(ev["alpha"])};
static const double BETA = {_lit(ev["beta"])};
static const double DECAY = {_lit(ev["decay"])};
static const double GAIN = {_lit(ev["gain"])};
const double {prefix}_threshold = {_lit(thr["J_th"])};

void {prefix}_init({prefix}_state *s, double y0, double u0)
{{
    const double r_ss = (SS_Y * y0 + SS_U * u0) / SS_DEN;
    int k;
    for (k = 0; k < {upper}_ORDER; ++k) {{
        s->y[k] = y0;
        s->u[k] = u0;
        s->r[k] = r_ss;
    }}
    s->integral = 0.0;
}}

{prefix}_output {prefix}_step({prefix}_state *s, double y, double u)
{{
    /* the sums in the order of fddflight's stepper (bit-identical rounding) */
    double w = B_Y[0] * y;
    double acc, r, ar;
    {prefix}_output out;
    int k;
    for (k = 1; k <= {upper}_ORDER; ++k) {{
        w += B_Y[k] * s->y[k - 1];
        w += B_U[k] * s->u[k - 1];
    }}
    acc = NA[{upper}_ORDER] * s->r[{upper}_ORDER - 1];
    for (k = {upper}_ORDER - 1; k > 0; --k) {{
        acc += NA[k] * s->r[k - 1];
    }}
    r = w + acc;
    for (k = {upper}_ORDER - 1; k > 0; --k) {{
        s->y[k] = s->y[k - 1];
        s->u[k] = s->u[k - 1];
        s->r[k] = s->r[k - 1];
    }}
    s->y[0] = y;
    s->u[0] = u;
    s->r[0] = r;
    ar = r >= 0.0 ? r : -r;
    out.r = r;
    out.theta = ALPHA * ar + BETA * s->integral;
    out.alarm = out.theta >= {prefix}_threshold;
    s->integral = ar * GAIN + DECAY * s->integral;
    return out;
}}
"""
    return header, source


def export_files(doc: Mapping[str, Any], prefix: str = "fdd_detector") -> dict[str, str]:
    """The exported files of a detector: ``{file name: text}``.

    ``detector.json`` (the :func:`detector_document`), ``<prefix>.h`` and
    ``<prefix>.c`` (:func:`c_sources`). Writing them is the caller's (the CLI
    writes each atomically).
    """
    header, source = c_sources(doc, prefix)
    return {
        "detector.json": json.dumps(doc, indent=2, allow_nan=False) + "\n",
        f"{prefix}.h": header,
        f"{prefix}.c": source,
    }
