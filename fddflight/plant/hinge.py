"""Aerodynamic hinge load on the elevator actuator rod (JSBSim has no hinge-moment model).

Per elevator side::

    alpha_t = alpha (1 - deps/dalpha) + i_h - eps0 + q l_t / V
    Ch      = Ch0 + Ch_alpha alpha_t + Ch_delta delta
    H       = qbar S_e c_e Ch                                   [N m]

Sign convention. ``H`` is positive trailing edge down (the sign of a positive elevator
deflection ``delta``; with ``Ch_delta < 0`` the air pushes a deflected surface back).
The rod load handed to the actuator is::

    F_aero = -H n_sides / (n_actuators_active * lever_arm)      [N]

POSITIVE F_aero OPPOSES POSITIVE ROD MOTION (trailing edge down): at positive ``delta`` or
positive ``alpha_t`` the hinge moment is trailing edge up (``H < 0``), so ``F_aero > 0``,
and in eq. 22 the term ``sgn(xdot) F_aero`` then lowers the pressure available to move the
rod further down and raises it for moving back up.

Inputs are in the units JSBSim gives (``aero/qbar-psf``, ``aero/alpha-rad``,
``velocities/q-rad_sec``, ``velocities/vt-fps``) except the elevator, which is the
actuator's rod position in degrees (the project's elevator unit). The pitch-rate term is
dropped below 1 ft/s of airspeed (no division by zero). Mach effects on the
coefficients are neglected. Data and sources: each aircraft's ``actuator.yaml``
(``hinge`` section, and ``actuator.lever_arm_m``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from pathlib import Path

from fddflight.plant.actuator import (
    ActuatorDataError,
    load_actuator_params,
    load_data_section,
)

PSF_TO_PA = 47.88025898033584  # 1 lbf/ft^2 in Pa (0.45359237 kg * 9.80665 / 0.3048^2)
FT_TO_M = 0.3048
_DEG = math.pi / 180.0


@dataclass(frozen=True, slots=True)
class HingeParams:
    """Elevator hinge-moment data (``hinge`` section of ``actuator.yaml``)."""

    elevator_area_ft2: float  #: S_e, per side
    elevator_chord_ft: float  #: c_e, mean chord aft of the hinge line
    tail_arm_ft: float  #: l_t
    deps_dalpha: float
    i_h_rad: float
    eps0_rad: float
    Ch0: float
    Ch_alpha_per_rad: float
    Ch_delta_per_rad: float
    n_sides: int
    n_actuators_active: int

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not math.isfinite(v):
                raise ValueError(f"HingeParams.{f.name}: not finite: {v!r}")
        for name in ("elevator_area_ft2", "elevator_chord_ft", "tail_arm_ft"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"HingeParams.{name}: must be > 0")
        for name in ("n_sides", "n_actuators_active"):
            v = getattr(self, name)
            if v != int(v) or v < 1:
                raise ValueError(f"HingeParams.{name}: must be a positive integer, got {v!r}")


@dataclass(frozen=True, slots=True)
class HingeModel:
    """Hinge moment and rod load with the per-step constants folded in.

    ``rod_load_N`` is ``qbar * (c0 + c_alpha alpha + c_qv q/V + c_delta delta_deg)``: one
    division, four multiplications, one comparison.
    """

    params: HingeParams
    lever_arm_m: float
    c0: float
    c_alpha: float
    c_qv: float
    c_delta_deg: float
    moment_per_psf: float  #: S_e c_e [m^3] * PSF_TO_PA: H [N m] = this * qbar_psf * Ch

    @classmethod
    def from_params(cls, params: HingeParams, lever_arm_m: float) -> HingeModel:
        if not (lever_arm_m > 0.0 and math.isfinite(lever_arm_m)):
            raise ValueError(f"HingeModel: lever_arm_m must be > 0, got {lever_arm_m!r}")
        p = params
        m = p.elevator_area_ft2 * FT_TO_M**2 * p.elevator_chord_ft * FT_TO_M * PSF_TO_PA
        # F_aero = -H n_sides / (n_active lever_arm)
        g = -m * p.n_sides / (p.n_actuators_active * lever_arm_m)
        return cls(
            params=p,
            lever_arm_m=float(lever_arm_m),
            c0=g * (p.Ch0 + p.Ch_alpha_per_rad * (p.i_h_rad - p.eps0_rad)),
            c_alpha=g * p.Ch_alpha_per_rad * (1.0 - p.deps_dalpha),
            c_qv=g * p.Ch_alpha_per_rad * p.tail_arm_ft,
            c_delta_deg=g * p.Ch_delta_per_rad * _DEG,
            moment_per_psf=m,
        )

    # -- hot path ---------------------------------------------------------------------
    def rod_load_N(
        self, qbar_psf: float, alpha_rad: float, q_rps: float, vt_fps: float, elevator_deg: float
    ) -> float:
        """Rod load F_aero [N] on each active actuator; positive opposes positive motion."""
        if vt_fps > 1.0:
            return qbar_psf * (
                self.c0
                + self.c_alpha * alpha_rad
                + self.c_qv * q_rps / vt_fps
                + self.c_delta_deg * elevator_deg
            )
        return qbar_psf * (self.c0 + self.c_alpha * alpha_rad + self.c_delta_deg * elevator_deg)

    def rod_load_function(self) -> Callable[[float, float, float, float, float], float]:
        """:meth:`rod_load_N` as a closure over the folded constants, for the
        simulation loop (it saves the attribute loads of every step); same values."""
        c0, c_alpha, c_qv, c_delta = self.c0, self.c_alpha, self.c_qv, self.c_delta_deg

        def rod_load_N(
            qbar_psf: float, alpha_rad: float, q_rps: float, vt_fps: float, elevator_deg: float
        ) -> float:
            if vt_fps > 1.0:
                return qbar_psf * (
                    c0 + c_alpha * alpha_rad + c_qv * q_rps / vt_fps + c_delta * elevator_deg
                )
            return qbar_psf * (c0 + c_alpha * alpha_rad + c_delta * elevator_deg)

        return rod_load_N

    # -- diagnostics (not the hot path) ----------------------------------------------------
    def tail_alpha_rad(self, alpha_rad: float, q_rps: float, vt_fps: float) -> float:
        p = self.params
        qv = q_rps * p.tail_arm_ft / vt_fps if vt_fps > 1.0 else 0.0
        return alpha_rad * (1.0 - p.deps_dalpha) + p.i_h_rad - p.eps0_rad + qv

    def hinge_coefficient(
        self, alpha_rad: float, q_rps: float, vt_fps: float, elevator_deg: float
    ) -> float:
        p = self.params
        return (
            p.Ch0
            + p.Ch_alpha_per_rad * self.tail_alpha_rad(alpha_rad, q_rps, vt_fps)
            + p.Ch_delta_per_rad * elevator_deg * _DEG
        )

    def hinge_moment_Nm(
        self, qbar_psf: float, alpha_rad: float, q_rps: float, vt_fps: float, elevator_deg: float
    ) -> float:
        """Hinge moment per side [N m], positive trailing edge down."""
        return (
            self.moment_per_psf
            * qbar_psf
            * self.hinge_coefficient(alpha_rad, q_rps, vt_fps, elevator_deg)
        )


def load_hinge_params(path: str | Path) -> HingeParams:
    """The ``hinge`` section of ``path`` (an aircraft's ``actuator.yaml``)."""
    names = tuple(f.name for f in fields(HingeParams))
    data = load_data_section(path, "hinge", names)
    try:
        values = {k: (int(v) if k.startswith("n_") else float(v)) for k, v in data.items()}
        for k in ("n_sides", "n_actuators_active"):
            if values[k] != data[k]:
                raise ValueError(f"HingeParams.{k}: must be a positive integer, got {data[k]!r}")
        return HingeParams(**values)
    except ValueError as exc:
        raise ActuatorDataError(f"{Path(path)}: hinge: {exc}") from exc


def load_hinge_model(path: str | Path) -> HingeModel:
    """Hinge data plus the actuator's lever arm from the same file, ready to step."""
    return HingeModel.from_params(load_hinge_params(path), load_actuator_params(path).lever_arm_m)
