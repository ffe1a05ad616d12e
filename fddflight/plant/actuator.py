"""Hydraulic elevator servo-control of the paper (eq. 21-22), stepped at the sim step.

Model (positions are surface deflections in degrees, positive trailing edge down)::

    xdot = k (u - x)
    k    = k_ci k_p sqrt( (dP - (sgn(xdot) F_aero + k_d v_rod^2) / S) / dP_ref )
         = k0 sqrt( (dP - (sgn(xdot) F_aero + k_d v_rod^2) / S) / dP0 )

with ``k0 = k_ci k_p sqrt(dP0/dP_ref)`` (eq. 24, 15.7 1/s, 63 ms); the second form is
the same expression and makes ``k == k0`` exact at nominal pressure and no load.

Units and signs
    ``F_aero`` (``load_N``) is the rod force in newtons, POSITIVE WHEN IT OPPOSES
    POSITIVE ROD MOTION (trailing edge down); see :mod:`fddflight.plant.hinge`. Moving
    against the load (sgn(xdot) F_aero > 0) lowers the pressure left to drive the valve,
    moving with it raises it. The rod is linear in surface angle through the horn lever
    arm, so the rod speed in the damping term is ``v_rod = lever_arm_m * pi/180 *
    xdot_dps`` [m/s]; ``k_d`` is in N s^2/m^2 and ``S`` in m^2.

Integration over one step ``dt`` (zero-order hold on ``u``, see the sampling convention
in docs/architecture.md):

1. ``sgn(xdot)``: under eq. 21 with ``k >= 0`` the rate has the sign of ``u - x``, so the
   sign is taken from ``u_n - x_n`` (exact at the start of the step; using the previous
   step's rate instead would let a stalled rod chatter: at rest the load term vanishes,
   the rod moves one step, stalls, rests, ...). ``sgn(0) = 0``.
2. ``xdot^2`` in the damping term: the previous step's mean rate ``(x_n - x_{n-1})/dt``
   (explicit treatment of the implicit rate dependence; 0 after ``reset``).
3. ``k`` from eq. 22 with those values, held over the step; the argument of the square
   root clipped at 0: a load above the available pressure stalls the rod (``k = 0``,
   the rod stays where it is) instead of producing NaN.
4. the linear ODE with ``k`` and ``u`` held is integrated exactly:
   ``x_{n+1} = u + (x_n - u) exp(-k dt)``.
5. rate limit ``|x_{n+1} - x_n| <= r dt``, ``r = rate_max_dps * min(1, sqrt(ratio))``:
   the valve's maximum flow falls with the same square root of the available pressure
   as the gain (opposing load, pressure loss); an aiding load does not raise it above
   ``rate_max_dps``, so the stated limit is never exceeded.
6. position limits clamp ``x_{n+1}`` to ``[x_min_deg, x_max_deg]``.

With a constant gain (:class:`LinearActuator`: no load, nominal pressure, no damping)
step 4 is exactly the ZOH-sampled ``y_{n+1} = p y_n + (1 - p) u_n``, ``p = exp(-k0 dt)``
that the residual filter of eq. 26 assumes.

Faults (:mod:`fddflight.plant.faults`) are applied inside :meth:`HydraulicActuator.step`
to the command: the actuator counts its own steps, row ``n`` is at ``t_n = n * dt``
after :meth:`reset` (the trace's row time), and a fault acts from the first row with
``t_n >= onset_s`` (1e-9 s tolerance). Fault-free, that costs one float comparison.

The hot path is plain Python floats (no numpy; one float result per operation and the
returned 4-tuple per step).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from fddflight.plant.faults import NEVER_ROW, onset_row
from fddflight.scenario.aircraft import read_mapping

_DEG = math.pi / 180.0
_exp = math.exp
_sqrt = math.sqrt


class ActuatorDataError(ValueError):
    """Bad actuator/hinge data file; ``str()`` is ``FILE: key: message``."""


def load_data_section(
    path: str | Path,
    section: str,
    names: tuple[str, ...],
    known_sections: tuple[str, ...] = ("actuator", "hinge"),
) -> dict[str, Any]:
    """Read ``section`` of a data file, requiring exactly the keys ``names``.

    Values must be numbers (int or float, not bool). Unknown or missing keys, a missing
    section and an unknown top-level section raise :class:`ActuatorDataError` naming
    the file and the key.
    """
    p = Path(path)
    doc = read_mapping(p, ActuatorDataError, f"a mapping with sections {known_sections}")
    for key in doc:
        if key not in known_sections:
            raise ActuatorDataError(f"{p}: {key}: unknown section (known: {known_sections})")
    data = doc.get(section)
    if not isinstance(data, dict):
        raise ActuatorDataError(f"{p}: {section}: missing section or not a mapping")
    for key in data:
        if key not in names:
            raise ActuatorDataError(f"{p}: {section}.{key}: unknown key")
    out: dict[str, Any] = {}
    for name in names:
        if name not in data:
            raise ActuatorDataError(f"{p}: {section}.{name}: missing key")
        value = data[name]
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ActuatorDataError(f"{p}: {section}.{name}: expected a number, got {value!r}")
        out[name] = value
    return out


@dataclass(frozen=True, slots=True)
class ActuatorParams:
    """Servo-control data (paper eq. 21-24); see an aircraft's ``actuator.yaml``."""

    k0_1ps: float  #: linear gain at dP0, no load (eq. 24)
    dP0_Pa: float  #: nominal differential supply pressure
    dP_ref_Pa: float  #: servo-valve reference pressure (fully open valve)
    piston_area_m2: float  #: S
    lever_arm_m: float  #: horn arm, rod [m] = lever_arm_m * surface [rad]
    k_d_N_s2_per_m2: float  #: damping load of the adjacent actuator, k_d v_rod^2
    x_min_deg: float  #: surface travel stops
    x_max_deg: float
    rate_max_dps: float  #: maximum surface rate at dP0, no load

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not math.isfinite(v):
                raise ValueError(f"ActuatorParams.{f.name}: not finite: {v!r}")
        for name in (
            "k0_1ps",
            "dP0_Pa",
            "dP_ref_Pa",
            "piston_area_m2",
            "lever_arm_m",
            "rate_max_dps",
        ):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"ActuatorParams.{name}: must be > 0, got {getattr(self, name)}")
        if self.k_d_N_s2_per_m2 < 0.0:
            raise ValueError("ActuatorParams.k_d_N_s2_per_m2: must be >= 0")
        if not self.x_min_deg < 0.0 < self.x_max_deg:
            raise ValueError("ActuatorParams: need x_min_deg < 0 < x_max_deg")

    @property
    def k_ci_kp(self) -> float:
        """The product k_ci k_p [1/s] implied by k0 and the two pressures (eq. 24)."""
        return self.k0_1ps / math.sqrt(self.dP0_Pa / self.dP_ref_Pa)

    @property
    def time_constant_s(self) -> float:
        return 1.0 / self.k0_1ps

    @property
    def stall_force_N(self) -> float:
        """Rod force that uses the whole nominal pressure, S * dP0."""
        return self.piston_area_m2 * self.dP0_Pa

    @property
    def rod_mps_per_dps(self) -> float:
        """Rod speed [m/s] per surface rate [deg/s]."""
        return self.lever_arm_m * _DEG

    def gain_1ps(
        self,
        load_N: float = 0.0,
        rate_dps: float = 0.0,
        pressure_Pa: float | None = None,
        direction: float = 1.0,
    ) -> float:
        """Eq. 22 evaluated once (not the hot path): the gain for a rod moving in
        ``direction`` (sign) against ``load_N`` at ``rate_dps``, clipped at 0."""
        dp = self.dP0_Pa if pressure_Pa is None else pressure_Pa
        v = rate_dps * self.rod_mps_per_dps
        sgn = (direction > 0.0) - (direction < 0.0)
        ratio = (
            dp - (sgn * load_N + self.k_d_N_s2_per_m2 * v * v) / self.piston_area_m2
        ) / self.dP0_Pa
        return self.k0_1ps * math.sqrt(ratio) if ratio > 0.0 else 0.0


