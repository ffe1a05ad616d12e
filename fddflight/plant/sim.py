"""One closed-loop flight: patched JSBSim aircraft + Python control law + hydraulic actuator.

Every step ``dt`` the loop reads the flight state, checks its health, runs the
control law, superimposes the piloted inputs, measures the rod position (with
noise), steps the online monitor (the FDD system) if one is given, computes the
aerodynamic hinge load, advances the actuator (with its fault), writes the surface
and throttle commands and advances JSBSim. See docs/architecture.md for the
sampling convention: row ``n`` holds the state at ``t_n`` and the command ``u_n``
that acts over ``[t_n, t_{n+1})``; the actuator flags and gain of row ``n`` belong
to that same step.

:func:`simulate` never raises for a bad run: a trim failure, a divergence caught by
the health check or an exception end the run with a :class:`RunStatus` and a
reason, and the rows up to that point are kept.

Examples
--------
>>> from fddflight.scenario import EnvelopePoint, RunSpec, SimOptions
>>> from fddflight.scenario.models import Level, Disturbance
>>> run = RunSpec(run_id="demo", aircraft="fdd737", seed=1, maneuver=Level(id="level"),
...               point=EnvelopePoint(altitude_ft=17750, cas_kt=275, mass_t=62, cg_mac=25),
...               disturbance=Disturbance(id="calm"), sim=SimOptions(duration_s=2.0))
>>> result = simulate(run)                                  # doctest: +SKIP
>>> result.status, len(result.columns["t_s"])               # doctest: +SKIP
(<RunStatus.OK: 'ok'>, 240)
"""

from __future__ import annotations

import gc
import math
import struct
import time
import traceback
from dataclasses import asdict, dataclass, field
from enum import StrEnum
from typing import Any, Protocol

import numpy as np

from fddflight.plant import disturbances as dist
from fddflight.plant._loop import LoopInputs, fly_python, loop_function
from fddflight.plant.actuator import HydraulicActuator
from fddflight.plant.aircraft import create_fdm, load_aircraft
from fddflight.plant.control import ControlGains, ControlLaw
from fddflight.plant.faults import make_fault
from fddflight.plant.maneuvers import reference_profiles
from fddflight.plant.trim import TrimError, TrimResult, trim

DEG = math.pi / 180.0
RAD2DEG = 180.0 / math.pi


class RunStatus(StrEnum):
    """How a run ended."""

    OK = "ok"
    DIVERGED = "diverged"
    TRIM_FAILED = "trim_failed"
    ERROR = "error"


class Monitor(Protocol):
    """The online FDD system, stepped once per row (see docs/architecture.md)."""

    def reset(self, y0: float, u0: float) -> None: ...

    def step(self, y: float, u: float) -> tuple[float, float, bool]: ...


class Stop(Protocol):
    """When a search run's criteria are complete (``fddflight.execution.stop.RunStop``).

    ``watch(y, u)`` is given the run's rows of ``y`` and ``u`` (views the loop fills)
    before the loop; ``keep_row(n)`` is asked at row ``next_row`` (which it moves on) and
    once after the loop: -1 while incomplete, else the last row the criteria read.
    """

    next_row: int
    reason: str

    def watch(self, y: Any, u: Any) -> None: ...

    def keep_row(self, n: int) -> int: ...


