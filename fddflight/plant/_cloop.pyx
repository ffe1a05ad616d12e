# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
# cython: initializedcheck=False
"""The stepping loop of :mod:`fddflight.plant._loop`, compiled: C doubles, same operations.

Every expression below is the one of the Python reference (``_loop.fly_python``, the
control law's closures in ``control.py``, ``HydraulicActuator.advance`` and the hinge's
``rod_load_function``), in the same order, so that each double is bit for bit the
reference's (no ``-ffast-math``, and ``-ffp-contract=off`` so that no multiply-add is
fused; ``tests/test_compiled_loop.py`` compares whole traces). Python's float semantics
are kept where C's differ: ``%`` (:func:`_py_mod`), a division by zero and ``cos``/``sin``
of an infinity raise as ``math`` and ``/`` do. The monitor's step is inline when it is a
first-order ``OnlineDetector`` (its ``folded`` constants, ``step``'s arithmetic); JSBSim,
the fault, any other monitor and the stop stay Python calls.
"""

from libc.math cimport copysign, cos, exp, fmod, isinf, sin, sqrt

import numpy as np

from fddflight.plant._loop import LoopEnd
from fddflight.plant.faults import onset_row

cdef extern from *:
    """
    #ifndef CLOOP_SOURCE_SHA256
    #define CLOOP_SOURCE_SHA256 ""
    #endif
    """
    const char* CLOOP_SOURCE_SHA256

#: sha256 of the .pyx this module was compiled from (setup.py): ``_loop`` refuses a stale
#: build, whose steps would no longer be the reference's
SOURCE_SHA256 = CLOOP_SOURCE_SHA256.decode()

cdef double PI = 3.141592653589793  # math.pi
cdef double DEG = PI / 180.0


cdef inline double _py_mod(double vx, double wx):
    """Python's float ``vx % wx`` (CPython's float_rem): the sign of the divisor."""
    cdef double mod = fmod(vx, wx)
    if mod != 0.0:
        if (wx < 0.0) != (mod < 0.0):
            mod += wx
    else:
        mod = copysign(0.0, wx)
    return mod


cdef inline double _wrap(double angle):
    return _py_mod(angle + PI, 2.0 * PI) - PI


cdef inline double _div(double a, double b) except? -1.0:
    if b == 0.0:
        raise ZeroDivisionError("float division by zero")
    return a / b


cdef inline void _finite_angle(double a) except *:
    if isinf(a):
        raise ValueError("math domain error")


cdef const double[::1] _array(object values, Py_ssize_t n, str name) except *:
    # const: a read-only array (or a list, copied) is read as it is, never written
    cdef const double[::1] out = np.ascontiguousarray(values, dtype=np.float64)
    if out.shape[0] != n:
        raise ValueError(f"loop input {name}: {out.shape[0]} values for {n} steps")
    return out


