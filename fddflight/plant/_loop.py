"""The stepping loop of :func:`fddflight.plant.sim.simulate`, in two implementations.

:func:`fly_python` is the reference: plain Python over the closures of the control law
(:class:`~fddflight.plant.control.ControlLaw`), the actuator
(:class:`~fddflight.plant.actuator.HydraulicActuator`) and the hinge load.
:mod:`fddflight.plant._cloop` is the same loop compiled (Cython, typed C doubles): it
makes the same IEEE operations in the same order, so its traces are bit-identical
(``tests/test_compiled_loop.py``); only the JSBSim property reads and writes, the
fault, the monitor and the stop remain Python calls. :func:`loop_function` picks the
compiled loop where it is built and the run is one it covers, the reference otherwise
(or always, with ``FDDFLIGHT_PURE_PYTHON=1``).

Both return a :class:`LoopEnd` and leave the packed rows (:data:`fddflight.plant.sim.ROW`)
in ``inp.buf``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from fddflight.compiled import built_from_source
from fddflight.plant.actuator import HydraulicActuator, LinearActuator
from fddflight.plant.control import ControlLaw

#: environment variable that forces the reference loop (benchmarks, ablations)
PURE_PYTHON_ENV = "FDDFLIGHT_PURE_PYTHON"
_DEG = math.pi / 180.0


@dataclass(frozen=True, slots=True)
class LoopInputs:
    """Everything the loop reads, prepared by :func:`fddflight.plant.sim._simulate`."""

    n_steps: int
    dt: float
    #: the references, one float64 value per step (arrays; ``fly_python`` iterates
    #: them as lists, the compiled loop reads their buffers: no conversion per run)
    bank_rad: np.ndarray
    altitude_ft: np.ndarray
    hdot_fps: np.ndarray
    cas_kt: np.ndarray
    elevator_pilot_deg: np.ndarray
    aileron_pilot_norm: np.ndarray
    noise: np.ndarray
    #: bound ``get_double_value`` of the 18 flight-state properties, in this order:
    #: h, hdot, vt, cas, mach, qbar, alpha, beta, theta, phi, psi, nx, ny, nz, phidot,
    #: p, q, r
    getters: tuple
    #: the held configuration: ((column, getter, value), ...) for gear, flaps, speedbrake
    configuration: tuple
    set_elevator: Callable[[float], None]
    set_aileron: Callable[[float], None]
    set_rudder: Callable[[float], None]
    set_throttles: tuple
    run_fdm: Callable[[], Any]
    #: health limits: altitude floor, |alpha|, nz interval, |body rate| (rad, g, ft)
    h_min: float
    a_max: float
    nz_lo: float
    nz_hi: float
    w_max: float
    #: heading mode (from ``heading_start`` on): reference, gain, bank and roll limits
    heading_ref: float
    heading_start: int
    heading_gain: float
    max_bank: float
    max_roll_step: float
    law: ControlLaw
    actuator: HydraulicActuator
    hinge: Any  # fddflight.plant.hinge.HingeModel
    x0: float
    monitor: Any  # fddflight.plant.sim.Monitor or None
    stop: Any  # fddflight.plant.sim.Stop or None
    #: a gust: rows [gust_first, gust_last) set ``gust_values[n]`` with ``set_gust``
    gust_first: int
    gust_last: int
    gust_values: list
    set_gust: Callable[[float], None] | None
    buf: bytearray
    pack_row: Callable[..., None]
    row_size: int


@dataclass(frozen=True, slots=True)
class LoopEnd:
    """How the loop ended: ``n_rows`` rows packed; ``diverged`` with the state that
    failed the health check: (h, alpha, nz, q, p, r, x, t, configuration), the
    configuration as ((column, value, held value), ...)."""

    n_rows: int
    diverged: tuple | None


@cache
def compiled_loop() -> Callable[[LoopInputs], LoopEnd] | None:
    """``_cloop.fly``, or None where it is not built or was built from another
    ``_cloop.pyx`` than the one beside it (a stale build: warned once; rebuild with
    ``pip install -e .``)."""
    try:
        from fddflight.plant import _cloop
    except ModuleNotFoundError:  # a build without a C compiler: the reference runs
        return None
    if not built_from_source(_cloop, Path(__file__).with_name("_cloop.pyx"), "the Python loop"):
        return None
    return _cloop.fly


def loop_function(inp: LoopInputs) -> Callable[[LoopInputs], LoopEnd]:
    """The compiled loop if built and covering ``inp`` (the package's control law and
    actuators, exactly), else :func:`fly_python`."""
    fly = compiled_loop()
    if (
        fly is None
        or os.environ.get(PURE_PYTHON_ENV, "") not in ("", "0")
        or type(inp.law) is not ControlLaw
        or type(inp.actuator) not in (HydraulicActuator, LinearActuator)
    ):
        return fly_python
    return fly


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def fly_python(inp: LoopInputs) -> LoopEnd:
    """The reference loop (see the module docstring and :mod:`fddflight.plant.sim`)."""
    n_steps, dt = inp.n_steps, inp.dt
    (
        get_h,
        get_hdot,
        get_vt,
        get_cas,
        get_mach,
        get_qbar,
        get_alpha,
        get_beta,
        get_theta,
        get_phi,
        get_psi,
        get_nx,
        get_ny,
        get_nz,
        get_phidot,
        get_p,
        get_q,
        get_r,
    ) = inp.getters
    (gear_c, get_gear, gear_v), (flap_c, get_flap, flap_v), (sb_c, get_sb, sb_v) = inp.configuration
    set_elevator, set_aileron, set_rudder = inp.set_elevator, inp.set_aileron, inp.set_rudder
    set_throttles, run_fdm = inp.set_throttles, inp.run_fdm
    h_min, a_max, nz_lo, nz_hi, w_max = inp.h_min, inp.a_max, inp.nz_lo, inp.nz_hi, inp.w_max
    heading_ref, heading_start = inp.heading_ref, inp.heading_start
    heading_gain, max_bank, max_roll_step = inp.heading_gain, inp.max_bank, inp.max_roll_step
    law = inp.law
    law_outer, law_inner, outer_every = law.outer, law.inner, law.outer_every
    act_advance = inp.actuator.advance
    hinge_load = inp.hinge.rod_load_function()
    monitor, stop = inp.monitor, inp.stop
    with_monitor = monitor is not None
    if with_monitor:
        monitor_step = monitor.step
    gust_first, gust_last, gust_values, set_gust = (
        inp.gust_first,
        inp.gust_last,
        inp.gust_values,
        inp.set_gust,
    )
    buf, pack_row, row_size = inp.buf, inp.pack_row, inp.row_size
    x = inp.x0
    offset = 0  # of row n in buf
    r_fdd = theta_fdd = 0.0  # the monitor's outputs (not stored without a monitor)
    alarm_fdd = False
    bank_cmd = 0.0
    inv_dt = 1.0 / dt
    stop_at = n_steps if stop is None else stop.next_row  # search runs: see sim._stopped
    diverged = None
    refs = zip(
        range(n_steps),
        *(
            np.asarray(v, dtype=np.float64).tolist()  # Python floats: faster arithmetic
            for v in (
                inp.bank_rad,
                inp.altitude_ft,
                inp.hdot_fps,
                inp.cas_kt,
                inp.elevator_pilot_deg,
                inp.aileron_pilot_norm,
                inp.noise,
            )
        ),
        strict=True,
    )
    for n, bank_r, alt_r, hdot_r, cas_r, elev_p, ail_p, noise_n in refs:
        h = get_h()
        alpha = get_alpha()
        nz = get_nz()
        q = get_q()
        p = get_p()
        r = get_r()
        is_outer = n % outer_every == 0
        if is_outer:  # the configuration, sampled with the outer loops (30 Hz) and held
            gear = get_gear()
            flap = get_flap()
            sb = get_sb()
        # Health: chained comparisons are False for NaN, so this also catches NaN (a NaN
        # rod position, clamped to its limits otherwise, makes the state NaN a step on).
        if not (
            h > h_min
            and -a_max < alpha < a_max
            and nz_lo < nz < nz_hi
            and -w_max < q < w_max
            and -w_max < p < w_max
            and -w_max < r < w_max
            and gear == gear_v
            and flap == flap_v
            and sb == sb_v
        ):
            config = ((gear_c, gear, gear_v), (flap_c, flap, flap_v), (sb_c, sb, sb_v))
            diverged = (h, alpha, nz, q, p, r, x, n * dt, config)
            break
        theta = get_theta()
        phi = get_phi()
        psi = get_psi()
        beta = get_beta()
        vt = get_vt()
        cas = get_cas()
        qbar = get_qbar()
        hdot = get_hdot()
        bank_prev = bank_cmd
        if n >= heading_start:  # heading mode: heading error -> rate-limited bank command
            target = heading_gain * _wrap(heading_ref - psi)
            if target > max_bank:
                target = max_bank
            elif target < -max_bank:
                target = -max_bank
            step_ = target - bank_cmd
            step_ = (
                max_roll_step
                if step_ > max_roll_step
                else (-max_roll_step if step_ < -max_roll_step else step_)
            )
            bank_cmd += step_
        else:
            bank_cmd = bank_r
        if is_outer:
            rudder, throttle = law_outer(alt_r - h, hdot, hdot_r, vt, beta, cas_r - cas)
            set_rudder(rudder)
            for set_thr in set_throttles:
                set_thr(throttle)
        # The roll damping acts on the bank-rate error: a ramped bank command is
        # followed without the overshoot that damping the bare rate builds up.
        bank_rate_err = get_phidot() - (bank_cmd - bank_prev) * inv_dt
        u, aileron = law_inner(theta, q, bank_cmd - phi, bank_rate_err, phi, qbar, vt)
        u += elev_p
        aileron += ail_p
        y = x + noise_n
        load = hinge_load(qbar, alpha, q, vt, x)
        x_next, pos_limited, rate_limited, gain = act_advance(u, load, dt)
        if with_monitor:
            if n == 0:  # start the detector in the steady state of row 0, as offline
                monitor.reset(y, u)
            r_fdd, theta_fdd, alarm_fdd = monitor_step(y, u)
        pack_row(
            buf,
            offset,
            u,
            x,
            y,
            pos_limited,
            rate_limited,
            gain,
            load,
            h,
            cas,
            get_mach(),
            qbar,
            alpha,
            theta,
            phi,
            beta,
            psi,
            get_nx(),
            get_ny(),
            nz,
            q,
            p,
            r,
            hdot,
            aileron,
            rudder,
            throttle,
            gear,
            flap,
            sb,
            r_fdd,
            theta_fdd,
            alarm_fdd,
        )
        offset += row_size
        if n >= stop_at:  # a search run: are its criteria complete?
            if stop.keep_row(n) >= 0:
                break
            stop_at = stop.next_row
        x = x_next
        set_elevator(x * _DEG)
        set_aileron(aileron)
        if gust_first <= n < gust_last:
            set_gust(gust_values[n])
        run_fdm()
    return LoopEnd(offset // row_size, diverged)