#: trace columns: ``t_s`` (``n * dt``, filled in after the loop), then the logged row
#: in order: (name, unit conversion from the logged value)
PLANT_COLUMNS: tuple[tuple[str, float], ...] = (
    ("u_deg", 1.0),
    ("x_deg", 1.0),
    ("y_deg", 1.0),
    ("pos_limited", 1.0),
    ("rate_limited", 1.0),
    ("actuator_gain_1ps", 1.0),
    ("hinge_load_N", 1.0),
    ("altitude_ft", 1.0),
    ("cas_kt", 1.0),
    ("mach", 1.0),
    ("qbar_psf", 1.0),
    ("alpha_deg", RAD2DEG),
    ("pitch_deg", RAD2DEG),
    ("bank_deg", RAD2DEG),
    ("beta_deg", RAD2DEG),
    ("heading_deg", RAD2DEG),
    ("nx_g", 1.0),  # load factor components in body axes (accelerometer at the CG)
    ("ny_g", 1.0),
    ("nz_g", 1.0),  # normal load factor, body z (JSBSim accelerations/Nz)
    ("q_dps", RAD2DEG),
    ("p_dps", RAD2DEG),
    ("r_dps", RAD2DEG),
    ("hdot_fps", 1.0),
    ("aileron_norm", 1.0),
    ("rudder_norm", 1.0),
    ("throttle_norm", 1.0),
    # the configuration, held fixed (gear, flaps, speedbrake; see patch.yaml), sampled
    # at the outer-loop rate and held between samples
    ("gear_pos_norm", 1.0),
    ("flap_pos_norm", 1.0),
    ("speedbrake_pos_norm", 1.0),
)
MONITOR_COLUMNS = ("r_deg", "theta", "alarm")
#: the flight state the loop reads every step, in the order of ``LoopInputs.getters``
STATE_PROPERTIES = (
    "position/h-sl-ft",
    "velocities/h-dot-fps",
    "velocities/vt-fps",
    "velocities/vc-kts",
    "velocities/mach",
    "aero/qbar-psf",
    "aero/alpha-rad",
    "aero/beta-rad",
    "attitude/theta-rad",
    "attitude/phi-rad",
    "attitude/psi-rad",
    "accelerations/Nx",
    "accelerations/Ny",
    "accelerations/Nz",
    "velocities/phidot-rad_sec",
    "velocities/p-rad_sec",
    "velocities/q-rad_sec",
    "velocities/r-rad_sec",
)
BOOL_COLUMNS = ("pos_limited", "rate_limited", "alarm")
#: one logged row packed as C doubles into a preallocated buffer (the plant columns,
#: then the monitor's three; flags as 0.0/1.0): no float objects kept alive per row
#: and no conversion pass after the loop (measured: 0.55 us a row against 0.5 us for a
#: tuple appended to a list plus 0.7 us to turn the list into an array afterwards)
ROW = struct.Struct(f"{len(PLANT_COLUMNS) + len(MONITOR_COLUMNS)}d")
_U_COLUMN = [name for name, _ in PLANT_COLUMNS].index("u_deg")
_Y_COLUMN = [name for name, _ in PLANT_COLUMNS].index("y_deg")


@dataclass(frozen=True)
class SimResult:
    """The outcome of :func:`simulate`.

    ``columns`` maps each trace column to an array of equal length (the rows up to
    the end of the run, also for a diverged run); ``metadata`` holds the run's
    inputs, the trim and the timing.
    """

    run_id: str
    status: RunStatus
    reason: str
    columns: dict[str, np.ndarray]
    metadata: dict[str, Any] = field(default_factory=dict)
    trim: TrimResult | None = None
    wall_time_s: float = 0.0
    loop_time_s: float = 0.0  # CPU time of the stepping loop alone (benchmarks)
    #: which loop flew it: "compiled" or "python" (the reference); the same bits either
    #: way, so it is not part of the trace or its metadata
    loop: str = ""

    @property
    def n_rows(self) -> int:
        return len(self.columns.get("t_s", ()))


def _empty_columns(with_monitor: bool) -> dict[str, np.ndarray]:
    names = ["t_s"] + [n for n, _ in PLANT_COLUMNS]
    names += list(MONITOR_COLUMNS) if with_monitor else []
    names.append("load_factor")
    return {n: np.zeros(0, dtype=bool if n in BOOL_COLUMNS else float) for n in names}


def _columns(buf: bytearray, n_rows: int, dt: float, with_monitor: bool) -> dict[str, np.ndarray]:
    """The trace from the loop's packed rows (:data:`ROW`): the plant columns, then the
    monitor's three."""
    if not n_rows:
        return _empty_columns(with_monitor)
    width = ROW.size // 8  # doubles per row
    data = np.frombuffer(buf, float, n_rows * width).reshape(n_rows, width)
    out = {"t_s": np.arange(n_rows) * dt}  # the same float products as n * dt
    names = list(PLANT_COLUMNS) + ([(n, 1.0) for n in MONITOR_COLUMNS] if with_monitor else [])
    for j, (name, scale) in enumerate(names):
        col = data[:, j]
        out[name] = (
            col.astype(bool)
            if name in BOOL_COLUMNS
            else (col * scale if scale != 1.0 else col.copy())
        )
    # The load factor: magnitude of the specific force over g (1/cos(bank) in a steady
    # coordinated level turn, whatever the angle of attack and thrust).
    out["load_factor"] = np.sqrt(out["nx_g"] ** 2 + out["ny_g"] ** 2 + out["nz_g"] ** 2)
    return out


