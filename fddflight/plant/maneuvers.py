"""Maneuvers (the set U) as reference profiles for the control law.

Each maneuver of the scenario (:mod:`fddflight.scenario`) becomes sampled reference
signals, computed once before the loop so that the loop only indexes lists:
bank command, altitude and vertical-speed references, speed reference, and the
piloted inputs superimposed on the autopilot's surface commands. A heading change
is the one closed-loop reference: it sets a target heading from ``start`` on and
the loop turns the heading error into a bank command.

Examples
--------
>>> from types import SimpleNamespace
>>> turn = SimpleNamespace(kind="turn", bank_deg=30.0, direction="left", start_s=1.0,
...                        duration_s=None, roll_rate_dps=5.0)
>>> prof = reference_profiles(turn, n_steps=1200, dt=0.01, altitude_ft=17750.0,
...                           cas_kt=275.0, heading_rad=0.0, aileron_deg_per_norm=20.0)
>>> round(math.degrees(prof.bank_rad[-1]), 9)
-30.0
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: vertical acceleration of an altitude change's reference profile: 0.1 g
VERTICAL_ACCEL_FPS2 = 0.1 * 32.174


@dataclass(frozen=True)
class Profiles:
    """Reference signals, one float64 value per simulation step (arrays: the compiled
    loop reads their buffers; the Python reference turns them into lists itself)."""

    bank_rad: np.ndarray
    altitude_ft: np.ndarray
    hdot_fps: np.ndarray
    cas_kt: np.ndarray
    elevator_pilot_deg: np.ndarray
    aileron_pilot_norm: np.ndarray
    heading_rad: float | None  # target heading of a heading change, else None
    heading_start: int  # first step of the heading mode
    max_bank_rad: float


def _ramp_to(t: np.ndarray, start: float, target: float, rate: float) -> np.ndarray:
    """0 before ``start``, then a ramp at ``rate`` (per s) up to ``target`` (signed)."""
    mag = np.clip((t - start) * rate, 0.0, abs(target))
    return np.sign(target) * mag


def _causal_mean(x: np.ndarray, width: int) -> np.ndarray:
    """The mean of ``x[n - width + 1 .. n]`` at every ``n`` (zeros before ``x[0]``).

    From a running sum (``np.cumsum`` adds in sequence: the same bits on every CPU), not
    ``np.convolve``, whose dot products go to the BLAS: OpenBLAS sums in an order of the
    kernel it picks for the CPU, so the altitude reference, and every climb or descent
    flown after it, differed in its last bits from one machine to another
    (``tests/test_plant_reproducible.py``).
    """
    total = np.concatenate([np.zeros(1), np.cumsum(x)])
    ends = np.arange(1, x.size + 1)
    return (total[ends] - total[np.maximum(ends - width, 0)]) / width


def _doublet(
    t: np.ndarray, start: float, half_period: float, amplitude: float, rise: float = 0.0
) -> np.ndarray:
    """+amplitude for ``half_period``, then -amplitude, each edge a ramp of ``rise`` s."""
    if rise <= 0.0:
        out = np.zeros_like(t)
        out[(t >= start) & (t < start + half_period)] = amplitude
        out[(t >= start + half_period) & (t < start + 2 * half_period)] = -amplitude
        return out
    rise = min(rise, half_period)
    knots = [
        start,
        start + rise,
        start + half_period,
        start + half_period + rise,
        start + 2 * half_period,
        start + 2 * half_period + rise,
    ]
    values = [0.0, amplitude, amplitude, -amplitude, -amplitude, 0.0]
    return np.interp(t, knots, values, left=0.0, right=0.0)


def reference_profiles(
    maneuver,
    n_steps: int,
    dt: float,
    altitude_ft: float,
    cas_kt: float,
    heading_rad: float,
    aileron_deg_per_norm: float,
) -> Profiles:
    """Sample a maneuver into :class:`Profiles` for ``n_steps`` steps of ``dt``.

    Parameters
    ----------
    maneuver
        A maneuver model of :mod:`fddflight.scenario` (``kind`` selects the shape).
    altitude_ft, cas_kt, heading_rad
        The trimmed reference the maneuver departs from.
    aileron_deg_per_norm
        The aircraft's aileron travel per unit command (a roll doublet is in degrees).
    """
    t = np.arange(n_steps) * dt
    # an array each: one shared zeros array would change with any edit of one of them
    bank, hdot, elev_pilot, ail_pilot = (np.zeros(n_steps) for _ in range(4))
    alt, cas = np.full(n_steps, altitude_ft), np.full(n_steps, cas_kt)
    heading, heading_start, max_bank = None, n_steps, math.radians(30.0)
    kind = maneuver.kind
    start = maneuver.start_s if kind != "level" else 0.0
    if kind == "level":
        pass
    elif kind == "turn":
        sign = 1.0 if maneuver.direction == "right" else -1.0
        target = sign * math.radians(maneuver.bank_deg)
        rate = math.radians(maneuver.roll_rate_dps)
        bank = _ramp_to(t, start, target, rate)
        if maneuver.duration_s is not None:
            bank = bank - _ramp_to(t, start + maneuver.duration_s, target, rate)
    elif kind == "pitch_doublet":
        elev_pilot = _doublet(
            t, start, maneuver.half_period_s, maneuver.amplitude_deg, maneuver.rise_s
        )
    elif kind == "roll_doublet":
        ail_pilot = _doublet(
            t,
            start,
            maneuver.half_period_s,
            maneuver.amplitude_deg / aileron_deg_per_norm,
            maneuver.rise_s,
        )
    elif kind == "altitude_change":
        vs = maneuver.vertical_speed_fpm / 60.0
        ramp = _ramp_to(t, start, maneuver.delta_ft, vs)
        # A causal moving average over vs / a_max turns the ramp's corners into
        # constant-acceleration blends (|h''| <= VERTICAL_ACCEL_FPS2), as an autopilot's
        # vertical-speed capture does.
        width = max(1, int(round(vs / VERTICAL_ACCEL_FPS2 / dt)))
        alt = altitude_ft + _causal_mean(ramp, width)
        hdot = np.gradient(alt, dt) if n_steps > 1 else np.zeros(n_steps)
    elif kind == "heading_change":
        heading = heading_rad + math.radians(maneuver.delta_deg)
        heading_start = min(int(math.ceil(start / dt - 1e-9)), n_steps)
        max_bank = math.radians(maneuver.max_bank_deg)
    elif kind == "speed_change":
        cas = cas_kt + _ramp_to(t, start, maneuver.delta_kt, 1.0)
    else:
        raise ValueError(f"unknown maneuver kind {kind!r}")
    return Profiles(
        bank,
        alt,
        hdot,
        cas,
        elev_pilot,
        ail_pilot,
        heading,
        heading_start,
        max_bank,
    )
