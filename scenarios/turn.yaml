# scenarios/turn.yaml -- the paper's case: an elevator actuator jam before a
# coordinated turn, at every corner of a small envelope around one flight condition.
#
#   fddflight scenario check scenarios/turn.yaml     # validate, print a summary
#   fddflight scenario schema --out scenario.schema.json   # JSON Schema for editors
#   fddflight campaign run scenarios/turn.yaml       # simulate, tune, worst case, report
#
# Copy this file to start a scenario of your own. Rules:
#   - Unknown keys, wrong types and out-of-range values are refused, with one line
#     naming the file and the field (e.g. "maneuvers[2].bank_deg: ...").
#   - Units are in the key names: _ft feet, _kt knots (CAS), _t tonnes, _mac % of
#     the mean aerodynamic chord, _deg degrees, _s seconds, _dps deg/s, _1ps 1/s,
#     _fps ft/s, _fpm ft/min, _hz Hz.
#   - A file may start with `base: other.yaml` (relative to itself): the base is
#     loaded first and this file's keys are merged over it (mappings merge key by
#     key; lists and plain values replace). campaigns/*.yaml use that to shrink or
#     vary this scenario without copying it.
#   - Ids (maneuvers, disturbances, faults) are identifiers: letters, digits, _.
#     They name runs and results, so keep them stable.
#   - Any change of a simulated value (all but name, description, tuning,
#     worstcase, stages) or of the plant gives a new store key (`scenario check`
#     prints it): results of an older version are never mixed with new ones.