def _divergence_reason(
    limits,
    h_min: float,
    h: float,
    alpha: float,
    nz: float,
    q: float,
    p: float,
    r: float,
    x: float,
    t: float,
    configuration: tuple[tuple[str, float, float], ...] = (),
) -> str:
    changed = [(col, v, ref) for col, v, ref in configuration if v != ref]
    checks = (
        ("non-finite state", not all(math.isfinite(v) for v in (h, alpha, nz, q, p, r, x))),
        (f"altitude {h:.0f} ft below {h_min:.0f} ft", h <= h_min),
        (
            f"angle of attack {alpha * RAD2DEG:.1f} deg beyond {limits.max_alpha_deg:g} deg",
            abs(alpha) >= limits.max_alpha_deg * DEG,
        ),
        (
            f"load factor {nz:.2f} g outside [{limits.min_nz_g:g}, {limits.max_nz_g:g}] g",
            not limits.min_nz_g < nz < limits.max_nz_g,
        ),
        (
            f"body rate beyond {limits.max_rate_dps:g} deg/s",
            max(abs(q), abs(p), abs(r)) >= limits.max_rate_dps * DEG,
        ),
        (
            "configuration changed: "
            + ", ".join(f"{col} {v:g} (held at {ref:g})" for col, v, ref in changed),
            bool(changed),
        ),
    )
    what = next((msg for msg, failed in checks if failed), "health check failed")
    return f"{what} at t = {t:.3f} s"


def _stopped(
    stop: Stop, n_rows: int, status: RunStatus, reason: str, n_steps: int, dt: float, meta: dict
) -> tuple[RunStatus, str, int]:
    """End a search run at the last row its criteria read (``fddflight.execution.stop``).

    Returns the status, the reason and the number of rows kept. The rows after the
    last one read are dropped, so the trace is the same whatever the check period;
    a health-check failure after that row is not the run's (an exact stop never flies
    it): the run is ``ok``, stopped. A run whose criteria need its last row is not
    stopped.
    """
    if status not in (RunStatus.OK, RunStatus.DIVERGED) or not n_rows:
        return status, reason, n_rows
    keep = stop.keep_row(n_rows - 1)
    if keep < 0 or keep >= n_steps - 1:
        return status, reason, n_rows
    meta["stopped_at_s"] = keep * dt
    meta["stop_reason"] = stop.reason
    return RunStatus.OK, "", keep + 1


def simulate(
    run,
    monitor: Monitor | None = None,
    gains: ControlGains | None = None,
    actuator: HydraulicActuator | None = None,
    stop: Stop | None = None,
) -> SimResult:
    """Fly one run (a :class:`fddflight.scenario.RunSpec`) and return its trace.

    Parameters
    ----------
    run : RunSpec
        Point, maneuver, disturbance, fault, sim options and seed.
    monitor : Monitor, optional
        The online FDD system; adds the ``r_deg``, ``theta`` and ``alarm`` columns.
    gains : ControlGains, optional
        Control-law gains (default: the aircraft's ``control.yaml``).
    actuator : HydraulicActuator, optional
        The actuator model (default: the nonlinear eq. 21-22 actuator from the
        aircraft's ``actuator.yaml``); the run's fault is installed in it.
    stop : Stop, optional
        A search run's early stop: the trace ends at the last row its criteria read
        (status ``ok``, ``stopped_at_s`` in the metadata); see :func:`_stopped`.

    Returns
    -------
    SimResult
        Never raises for a bad run; see :class:`RunStatus`.
    """
    start = time.perf_counter()
    meta: dict[str, Any] = {"inputs": run.to_dict(), "dt_s": run.sim.dt_s}
    with_monitor = monitor is not None
    # The stepping loop makes no reference cycles: the cyclic collector would only cost
    # time (it rescanned the trace while rows were kept as tuples: about 10 % of the
    # loop), so it is paused for the whole run (set-up and trim too) and restored after.
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        return _simulate(run, monitor, gains, actuator, meta, start, stop)
    except Exception as exc:  # recorded, never fatal to the caller
        reason = f"{type(exc).__name__}: {exc}".splitlines()[0]
        meta["traceback"] = traceback.format_exc(limit=5)
        return SimResult(
            run.run_id,
            RunStatus.ERROR,
            reason,
            _empty_columns(with_monitor),
            meta,
            None,
            time.perf_counter() - start,
        )
    finally:
        if gc_was_enabled:
            gc.enable()


