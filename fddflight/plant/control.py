"""The flight-control law that flies the patched aircraft in the loop.

A classical transport autopilot, written for speed (it runs every simulation step
inside the Python loop, so it works on plain floats and keeps its state in slots):

- pitch: altitude -> vertical-speed command (limited) -> flight-path error ->
  pitch-attitude command (PI, with a bank feed-forward for the extra lift a turn
  needs, rate-limited as autopilots limit pitch rate for comfort) -> elevator
  command with pitch-rate damping, turn-compensated: it damps ``q - q_turn``, the
  departure from a coordinated level turn's steady pitch rate
  ``q_turn = psi_dot sin(phi) cos(theta)``, ``psi_dot = g tan(phi) / V``;
- roll: bank-angle command -> aileron (PI on bank, bank-rate-error damping); a heading
  mode turns a heading error into a rate-limited bank command;
- yaw: sideslip to zero on the rudder (PI); the stock FCS yaw damper stays in;
- speed: an autothrottle holding calibrated airspeed (PI).

The gains are aircraft data (``aircraft/<name>/control.yaml``). The elevator and
rate gains are scheduled on dynamic pressure (elevator effectiveness grows with
qbar); the other loops need no schedule over the paper's envelope (see
``tests/test_plant_closed_loop.py``).

Examples
--------
>>> from fddflight.scenario.aircraft import aircraft_dir
>>> gains = load_gains(aircraft_dir("fdd737") / "control.yaml")
>>> law = ControlLaw(gains, pitch_trim_rad=0.05, elevator_trim_deg=-1.5,
...                  throttle_trim=0.8, qbar_ref_psf=250.0, alpha_trim_rad=0.05,
...                  elevator_limits_deg=(-17.0, 17.0), dt=1 / 120)
>>> rudder, throttle = law.outer(h_err_ft=0.0, hdot_fps=0.0, hdot_ref_fps=0.0,
...                              vt_fps=600.0, beta_rad=0.0, cas_err_kt=0.0)
>>> u_deg, aileron = law.inner(pitch_rad=0.05, q_rps=0.0, bank_err_rad=0.0,
...                            bank_rate_rps=0.0, bank_rad=0.0, qbar_psf=250.0,
...                            vt_fps=600.0)
>>> round(u_deg, 12), aileron, abs(rudder), round(throttle, 12), law.outer_every
(-1.5, 0.0, 0.0, 0.8, 4)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path

from fddflight.scenario.aircraft import read_mapping

RAD2DEG = 180.0 / math.pi
#: standard gravity [ft/s^2] (the turn compensation's g)
G_FPS2 = 32.174


@dataclass(frozen=True)
class ControlGains:
    """Gains of :class:`ControlLaw` (units in each name), per aircraft in its
    ``control.yaml`` (:func:`load_gains`).

    Elevator gains are in degrees of elevator per unit of error at ``qbar_ref``.
    """

    altitude_to_vs_1ps: float
    max_vs_fps: float
    gamma_to_pitch: float
    gamma_to_pitch_int_1ps: float
    max_pitch_offset_rad: float
    max_pitch_cmd_rate_rps: float
    pitch_to_elevator_deg_per_rad: float
    q_to_elevator_deg_per_rps: float
    bank_to_aileron_per_rad: float
    bank_to_aileron_int_per_rad_s: float
    p_to_aileron_per_rps: float
    beta_to_rudder_per_rad: float
    beta_to_rudder_int_per_rad_s: float
    cas_to_throttle_per_kt: float
    cas_to_throttle_int_per_kt_s: float
    heading_to_bank: float
    outer_rate_hz: float
    max_roll_rate_rps: float


class ControlDataError(ValueError):
    """A malformed ``control.yaml``; ``str()`` is ``FILE: key: message``."""


def load_gains(path: str | Path) -> ControlGains:
    """The gains in ``path`` (an aircraft's ``control.yaml``): every key required,
    unknown keys refused, values finite numbers."""

    p = Path(path)
    data = read_mapping(p, ControlDataError, "a mapping of gain: value")
    names = [f.name for f in fields(ControlGains)]
    for key in data:
        if key not in names:
            raise ControlDataError(f"{p}: {key}: unknown key")
    values = {}
    for name in names:
        if name not in data:
            raise ControlDataError(f"{p}: {name}: missing key")
        v = data[name]
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ControlDataError(f"{p}: {name}: expected a finite number, got {v!r}")
        values[name] = float(v)
    if values["outer_rate_hz"] <= 0:
        raise ControlDataError(f"{p}: outer_rate_hz: must be > 0")
    return ControlGains(**values)


class ControlLaw:
    """Discrete control law stepped at ``dt``; see the module docstring.

    Parameters
    ----------
    gains : ControlGains
    pitch_trim_rad, elevator_trim_deg, throttle_trim : float
        The trimmed pitch attitude, elevator position and throttle.
    qbar_ref_psf : float
        Dynamic pressure at trim: the elevator gains scale with ``qbar_ref/qbar``.
    alpha_trim_rad : float
        Trimmed angle of attack; the turn feed-forward adds
        ``alpha_trim * (1/cos(bank) - 1)`` to the pitch command.
    elevator_limits_deg : tuple of float
        The surface travel (the aircraft's actuator stops) the command is clipped to.
    dt : float
        The step, for the integrators.
    """

    __slots__ = ("gains", "outer", "inner", "outer_every", "folded")

    def __init__(
        self,
        gains: ControlGains,
        pitch_trim_rad: float,
        elevator_trim_deg: float,
        throttle_trim: float,
        qbar_ref_psf: float,
        alpha_trim_rad: float,
        elevator_limits_deg: tuple[float, float],
        dt: float,
    ) -> None:
        self.gains = g = gains
        # The loops are closures over plain float constants and nonlocal integrator
        # states: they run inside the simulation loop, where attribute lookups would
        # dominate. The inner loops (attitude, rates) run every step; the outer loops
        # (altitude/vertical speed, sideslip, speed) at ``outer_rate_hz``, as flight
        # control computers run their autopilot modes slower than the inner loops.
        self.outer_every = every = max(1, int(round(1.0 / (g.outer_rate_hz * dt))))
        dt_outer = every * dt
        k_vs, vs_max = g.altitude_to_vs_1ps, g.max_vs_fps
        k_gamma, ki_gamma_dt = g.gamma_to_pitch, g.gamma_to_pitch_int_1ps * dt_outer
        pitch_lim = g.max_pitch_offset_rad
        k_pitch = g.pitch_to_elevator_deg_per_rad * qbar_ref_psf
        k_q = g.q_to_elevator_deg_per_rps * qbar_ref_psf
        elim_lo, elim_hi = elevator_limits_deg
        k_bank, ki_bank_dt = g.bank_to_aileron_per_rad, g.bank_to_aileron_int_per_rad_s * dt
        k_bank_rate = g.p_to_aileron_per_rps
        k_beta = g.beta_to_rudder_per_rad
        ki_beta_dt = g.beta_to_rudder_int_per_rad_s * dt_outer
        k_cas, ki_cas_dt = g.cas_to_throttle_per_kt, g.cas_to_throttle_int_per_kt_s * dt_outer
        pitch_trim, elev_trim, thr_trim = pitch_trim_rad, elevator_trim_deg, throttle_trim
        pitch_step = g.max_pitch_cmd_rate_rps * dt_outer
        pitch_cmd = 0.0  # the rate-limited flight-path offset from the trim attitude
        alpha_trim = alpha_trim_rad
        cos, sin = math.cos, math.sin
        g0 = G_FPS2
        i_gamma = i_bank = i_beta = i_cas = 0.0
        # The same constants for the compiled loop (fddflight.plant._cloop), which must
        # compute every step exactly as the closures below do.
        self.folded = {
            "k_vs": k_vs,
            "vs_max": vs_max,
            "k_gamma": k_gamma,
            "ki_gamma_dt": ki_gamma_dt,
            "pitch_lim": pitch_lim,
            "k_pitch": k_pitch,
            "k_q": k_q,
            "elim_lo": elim_lo,
            "elim_hi": elim_hi,
            "k_bank": k_bank,
            "ki_bank_dt": ki_bank_dt,
            "k_bank_rate": k_bank_rate,
            "k_beta": k_beta,
            "ki_beta_dt": ki_beta_dt,
            "k_cas": k_cas,
            "ki_cas_dt": ki_cas_dt,
            "pitch_trim": pitch_trim,
            "elev_trim": elev_trim,
            "thr_trim": thr_trim,
            "pitch_step": pitch_step,
            "alpha_trim": alpha_trim,
            "g0": g0,
        }

        def outer(
            h_err_ft: float,
            hdot_fps: float,
            hdot_ref_fps: float,
            vt_fps: float,
            beta_rad: float,
            cas_err_kt: float,
        ) -> tuple[float, float]:
            """Outer loops, every ``outer_every`` steps: (rudder norm, throttle norm).

            Updates the held pitch-attitude command. ``h_err_ft`` is reference minus
            altitude, ``cas_err_kt`` speed command minus CAS.
            """
            nonlocal i_gamma, i_beta, i_cas, pitch_cmd
            # Pitch: altitude -> vertical speed -> flight path -> attitude command.
            vs_cmd = k_vs * h_err_ft + hdot_ref_fps
            if vs_cmd > vs_max:
                vs_cmd = vs_max
            elif vs_cmd < -vs_max:
                vs_cmd = -vs_max
            gamma_err = (vs_cmd - hdot_fps) / vt_fps
            i_new = i_gamma + ki_gamma_dt * gamma_err
            offset = k_gamma * gamma_err + i_new
            if offset > pitch_lim:  # anti-windup: freeze the integrator at the limit
                offset = pitch_lim
            elif offset < -pitch_lim:
                offset = -pitch_lim
            else:
                i_gamma = i_new
            # The flight-path part of the pitch command is rate-limited (about 0.1 g);
            # the turn feed-forward (inner loop) follows the bank, limited by the roll.
            if offset > pitch_cmd + pitch_step:
                pitch_cmd += pitch_step
            elif offset < pitch_cmd - pitch_step:
                pitch_cmd -= pitch_step
            else:
                pitch_cmd = offset
            # Yaw: sideslip to zero (positive rudder gives positive sideslip).
            i_beta += ki_beta_dt * beta_rad
            rudder = -(k_beta * beta_rad + i_beta)
            if rudder > 1.0:
                rudder = 1.0
            elif rudder < -1.0:
                rudder = -1.0
            # Speed: autothrottle PI with anti-windup at the throttle stops.
            i_new = i_cas + ki_cas_dt * cas_err_kt
            throttle = thr_trim + k_cas * cas_err_kt + i_new
            if throttle > 1.0:
                throttle = 1.0
            elif throttle < 0.0:
                throttle = 0.0
            else:
                i_cas = i_new
            return rudder, throttle

        def inner(
            pitch_rad: float,
            q_rps: float,
            bank_err_rad: float,
            bank_rate_rps: float,
            bank_rad: float,
            qbar_psf: float,
            vt_fps: float,
        ) -> tuple[float, float]:
            """Inner loops, every step: (elevator command deg, aileron norm).

            ``bank_err_rad`` is bank command minus bank; ``bank_rate_rps`` the Euler bank
            rate minus the bank command's rate (the damping then does not lag a ramped
            command). Roll damping acts on the Euler bank rate, not the body rate ``p``:
            in a steady turn ``p`` is ``-psi_dot sin(theta)``, which body-rate damping
            would fight with a bank error.
            """
            nonlocal i_bank
            cos_bank = cos(bank_rad)
            sin_bank = sin(bank_rad)
            turn_ff = alpha_trim * (1.0 / cos_bank - 1.0)
            pitch_err = pitch_rad - pitch_trim - pitch_cmd - turn_ff
            # Turn compensation: a level coordinated turn at bank phi turns at
            # psi_dot = g tan(phi) / V, which the body sees as a steady pitch rate
            # q_turn = psi_dot sin(phi) cos(theta); the damping acts on q - q_turn
            # so that it does not fight the turn (it would command nose down).
            q_turn = g0 * sin_bank * (sin_bank / cos_bank) * cos(pitch_rad) / vt_fps
            elevator = elev_trim + (k_pitch * pitch_err + k_q * (q_rps - q_turn)) / qbar_psf
            if elevator > elim_hi:
                elevator = elim_hi
            elif elevator < elim_lo:
                elevator = elim_lo
            # Roll: bank PI with bank-rate damping.
            i_bank += ki_bank_dt * bank_err_rad
            aileron = k_bank * bank_err_rad + i_bank - k_bank_rate * bank_rate_rps
            if aileron > 1.0:
                aileron = 1.0
            elif aileron < -1.0:
                aileron = -1.0
            return elevator, aileron

        self.outer = outer
        self.inner = inner