def load_actuator_params(path: str | Path) -> ActuatorParams:
    """Load the ``actuator`` section of ``path`` (an aircraft's ``actuator.yaml``).

    Unknown or missing keys raise :class:`ActuatorDataError` (a ``ValueError``) whose
    message names the file and the key.
    """
    names = tuple(f.name for f in fields(ActuatorParams))
    data = load_data_section(path, "actuator", names)
    try:
        return ActuatorParams(**{k: float(v) for k, v in data.items()})
    except ValueError as exc:
        raise ActuatorDataError(f"{Path(path)}: actuator: {exc}") from exc


class HydraulicActuator:
    """Eq. 21-22 servo-control, one step per simulation step.

    ``step(u_deg, load_N, dt) -> x_next_deg``; :attr:`advance` is the same step for the
    simulation loop, returning ``(x_next_deg, pos_limited, rate_limited, gain_1ps)``.
    After each step the read-only attributes hold: ``x`` (rod position, deg),
    ``rate_dps`` (mean rate over the step), ``gain_1ps`` (the k used), ``pos_limited`` /
    ``rate_limited`` (a limit clamped this step), ``u_applied`` (the command after the
    fault), ``n`` (steps since reset). ``pressure_Pa`` may be changed at any time (loss
    of hydraulic pressure); it acts from the next step.

    The step is a closure over the parameters and the state, rebuilt by :meth:`reset`
    and :meth:`set_fault`: it runs inside the simulation loop, where attribute lookups
    on ``self`` cost more than the arithmetic. Fetch ``advance`` after those calls; a
    reference taken before them steps the old state.

    Examples
    --------
    >>> from fddflight.scenario.aircraft import aircraft_dir
    >>> act = HydraulicActuator(load_actuator_params(aircraft_dir("fdd737") / "actuator.yaml"))
    >>> round(act.step(1.0, 0.0, 1 / 120), 6), act.gain_1ps   # no load: k = k0
    (0.122636, 15.7)
    """

    __slots__ = ("params", "fault", "advance", "_state", "_set_pressure", "folded")
    _linear = False  # LinearActuator: eq. 24's constant gain

    def __init__(
        self,
        params: ActuatorParams,
        *,
        pressure_Pa: float | None = None,
        fault: Any = None,
        x0_deg: float = 0.0,
    ) -> None:
        p = params
        self.params = p
        self.fault = fault
        pressure = p.dP0_Pa if pressure_Pa is None else float(pressure_Pa)
        self._build(0.0, 0.0, 0.0, False, False, 0.0, 0, -1.0, pressure)  # holds the pressure
        self.reset(x0_deg)  # resets the fault and builds the step from rest at x0

    # -- setup (not the hot path) ---------------------------------------------------
    def set_fault(self, fault: Any) -> None:
        """Attach a fault (from :func:`fddflight.plant.faults.make_fault`) or ``None``.

        Contract used here: ``fault.onset_s`` (float, ``inf`` for no fault) and
        ``fault.apply(t, u, x) -> u_effective``, called only for ``t_n >= onset_s - 1e-9``.
        The actuator's state is kept.
        """
        self.fault = fault
        if fault is not None and hasattr(fault, "reset"):
            fault.reset()
        self._build(*self._state())

    def reset(self, x0_deg: float) -> None:
        """Start at rest at ``x0_deg`` (row 0, ``t = 0``); resets the fault's state."""
        x0 = float(x0_deg)
        p = self.params
        if not (p.x_min_deg <= x0 <= p.x_max_deg):
            raise ValueError(
                f"actuator reset: x0 = {x0_deg!r} deg outside [{p.x_min_deg}, {p.x_max_deg}]"
            )
        if self.fault is not None and hasattr(self.fault, "reset"):
            self.fault.reset()
        *_, last_dt, pressure = self._state()
        gain = p.k0_1ps if self._linear else p.gain_1ps(0.0, 0.0, pressure)
        self._build(x0, 0.0, gain, False, False, x0, 0, last_dt, pressure)

    # -- state: read-only views of the closure's state --------------------------------
    x = property(lambda self: self._state()[0], doc="Rod position [deg].")
    rate_dps = property(lambda self: self._state()[1], doc="Mean rate of the last step [deg/s].")
    gain_1ps = property(lambda self: self._state()[2], doc="The gain k of the last step [1/s].")
    pos_limited = property(lambda self: self._state()[3], doc="A travel stop clamped the step.")
    rate_limited = property(lambda self: self._state()[4], doc="The rate limit clamped the step.")
    u_applied = property(lambda self: self._state()[5], doc="The command after the fault [deg].")
    n = property(lambda self: self._state()[6], doc="Steps since reset.")

    @property
    def t(self) -> float:
        """Time of the next row to be stepped, ``n * dt`` (0 before the first step)."""
        n, last_dt = self._state()[6:8]
        return n * last_dt if last_dt > 0.0 else 0.0

    @property
    def pressure_Pa(self) -> float:
        """Differential supply pressure [Pa]."""
        return self._state()[8]

    @pressure_Pa.setter
    def pressure_Pa(self, value: float) -> None:
        self._set_pressure(float(value))

    def restore(self, state: tuple) -> None:
        """Continue from ``state`` (the 9-tuple of ``_state()``): the compiled loop
        hands its final actuator state back, so the attributes read as after ``advance``."""
        self._build(*state)

    def step(self, u_deg: float, load_N: float, dt: float) -> float:
        """Advance ``x_n -> x_{n+1}`` with ``u_n`` held over ``dt``; returns ``x_{n+1}``."""
        return self.advance(u_deg, load_N, dt)[0]

    # -- hot path -------------------------------------------------------------------
    def _build(
        self,
        x: float,
        rate: float,
        k: float,
        pos_lim: bool,
        rate_lim: bool,
        u_applied: float,
        n: int,
        last_dt: float,
        pressure: float,
    ) -> None:
        """(Re)create :attr:`advance` and its state accessors, starting from this state.

        Eq. 22 is evaluated as ``ratio = dP/dP0 - c_damp rate^2 -/+ c_load F_aero`` with
        the constants folded; the constants that depend on ``dt`` (``-k0 dt``, the rate
        limit per step, the first faulty row) are recomputed when ``dt`` changes.
        """
        prm = self.params
        k0, dP0, rmax = prm.k0_1ps, prm.dP0_Pa, prm.rate_max_dps
        c_load = 1.0 / (prm.piston_area_m2 * dP0)  # ratio lost per newton of load
        c_damp = prm.k_d_N_s2_per_m2 * prm.rod_mps_per_dps**2 * c_load  # per (deg/s)^2
        xmin, xmax = prm.x_min_deg, prm.x_max_deg
        fault = self.fault
        onset = math.inf if fault is None else float(fault.onset_s)
        apply = None if fault is None else fault.apply
        p_rel = pressure / dP0
        step_dt = -1.0  # the dt the constants below were computed for
        nk0dt = rmax_dt = p = 0.0
        n_onset = NEVER_ROW

        def advance(u_deg: float, load_N: float, dt: float) -> tuple[float, bool, bool, float]:
            nonlocal x, rate, k, pos_lim, rate_lim, u_applied, n, step_dt, nk0dt, rmax_dt, n_onset
            if dt != step_dt:
                step_dt, nk0dt, rmax_dt, n_onset = dt, -k0 * dt, rmax * dt, onset_row(onset, dt)
            x0 = x
            if n >= n_onset:
                u_deg = apply(n * dt, u_deg, x0)
            n += 1
            u_applied = u_deg
            e = u_deg - x0
            ratio = p_rel - c_damp * rate * rate
            if e > 0.0:
                ratio -= c_load * load_N
            elif e < 0.0:
                ratio += c_load * load_N
            if ratio > 0.0:
                s = _sqrt(ratio)
                k = k0 * s
                x = u_deg - e * _exp(nk0dt * s)
                lim = rmax_dt * s if s < 1.0 else rmax_dt
                d = x - x0
                if d > lim:
                    x = x0 + lim
                    rate_lim = True
                elif d < -lim:
                    x = x0 - lim
                    rate_lim = True
                else:
                    rate_lim = False
            else:  # stalled: the load takes all the pressure, the rod stops
                k = 0.0
                x = x0
                rate_lim = False
            if x > xmax:
                x = xmax
                pos_lim = True
            elif x < xmin:
                x = xmin
                pos_lim = True
            else:
                pos_lim = False
            rate = (x - x0) / dt
            return x, pos_lim, rate_lim, k

        def advance_linear(
            u_deg: float, load_N: float, dt: float
        ) -> tuple[float, bool, bool, float]:
            nonlocal x, rate, pos_lim, rate_lim, u_applied, n, step_dt, rmax_dt, n_onset, p
            if dt != step_dt:
                step_dt, p, rmax_dt, n_onset = dt, _exp(-k0 * dt), rmax * dt, onset_row(onset, dt)
            x0 = x
            if n >= n_onset:
                u_deg = apply(n * dt, u_deg, x0)
            n += 1
            u_applied = u_deg
            x = u_deg + (x0 - u_deg) * p
            d = x - x0
            if d > rmax_dt:
                x = x0 + rmax_dt
                rate_lim = True
            elif d < -rmax_dt:
                x = x0 - rmax_dt
                rate_lim = True
            else:
                rate_lim = False
            if x > xmax:
                x = xmax
                pos_lim = True
            elif x < xmin:
                x = xmin
                pos_lim = True
            else:
                pos_lim = False
            rate = (x - x0) / dt
            return x, pos_lim, rate_lim, k0

        def state() -> tuple:
            return (
                x,
                rate,
                k,
                pos_lim,
                rate_lim,
                u_applied,
                n,
                step_dt if step_dt > 0.0 else last_dt,
                pressure,
            )

        def set_pressure(value: float) -> None:
            nonlocal pressure, p_rel
            pressure, p_rel = value, value / dP0

        def folded() -> dict[str, Any]:
            """The step's constants and the fault, for the compiled loop
            (:mod:`fddflight.plant._cloop`), which steps exactly as ``advance``."""
            return {
                "linear": self._linear,
                "k0": k0,
                "p_rel": p_rel,
                "c_load": c_load,
                "c_damp": c_damp,
                "xmin": xmin,
                "xmax": xmax,
                "rmax": rmax,
                "onset": onset,
                "apply": apply,
            }

        self.advance = advance_linear if self._linear else advance
        self.folded = folded
        self._state = state
        self._set_pressure = set_pressure


class LinearActuator(HydraulicActuator):
    """The linearised actuator of eq. 24: constant ``k = k0``, the load, the pressure and
    the damping ignored; same interface, faults and position/rate limits as
    :class:`HydraulicActuator`. Without a limit active each step is exactly
    ``x_{n+1} = u + (x_n - u) p``, ``p = exp(-k0 dt)`` (cached per ``dt``)."""

    __slots__ = ()
    _linear = True


def make_actuator(
    params: ActuatorParams | None = None,
    *,
    linear: bool = False,
    pressure_Pa: float | None = None,
    fault: Any = None,
    x0_deg: float = 0.0,
) -> HydraulicActuator:
    """:class:`LinearActuator` if ``linear`` else :class:`HydraulicActuator`."""
    cls = LinearActuator if linear else HydraulicActuator
    return cls(params, pressure_Pa=pressure_Pa, fault=fault, x0_deg=x0_deg)