def _simulate(run, monitor, gains, actuator, meta, start, stop=None) -> SimResult:
    sim = run.sim
    dt = sim.dt_s
    n_steps = int(round(sim.duration_s / dt))
    with_monitor = monitor is not None
    aircraft = load_aircraft(run.aircraft)
    patch = aircraft.patch
    gains = gains or aircraft.gains
    fdm = create_fdm(patch.name, dt)
    try:
        tr = trim(fdm, run.point, heading_deg=0.0, patch=patch)
    except TrimError as exc:
        return SimResult(
            run.run_id,
            RunStatus.TRIM_FAILED,
            str(exc),
            _empty_columns(with_monitor),
            meta,
            None,
            time.perf_counter() - start,
        )
    meta["trim"] = asdict(tr)
    rng = np.random.default_rng(run.seed)
    disturbance = run.disturbance
    dist.apply_turbulence(fdm, disturbance.turbulence, run.seed)
    noise = dist.sensor_noise(disturbance.sensor_noise_deg, n_steps, rng)
    gust = disturbance.gust
    if gust is not None:
        gust_name, gust_sign = dist.GUST_PROPERTY[gust.axis]
        gust_values = (gust_sign * dist.gust_profile(gust, n_steps, dt)).tolist()
        gust_first = max(0, min(n_steps, int(math.floor(gust.start_s / dt))))
        gust_last = max(0, min(n_steps, int(math.ceil((gust.start_s + gust.duration_s) / dt)) + 1))
    else:
        gust_first = gust_last = -1
        gust_values = []

    prof = reference_profiles(
        run.maneuver, n_steps, dt, tr.altitude_ft, tr.cas_kt, 0.0, patch.aileron_deg_per_norm
    )
    law = ControlLaw(
        gains,
        tr.pitch_rad,
        tr.elevator_rad * RAD2DEG,
        tr.throttle_norm,
        tr.qbar_psf,
        tr.alpha_rad,
        patch.elevator_limits_deg,
        dt,
    )
    act = actuator or HydraulicActuator(aircraft.actuator)
    fault = run.fault
    act.set_fault(
        None
        if fault is None
        else make_fault(
            fault.kind,
            fault.onset_s,
            amplitude=fault.amplitude,
            frequency_hz=getattr(fault, "frequency_hz", None),
        )
    )
    x = tr.elevator_rad * RAD2DEG
    act.reset(x)

    pm = fdm.get_property_manager()

    def getter(name: str):
        return pm.get_node(name).get_double_value

    def setter(name: str):
        return pm.get_node(name).set_double_value

    set_elevator = setter(patch.external_input)
    # Hand over to the external elevator path at the trim value (bumpless).
    set_elevator(x * DEG)
    fdm[patch.select] = 1.0
    limits = sim.health
    inp = LoopInputs(
        n_steps=n_steps,
        dt=dt,
        bank_rad=prof.bank_rad,
        altitude_ft=prof.altitude_ft,
        hdot_fps=prof.hdot_fps,
        cas_kt=prof.cas_kt,
        elevator_pilot_deg=prof.elevator_pilot_deg,
        aileron_pilot_norm=prof.aileron_pilot_norm,
        noise=noise,
        getters=tuple(getter(name) for name in STATE_PROPERTIES),
        configuration=tuple((c.column, getter(c.position), c.value) for c in patch.configuration),
        set_elevator=set_elevator,
        set_aileron=setter("fcs/aileron-cmd-norm"),
        set_rudder=setter("fcs/rudder-cmd-norm"),
        # every engine's throttle (two on the 737 and A320, three on the MD-11)
        set_throttles=tuple(
            setter(f"fcs/throttle-cmd-norm[{i}]")
            for i in range(fdm.get_propulsion().get_num_engines())
        ),
        run_fdm=fdm.run,
        h_min=fdm["position/terrain-elevation-asl-ft"] + limits.min_altitude_agl_ft,
        a_max=limits.max_alpha_deg * DEG,
        nz_lo=limits.min_nz_g,
        nz_hi=limits.max_nz_g,
        w_max=limits.max_rate_dps * DEG,
        heading_ref=prof.heading_rad,
        heading_start=prof.heading_start,
        heading_gain=gains.heading_to_bank,
        max_bank=prof.max_bank_rad,
        max_roll_step=gains.max_roll_rate_rps * dt,
        law=law,
        actuator=act,
        hinge=aircraft.hinge,
        x0=x,
        monitor=monitor,
        stop=stop,
        gust_first=gust_first,
        gust_last=gust_last,
        gust_values=gust_values,
        set_gust=setter(gust_name) if gust is not None else None,
        buf=bytearray(n_steps * ROW.size),
        pack_row=ROW.pack_into,
        row_size=ROW.size,
    )
    if stop is not None:  # its crossings are found on the rows as the loop fills them
        rows = np.frombuffer(inp.buf, float).reshape(n_steps, ROW.size // 8)
        stop.watch(rows[:, _Y_COLUMN], rows[:, _U_COLUMN])
    fly = loop_function(inp)
    loop_start = time.process_time()
    end = fly(inp)
    loop_time = time.process_time() - loop_start
    n_rows = end.n_rows
    status, reason = RunStatus.OK, ""
    if end.diverged is not None:
        *state, config = end.diverged
        status = RunStatus.DIVERGED
        reason = _divergence_reason(limits, inp.h_min, *state, config)
    if stop is not None:
        status, reason, n_rows = _stopped(stop, n_rows, status, reason, n_steps, dt, meta)
    meta["status"] = status.value
    meta["reason"] = reason
    columns = _columns(inp.buf, n_rows, dt, with_monitor)
    return SimResult(
        run.run_id,
        status,
        reason,
        columns,
        meta,
        tr,
        time.perf_counter() - start,
        loop_time,
        "python" if fly is fly_python else "compiled",
    )