name: turn                  # results go to results/turn/
description: >-
  Elevator actuator jam before a coordinated turn ("Optimization based tuning of
  fault detection and diagnosis systems for safety critical systems", section 5):
  N = 16 envelope corners, ten validation maneuvers, three disturbance levels, jam
  before a left and a right turn, a bias fault class for C_LF.
seed: 20240101              # master seed: run seeds (turbulence, noise) derive from it
aircraft: fdd737            # a folder of aircraft/ (see docs/aircraft.md): the patched JSBSim 737

# Reference flight condition: the trim point at which the actuator's linear gain
# k0 (fdd.residual.k0_1ps) holds; must lie inside the envelope.
reference:
  altitude_ft: 17750
  cas_kt: 275
  mass_t: 62
  cg_mac: 25

# The envelope Pi: [lo, hi] per axis (lo == hi fixes an axis). The paper's ranges:
# altitude 5500 ft, airspeed 30 kt, mass 40 t, CG 10 % MAC. Physical limits of
# the fdd737 (aircraft/fdd737/limits.yaml, enforced): altitude 1000-41000 ft, CAS
# 150-340 kt, mass 42-82 t, CG 10-35 % MAC.
envelope:
  altitude_ft: [15000, 20500]
  cas_kt: [260, 290]
  mass_t: [42, 82]
  cg_mac: [20, 30]

# How the envelope is gridded into Pi_N (the points every run set is flown at):
#   plan: corners     the 2^4 = 16 corners (the paper's N = 16);
#                     include_reference: true adds the reference point
#   plan: factorial   levels: 3  (or {altitude_ft: 3, cas_kt: 2, mass_t: 2, cg_mac: 2})
#   plan: lhs         n: 64  Latin hypercube drawn with the scenario seed
sampling:
  plan: corners
  include_reference: false

# Closed-loop simulation of each run.
sim:
  dt_s: 0.008333333333333333   # 1/120 s, fixed step
  duration_s: 60
  health:                      # a run leaving these bounds ends as "diverged"
    min_altitude_agl_ft: 500
    max_alpha_deg: 18
    min_nz_g: -0.5
    max_nz_g: 2.5
    max_rate_dps: 40           # body rates p, q, r

# The maneuver set U: every one is flown fault-free at every point and under every
# disturbance, to bound false alarms (J_f). `kind` selects the type:
#   level            trimmed level flight (autopilot holds altitude, heading, speed)
#   turn             bank_deg (0, 45], direction left|right, start_s, duration_s
#                    (null: hold the bank to the end, else roll back to wings level
#                    after it), roll_rate_dps (default 5)
#   pitch_doublet    piloted elevator doublet on top of the autopilot output:
#                    amplitude_deg, half_period_s, start_s
#   roll_doublet     piloted aileron doublet: amplitude_deg, half_period_s, start_s
#   altitude_change  delta_ft (+ climbs), vertical_speed_fpm (default 1500), start_s
#   heading_change   delta_deg in [-180, 180] (+ right), max_bank_deg (default 25), start_s
#   speed_change     delta_kt, start_s (autothrottle, constant altitude)
# start_s must lie inside sim.duration_s.
maneuvers:
  - id: level
    kind: level
  - id: turn_left_30          # the coordinated turns the jam faults are flown with
    kind: turn
    bank_deg: 30
    direction: left
    start_s: 12
    duration_s: 30            # roll out after 30 s
  - id: turn_right_30
    kind: turn
    bank_deg: 30
    direction: right
    start_s: 12
    duration_s: 30
  - id: pitch_doublet_2deg
    kind: pitch_doublet
    amplitude_deg: 2          # elevator, trailing edge down first
    half_period_s: 1.0
    start_s: 10
  - id: roll_doublet_5deg
    kind: roll_doublet
    amplitude_deg: 5          # aileron
    half_period_s: 1.0
    start_s: 10
  - id: climb_1000ft
    kind: altitude_change
    delta_ft: 1000
    vertical_speed_fpm: 1500
    start_s: 10
  - id: descend_1000ft
    kind: altitude_change
    delta_ft: -1000
    vertical_speed_fpm: 1500
    start_s: 10
  - id: heading_left_30
    kind: heading_change
    delta_deg: -30
    max_bank_deg: 25
    start_s: 10
  - id: heading_right_30
    kind: heading_change
    delta_deg: 30
    max_bank_deg: 25
    start_s: 10
  - id: speed_plus_15kt
    kind: speed_change
    delta_kt: 15
    start_s: 10

# The disturbance set D: every maneuver is flown under each of these.
#   turbulence: JSBSim model milspec | tustin; severity 0..7 is the MIL-F-8785C
#               probability-of-exceedance index (3 light, 4 moderate, 6 severe; above
#               2000 ft it alone sets the intensity); windspeed_20ft_kt matters
#               below 1000 ft (JSBSim reference: light 15, moderate 30, severe 45 kt)
#   gust:       discrete 1 - cos gust, amplitude_fps / 2 * (1 - cos(2 pi t / duration_s))
#               from start_s; axis vertical (+ up) | lateral (+ from the left) |
#               longitudinal (+ head-on)
#   sensor_noise_deg: std of white noise on the rod position measurement y
disturbances:
  - id: calm
    sensor_noise_deg: 0.02
  - id: light_turbulence
    turbulence: {model: milspec, severity: 3, windspeed_20ft_kt: 15}
    sensor_noise_deg: 0.02
  - id: moderate_turbulence_gust
    turbulence: {model: milspec, severity: 4, windspeed_20ft_kt: 30}
    gust: {start_s: 20, duration_s: 2, amplitude_fps: 15, axis: vertical}
    sensor_noise_deg: 0.02

# The fault set F: each fault is flown at every point with its one maneuver and
# with its disturbances (omit `disturbances` for all of them, else a list of ids).
# `kind` selects the fault, entering at the actuator from onset_s:
#   jam                    the rod freezes where it is at onset
#   bias                   amplitude_deg added to the command
#   runaway                rate_dps ramp added to the command
#   oscillation            amplitude_deg sine at frequency_hz added to the command
#   loss_of_effectiveness  fraction (0, 1] of the actuator gain lost
# onset_s + requirements.t_d_s must lie inside sim.duration_s.
faults:
  - id: jam_turn_left         # the paper's case: jam 2 s before the turn starts
    kind: jam
    onset_s: 10
    maneuver: turn_left_30
  - id: jam_turn_right
    kind: jam
    onset_s: 10
    maneuver: turn_right_30
  - id: bias_turn_left        # amplitude fault class: C_LF bisects its amplitude
    kind: bias
    amplitude_deg: 0.5
    onset_s: 10
    maneuver: turn_left_30

# The FDD system and its parameters eta.
fdd:
  residual:                   # paper eq. 26: r = a/k0 (s+k0)/(s+a) y - a/(s+a) u
    kind: actuator_first_order
    a_1ps: 10                 # residual filter pole a
    k0_1ps: 15.7              # linear actuator gain at the reference (63 ms)
  # kind: transfer_function instead takes y_num, y_den, u_num, u_den (descending
  # powers of s) and method (zoh | foh | bilinear | impulse).
  evaluation:                 # Narendra filter, paper eq. 8:
    alpha: 1.0                # theta = alpha |r| + beta int exp(-gamma (t - tau)) |r| dtau
    beta: 0.0                 # nominal: instantaneous |r| only (the paper's "none" row)
    gamma_1ps: 0.1
  threshold: null             # null: J_th = (1 + eps) J_f from the fault-free runs

# What the detector must achieve.
requirements:
  t_d_s: 5                    # detectability window after onset (J_d)
  eps: 0.05                   # margin: (1 + eps) J_f <= J_th <= (1 - eps) J_d
  detection_time_s: 2         # required worst-case detection time C_DT

# Tuning (stage "tune"): problems (17)-(20) by differential evolution on the stored
# traces. parameters: [lo, hi] to search, a number to fix; names alpha, beta,
# gamma (fdd.evaluation.gamma_1ps) and a (fdd.residual.a_1ps); names left out keep
# their fdd value.
tuning:
  parameters:
    alpha: [0.001, 1]
    beta: [0, 2]
    gamma: [0.001, 5]            # 1/s; short memories (gamma ~ 1) win on this maneuver set
  problems: [min_crb, min_cdt, min_clf, weighted]   # (17), (18), (19), (20); min_clf and
                                 # weighted bisect clf_fault's amplitude with new runs
  weights: [1.0, 10.0]           # (nu1 per s, nu2 per deg) of "weighted": 0.1 deg less
                                 # least-detectable bias is worth 1 s of detection time
  popsize: 15
  maxiter: 100
  tol: 1.0e-6
  polish: true
  workers: 1                     # parallel evaluations; -1: all cores
  clf_fault: bias_turn_left      # fault whose amplitude magnitude C_LF bisects
  clf_bracket: [0.005, 2.0]      # deg, for a bias: tuned detectors see 0.05 deg
  clf_rel_tol: 0.02

# Worst case (stage "worstcase"): global search over the continuous envelope
# with new simulations (the paper's Table 2).
worstcase:
  maxiter: 20
  popsize: 8
  refine: true

# Stages `fddflight campaign run` performs, in this order.
stages: [simulate, tune, worstcase, report]
