"""Envelope point to trimmed straight and level flight.

An envelope point (altitude, calibrated airspeed, mass, CG) is turned into payload
point-mass weights, initial conditions and a JSBSim full trim. Mass and CG are set
with the two payload point masses of the patched aircraft
(:mod:`fddflight.plant.aircraft`); fuel is fixed by the patch.

Examples
--------
>>> from fddflight.plant.aircraft import create_fdm
>>> from fddflight.plant.trim import trim
>>> from types import SimpleNamespace
>>> fdm = create_fdm("fdd737")                                  # doctest: +SKIP
>>> point = SimpleNamespace(altitude_ft=17750, cas_kt=275, mass_t=62, cg_mac=25)
>>> result = trim(fdm, point)                                   # doctest: +SKIP
>>> abs(result.cg_mac - 25) < 1e-6                              # doctest: +SKIP
True
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Protocol

import jsbsim

from fddflight.plant.aircraft import KG_PER_T, LBS_PER_KG, AircraftPatch, load_patch


class PointLike(Protocol):
    altitude_ft: float
    cas_kt: float
    mass_t: float
    cg_mac: float


class TrimError(RuntimeError):
    """The aircraft cannot be trimmed (or loaded) at an envelope point."""


@dataclass(frozen=True)
class TrimResult:
    """The trimmed straight and level state at an envelope point (SI-free JSBSim units)."""

    altitude_ft: float
    cas_kt: float
    mach: float
    weight_lbs: float
    cg_mac: float
    elevator_rad: float
    pitch_trim_norm: float
    throttle_norm: float
    pitch_rad: float
    alpha_rad: float
    qbar_psf: float
    payload_forward_lbs: float
    payload_aft_lbs: float
    gear_pos_norm: float
    flap_pos_norm: float
    speedbrake_pos_norm: float


def describe(point: PointLike) -> str:
    return (
        f"altitude_ft={point.altitude_ft:g}, cas_kt={point.cas_kt:g}, "
        f"mass_t={point.mass_t:g}, cg_mac={point.cg_mac:g}"
    )


def payload_weights(
    point: PointLike, base_weight_lbs: float, base_cg_in: float, patch: AircraftPatch
) -> tuple[float, float]:
    """Forward and aft payload weights (lbs) giving the point's mass and CG.

    Solves ``W_f + W_a = P`` and ``W_f x_f + W_a x_a = (W0 + P) x_cg - W0 x0``.

    Raises
    ------
    TrimError
        When the mass is below the base (empty + fuel) weight or the CG cannot be
        reached with non-negative payloads.
    """
    total = point.mass_t * KG_PER_T * LBS_PER_KG
    payload = total - base_weight_lbs
    if payload < 0:
        raise TrimError(
            f"mass {point.mass_t:g} t is below the aircraft's empty weight plus "
            f"fuel ({base_weight_lbs / LBS_PER_KG / KG_PER_T:.2f} t)"
        )
    x_f, x_a = patch.forward.x_in, patch.aft.x_in
    moment = total * patch.cg_station_in(point.cg_mac) - base_weight_lbs * base_cg_in
    aft = (moment - payload * x_f) / (x_a - x_f)
    fwd = payload - aft
    if fwd < -1e-6 or aft < -1e-6:
        raise TrimError(f"CG {point.cg_mac:g} % MAC is out of reach at {point.mass_t:g} t")
    return max(fwd, 0.0), max(aft, 0.0)


def set_configuration(fdm: jsbsim.FGFDMExec, patch: AircraftPatch) -> None:
    """Hold the patch's cruise configuration: gear, flaps and speedbrake command and
    position at their values (JSBSim's initial condition leaves the gear down)."""
    for c in patch.configuration:
        fdm[c.command] = c.value
        fdm[c.position] = c.value


def _base_mass_properties(fdm: jsbsim.FGFDMExec) -> tuple[float, float]:
    for i in (0, 1):
        fdm[f"inertia/pointmass-weight-lbs[{i}]"] = 0.0
    fdm.run_ic()
    return fdm["inertia/weight-lbs"], fdm["inertia/cg-x-in"]


def trim(
    fdm: jsbsim.FGFDMExec,
    point: PointLike,
    heading_deg: float = 0.0,
    patch: AircraftPatch | None = None,
) -> TrimResult:
    """Trim ``fdm`` in straight and level flight at ``point``.

    The elevator is left on the stock FCS path (``fcs/elevator-external = 0``);
    the caller hands over to the external path after the trim.

    Raises
    ------
    TrimError
        Naming the point, when the mass/CG is unreachable, the input is not finite,
        or JSBSim's trim fails.
    """
    patch = patch or load_patch(fdm.get_model_name())
    values = (point.altitude_ft, point.cas_kt, point.mass_t, point.cg_mac)
    if not all(math.isfinite(v) for v in values):
        raise TrimError(f"trim failed at {describe(point)}: non-finite input")
    fdm[patch.select] = 0.0
    # Geodetic position first: setting it after the speed re-derives the airspeed.
    fdm["ic/lat-geod-deg"] = 47.0
    fdm["ic/long-gc-deg"] = -122.0
    fdm["ic/terrain-elevation-ft"] = 0.0
    fdm["ic/h-sl-ft"] = point.altitude_ft
    fdm["ic/vc-kts"] = point.cas_kt
    fdm["ic/gamma-deg"] = 0.0
    fdm["ic/phi-deg"] = 0.0
    fdm["ic/beta-deg"] = 0.0
    fdm["ic/psi-true-deg"] = heading_deg
    set_configuration(fdm, patch)
    try:
        base_w, base_x = _base_mass_properties(fdm)
        fwd, aft = payload_weights(point, base_w, base_x, patch)
        fdm["inertia/pointmass-weight-lbs[0]"] = fwd
        fdm["inertia/pointmass-weight-lbs[1]"] = aft
        fdm.run_ic()
        fdm["propulsion/set-running"] = -1
        fdm["simulation/do_simple_trim"] = 1
    except TrimError as exc:
        raise TrimError(f"trim failed at {describe(point)}: {exc}") from None
    except jsbsim.TrimFailureError as exc:
        raise TrimError(f"trim failed at {describe(point)}: JSBSim: {exc}") from None
    result = TrimResult(
        altitude_ft=fdm["position/h-sl-ft"],
        cas_kt=fdm["velocities/vc-kts"],
        mach=fdm["velocities/mach"],
        weight_lbs=fdm["inertia/weight-lbs"],
        cg_mac=patch.cg_mac(fdm["inertia/cg-x-in"]),
        elevator_rad=fdm["fcs/elevator-pos-rad"],
        pitch_trim_norm=fdm["fcs/pitch-trim-cmd-norm"],
        throttle_norm=fdm["fcs/throttle-cmd-norm[0]"],
        pitch_rad=fdm["attitude/theta-rad"],
        alpha_rad=fdm["aero/alpha-rad"],
        qbar_psf=fdm["aero/qbar-psf"],
        payload_forward_lbs=fwd,
        payload_aft_lbs=aft,
        **{c.column: fdm[c.position] for c in patch.configuration},
    )
    if not all(
        math.isfinite(v) for v in (result.elevator_rad, result.pitch_rad, result.throttle_norm)
    ):
        raise TrimError(f"trim failed at {describe(point)}: non-finite trimmed state")
    for c in patch.configuration:
        if fdm[c.position] != c.value:
            raise TrimError(
                f"trim failed at {describe(point)}: {c.column} is {fdm[c.position]:g}, "
                f"not {c.value:g} ({c.name} not held)"
            )
    lo, hi = patch.elevator_limits_deg
    if not lo + 1e-9 < math.degrees(result.elevator_rad) < hi - 1e-9:
        raise TrimError(f"trim failed at {describe(point)}: elevator at its stop")
    return result


@contextmanager
def _quiet_stdout() -> Iterator[None]:
    """Send the process's file descriptor 1 to /dev/null (C++ output included)."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


@dataclass(frozen=True)
class TurnTrim:
    """JSBSim's own steady-turn trim (``simulation/do_simple_trim = 5``) at a point."""

    bank_deg: float
    heading_deg: float
    load_factor: float  #: magnitude of the specific force over g, as the trace's column
    elevator_deg: float
    alpha_deg: float
    beta_deg: float
    throttle_norm: float


def turn_trim(
    fdm: jsbsim.FGFDMExec,
    point: PointLike,
    bank_deg: float,
    heading_deg: float = 0.0,
    patch: AircraftPatch | None = None,
) -> TurnTrim:
    """Trim ``fdm`` in a steady level turn at ``bank_deg`` (+ right) with JSBSim's trim.

    An independent peer of the closed loop's steady turn: JSBSim's turn trim sets the
    body rates of a coordinated turn (``psi_dot = g tan(phi) / u``) from ``ic/phi-deg``
    and trims alpha, throttle, pitch trim, sideslip, aileron and rudder. Mass, CG and
    the configuration are set as by :func:`trim` (which runs first, level). The heading
    matters at the 0.1 % level: JSBSim's Earth rotates (Coriolis, Eotvos).

    Raises
    ------
    TrimError
        When either trim fails.
    """
    patch = patch or load_patch(fdm.get_model_name())
    trim(fdm, point, heading_deg=heading_deg, patch=patch)
    fdm["ic/phi-deg"] = bank_deg
    try:
        fdm.run_ic()
        with _quiet_stdout():  # JSBSim's turn trim prints its target (cout, no debug level)
            fdm["simulation/do_simple_trim"] = 5
    except jsbsim.TrimFailureError as exc:
        raise TrimError(
            f"turn trim failed at {describe(point)}, bank {bank_deg:g} deg: {exc}"
        ) from None
    n = math.sqrt(
        fdm["accelerations/Nx"] ** 2 + fdm["accelerations/Ny"] ** 2 + fdm["accelerations/Nz"] ** 2
    )
    return TurnTrim(
        bank_deg=fdm["attitude/phi-deg"],
        heading_deg=heading_deg,
        load_factor=n,
        elevator_deg=math.degrees(fdm["fcs/elevator-pos-rad"]),
        alpha_deg=math.degrees(fdm["aero/alpha-rad"]),
        beta_deg=math.degrees(fdm["aero/beta-rad"]),
        throttle_norm=fdm["fcs/throttle-cmd-norm[0]"],
    )