def fly(inp):
    """The compiled loop: ``fly(inp: LoopInputs) -> LoopEnd``, as ``fly_python``."""
    cdef Py_ssize_t n_steps = inp.n_steps
    cdef double dt = inp.dt
    cdef double inv_dt = 1.0 / dt
    cdef const double[::1] bank_ref = _array(inp.bank_rad, n_steps, "bank_rad")
    cdef const double[::1] alt_ref = _array(inp.altitude_ft, n_steps, "altitude_ft")
    cdef const double[::1] hdot_ref = _array(inp.hdot_fps, n_steps, "hdot_fps")
    cdef const double[::1] cas_ref = _array(inp.cas_kt, n_steps, "cas_kt")
    cdef const double[::1] elev_pilot = _array(
        inp.elevator_pilot_deg, n_steps, "elevator_pilot_deg"
    )
    cdef const double[::1] ail_pilot = _array(
        inp.aileron_pilot_norm, n_steps, "aileron_pilot_norm"
    )
    cdef const double[::1] noise = _array(inp.noise, n_steps, "noise")
    (
        get_h, get_hdot, get_vt, get_cas, get_mach, get_qbar, get_alpha, get_beta,
        get_theta, get_phi, get_psi, get_nx, get_ny, get_nz, get_phidot, get_p, get_q, get_r,
    ) = inp.getters
    (gear_c, get_gear, gear_vo), (flap_c, get_flap, flap_vo), (sb_c, get_sb, sb_vo) = (
        inp.configuration
    )
    cdef double gear_v = gear_vo, flap_v = flap_vo, sb_v = sb_vo
    set_elevator, set_aileron, set_rudder = inp.set_elevator, inp.set_aileron, inp.set_rudder
    cdef tuple set_throttles = tuple(inp.set_throttles)
    run_fdm = inp.run_fdm
    cdef double h_min = inp.h_min, a_max = inp.a_max, nz_lo = inp.nz_lo, nz_hi = inp.nz_hi
    cdef double w_max = inp.w_max
    cdef double heading_ref = 0.0 if inp.heading_ref is None else inp.heading_ref
    cdef Py_ssize_t heading_start = inp.heading_start
    cdef double heading_gain = inp.heading_gain, max_bank = inp.max_bank
    cdef double max_roll_step = inp.max_roll_step

    # -- the control law (control.ControlLaw), a fresh one: integrators at zero
    law = inp.law
    cdef dict c = law.folded
    cdef Py_ssize_t outer_every = law.outer_every
    cdef double k_vs = c["k_vs"], vs_max = c["vs_max"], k_gamma = c["k_gamma"]
    cdef double ki_gamma_dt = c["ki_gamma_dt"], pitch_lim = c["pitch_lim"]
    cdef double k_pitch = c["k_pitch"], k_q = c["k_q"]
    cdef double elim_lo = c["elim_lo"], elim_hi = c["elim_hi"]
    cdef double k_bank = c["k_bank"], ki_bank_dt = c["ki_bank_dt"]
    cdef double k_bank_rate = c["k_bank_rate"], k_beta = c["k_beta"]
    cdef double ki_beta_dt = c["ki_beta_dt"], k_cas = c["k_cas"], ki_cas_dt = c["ki_cas_dt"]
    cdef double pitch_trim = c["pitch_trim"], elev_trim = c["elev_trim"]
    cdef double thr_trim = c["thr_trim"], pitch_step = c["pitch_step"]
    cdef double alpha_trim = c["alpha_trim"], g0 = c["g0"]
    cdef double pitch_cmd = 0.0, i_gamma = 0.0, i_bank = 0.0, i_beta = 0.0, i_cas = 0.0

    # -- the actuator (actuator.HydraulicActuator / LinearActuator), from its state
    act = inp.actuator
    cdef dict a = act.folded()
    cdef bint linear = a["linear"]
    cdef double k0 = a["k0"], p_rel = a["p_rel"], c_load = a["c_load"], c_damp = a["c_damp"]
    cdef double xmin = a["xmin"], xmax = a["xmax"], rmax = a["rmax"]
    apply = a["apply"]
    state = act._state()
    cdef double xa = state[0], rate = state[1], k = state[2], u_applied = state[5]
    cdef bint pos_lim = state[3], rate_lim = state[4]
    cdef Py_ssize_t na = state[6]
    cdef double nk0dt = -k0 * dt, rmax_dt = rmax * dt
    cdef double p_lin = exp(-k0 * dt) if linear else 0.0
    cdef Py_ssize_t n_onset = onset_row(a["onset"], dt)
    cdef bint stepped = False

    # -- the hinge (hinge.HingeModel.rod_load_function)
    hinge = inp.hinge
    cdef double hc0 = hinge.c0, hc_alpha = hinge.c_alpha, hc_qv = hinge.c_qv
    cdef double hc_delta = hinge.c_delta_deg

    monitor, stop = inp.monitor, inp.stop
    cdef bint with_monitor = monitor is not None
    monitor_step = monitor.step if with_monitor else None
    # -- a first-order OnlineDetector (fdd.detector): its step inline, the same arithmetic
    # (OnlineDetector.folded); any other monitor is called row by row
    folded_monitor = getattr(monitor, "folded", None) if with_monitor else None
    fm = folded_monitor() if folded_monitor is not None else None
    cdef bint inline_monitor = fm is not None, monitor_started = False
    cdef double m_by0 = 0.0, m_by1 = 0.0, m_bu1 = 0.0, m_na1 = 0.0, m_alpha = 0.0
    cdef double m_beta = 0.0, m_e = 0.0, m_g = 0.0, m_threshold = 0.0
    if inline_monitor:
        m_by0, m_by1, m_bu1, m_na1 = fm["by0"], fm["by1"], fm["bu1"], fm["na1"]
        m_alpha, m_beta, m_e, m_g = fm["alpha"], fm["beta"], fm["e"], fm["g"]
        m_threshold = fm["threshold"]
    cdef double m_yp = 0.0, m_up = 0.0, m_rp = 0.0, m_i = 0.0, m_r, m_ar, m_theta
    cdef Py_ssize_t gust_first = inp.gust_first, gust_last = inp.gust_last
    cdef list gust_values = list(inp.gust_values)
    set_gust = inp.set_gust
    cdef Py_ssize_t width = inp.row_size // 8
    cdef double[::1] out = memoryview(inp.buf).cast("B").cast("d")
    cdef Py_ssize_t stop_at = n_steps if stop is None else stop.next_row

    cdef double x = inp.x0, r_fdd = 0.0, theta_fdd = 0.0, alarm_fdd = 0.0, bank_cmd = 0.0
    cdef double h, alpha, nz, q, p, r, gear = 0.0, flap = 0.0, sb = 0.0
    cdef double theta, phi, psi, beta, vt, cas, qbar, hdot, bank_prev, target, step_
    cdef double rudder = 0.0, throttle = 0.0, vs_cmd, gamma_err, i_new, offset
    cdef double bank_rate_err, u, aileron, y, load, x_next, gain, cos_bank, sin_bank
    cdef double turn_ff, pitch_err, q_turn, elevator, bank_err, x0, e, ratio, s, lim, d, ud
    cdef bint is_outer, pos_limited, rate_limited
    cdef Py_ssize_t n, row = 0, j
    diverged = None
    for n in range(n_steps):
        h = get_h()
        alpha = get_alpha()
        nz = get_nz()
        q = get_q()
        p = get_p()
        r = get_r()
        is_outer = n % outer_every == 0
        if is_outer:
            gear = get_gear()
            flap = get_flap()
            sb = get_sb()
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
            config = ((gear_c, gear, gear_vo), (flap_c, flap, flap_vo), (sb_c, sb, sb_vo))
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
        if n >= heading_start:
            target = heading_gain * _wrap(heading_ref - psi)
            if target > max_bank:
                target = max_bank
            elif target < -max_bank:
                target = -max_bank
            step_ = target - bank_cmd
            if step_ > max_roll_step:
                step_ = max_roll_step
            elif step_ < -max_roll_step:
                step_ = -max_roll_step
            bank_cmd += step_
        else:
            bank_cmd = bank_ref[n]
        if is_outer:
            # ControlLaw.outer(alt_r - h, hdot, hdot_r, vt, beta, cas_r - cas)
            vs_cmd = k_vs * (alt_ref[n] - h) + hdot_ref[n]
            if vs_cmd > vs_max:
                vs_cmd = vs_max
            elif vs_cmd < -vs_max:
                vs_cmd = -vs_max
            gamma_err = _div(vs_cmd - hdot, vt)
            i_new = i_gamma + ki_gamma_dt * gamma_err
            offset = k_gamma * gamma_err + i_new
            if offset > pitch_lim:
                offset = pitch_lim
            elif offset < -pitch_lim:
                offset = -pitch_lim
            else:
                i_gamma = i_new
            if offset > pitch_cmd + pitch_step:
                pitch_cmd += pitch_step
            elif offset < pitch_cmd - pitch_step:
                pitch_cmd -= pitch_step
            else:
                pitch_cmd = offset
            i_beta += ki_beta_dt * beta
            rudder = -(k_beta * beta + i_beta)
            if rudder > 1.0:
                rudder = 1.0
            elif rudder < -1.0:
                rudder = -1.0
            i_new = i_cas + ki_cas_dt * (cas_ref[n] - cas)
            throttle = thr_trim + k_cas * (cas_ref[n] - cas) + i_new
            if throttle > 1.0:
                throttle = 1.0
            elif throttle < 0.0:
                throttle = 0.0
            else:
                i_cas = i_new
            set_rudder(rudder)
            for set_thr in set_throttles:
                set_thr(throttle)
        bank_rate_err = <double>get_phidot() - (bank_cmd - bank_prev) * inv_dt
        # ControlLaw.inner(theta, q, bank_cmd - phi, bank_rate_err, phi, qbar, vt)
        bank_err = bank_cmd - phi
        _finite_angle(phi)
        _finite_angle(theta)
        cos_bank = cos(phi)
        sin_bank = sin(phi)
        turn_ff = alpha_trim * (_div(1.0, cos_bank) - 1.0)
        pitch_err = theta - pitch_trim - pitch_cmd - turn_ff
        q_turn = _div(g0 * sin_bank * _div(sin_bank, cos_bank) * cos(theta), vt)
        elevator = elev_trim + _div(k_pitch * pitch_err + k_q * (q - q_turn), qbar)
        if elevator > elim_hi:
            elevator = elim_hi
        elif elevator < elim_lo:
            elevator = elim_lo
        i_bank += ki_bank_dt * bank_err
        aileron = k_bank * bank_err + i_bank - k_bank_rate * bank_rate_err
        if aileron > 1.0:
            aileron = 1.0
        elif aileron < -1.0:
            aileron = -1.0
        u = elevator + elev_pilot[n]
        aileron += ail_pilot[n]
        y = x + noise[n]
        # HingeModel.rod_load_function
        if vt > 1.0:
            load = qbar * (hc0 + hc_alpha * alpha + hc_qv * q / vt + hc_delta * x)
        else:
            load = qbar * (hc0 + hc_alpha * alpha + hc_delta * x)
        # HydraulicActuator.advance (LinearActuator: advance_linear)
        x0 = xa
        ud = u
        if na >= n_onset:
            ud = apply(na * dt, ud, x0)
        na += 1
        stepped = True
        u_applied = ud
        if linear:
            xa = ud + (x0 - ud) * p_lin
            k = k0
            d = xa - x0
            if d > rmax_dt:
                xa = x0 + rmax_dt
                rate_lim = True
            elif d < -rmax_dt:
                xa = x0 - rmax_dt
                rate_lim = True
            else:
                rate_lim = False
        else:
            e = ud - x0
            ratio = p_rel - c_damp * rate * rate
            if e > 0.0:
                ratio -= c_load * load
            elif e < 0.0:
                ratio += c_load * load
            if ratio > 0.0:
                s = sqrt(ratio)
                k = k0 * s
                xa = ud - e * exp(nk0dt * s)
                lim = rmax_dt * s if s < 1.0 else rmax_dt
                d = xa - x0
                if d > lim:
                    xa = x0 + lim
                    rate_lim = True
                elif d < -lim:
                    xa = x0 - lim
                    rate_lim = True
                else:
                    rate_lim = False
            else:
                k = 0.0
                xa = x0
                rate_lim = False
        if xa > xmax:
            xa = xmax
            pos_lim = True
        elif xa < xmin:
            xa = xmin
            pos_lim = True
        else:
            pos_lim = False
        rate = (xa - x0) / dt
        x_next, pos_limited, rate_limited, gain = xa, pos_lim, rate_lim, k
        if with_monitor:
            if n == 0:
                monitor.reset(y, u)
                monitor_started = True
                if inline_monitor:
                    m_yp, m_up, m_rp, m_i = monitor.state()
            if inline_monitor:
                # OnlineDetector.step, first order
                m_r = m_by0 * y + m_by1 * m_yp + m_bu1 * m_up + m_na1 * m_rp
                m_yp = y
                m_up = u
                m_rp = m_r
                m_ar = m_r if m_r >= 0.0 else -m_r
                m_theta = m_alpha * m_ar + m_beta * m_i
                m_i = m_ar * m_g + m_e * m_i
                r_fdd = m_r
                theta_fdd = m_theta
                alarm_fdd = m_theta >= m_threshold
            else:
                r_o, theta_o, alarm_o = monitor_step(y, u)
                r_fdd, theta_fdd, alarm_fdd = r_o, theta_o, alarm_o
        j = row * width
        out[j] = u
        out[j + 1] = x
        out[j + 2] = y
        out[j + 3] = pos_limited
        out[j + 4] = rate_limited
        out[j + 5] = gain
        out[j + 6] = load
        out[j + 7] = h
        out[j + 8] = cas
        out[j + 9] = get_mach()
        out[j + 10] = qbar
        out[j + 11] = alpha
        out[j + 12] = theta
        out[j + 13] = phi
        out[j + 14] = beta
        out[j + 15] = psi
        out[j + 16] = get_nx()
        out[j + 17] = get_ny()
        out[j + 18] = nz
        out[j + 19] = q
        out[j + 20] = p
        out[j + 21] = r
        out[j + 22] = hdot
        out[j + 23] = aileron
        out[j + 24] = rudder
        out[j + 25] = throttle
        out[j + 26] = gear
        out[j + 27] = flap
        out[j + 28] = sb
        out[j + 29] = r_fdd
        out[j + 30] = theta_fdd
        out[j + 31] = alarm_fdd
        row += 1
        if n >= stop_at:
            if stop.keep_row(n) >= 0:
                break
            stop_at = stop.next_row
        x = x_next
        set_elevator(x * DEG)
        set_aileron(aileron)
        if gust_first <= n < gust_last:
            set_gust(gust_values[n])
        run_fdm()
    act.restore(
        (xa, rate, k, pos_lim, rate_lim, u_applied, na, dt if stepped else state[7], state[8])
    )
    if inline_monitor and monitor_started:
        monitor.set_state((m_yp, m_up, m_rp, m_i))  # where its own steps would have left it
    return LoopEnd(row, diverged)
