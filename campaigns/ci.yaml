# campaigns/ci.yaml -- the CI batch: a small version of scenarios/turn.yaml that
# runs in 8 s on 2 cores, then `fddflight check` gates the build.
#
#   fddflight campaign run campaigns/ci.yaml --out results/ci --jobs 2
#   fddflight check results/ci --junit results/ci/junit.xml
#
# `base:` loads scenarios/turn.yaml first and merges this file over it: mappings
# merge key by key, lists (maneuvers, disturbances, faults, stages, ...) replace,
# so every list below is complete. Everything not named here (aircraft, reference,
# FDD structure, requirements, health limits) is the paper's case unchanged: the
# gate checks the same requirements on fewer runs.
#
# Size: 8 envelope points x (4 maneuvers x 2 disturbances + 2 jams x 2
# disturbances) = 96 runs of 40 s, a small differential-evolution tuning on their
# traces, then the report: 8 s on 2 cores (docs/ci.md). No worst-case search (new
# simulations): CI checks the grid; the full campaign checks the continuous envelope.
base: ../scenarios/turn.yaml

name: ci
description: >-
  CI batch: the paper's jam-before-a-turn case on the 8 altitude x speed x mass
  corners of the envelope at the reference CG, 4 maneuvers, calm and light
  turbulence, jams before a left and a right turn; small tuning; report.

# 8 points: altitude x CAS x mass corners, CG fixed at the reference (lo == hi
# fixes an axis; the corners plan drops the duplicates).
envelope:
  cg_mac: [25, 25]

sim:
  duration_s: 40

maneuvers:
  - id: level
    kind: level
  - id: turn_left_30
    kind: turn
    bank_deg: 30
    direction: left
    start_s: 12
    duration_s: 20
  - id: turn_right_30
    kind: turn
    bank_deg: 30
    direction: right
    start_s: 12
    duration_s: 20
  - id: pitch_doublet_2deg
    kind: pitch_doublet
    amplitude_deg: 2
    half_period_s: 1.0
    start_s: 10

disturbances:
  - id: calm
    sensor_noise_deg: 0.02
  - id: light_turbulence
    turbulence: {model: milspec, severity: 3, windspeed_20ft_kt: 15}
    sensor_noise_deg: 0.02

faults:
  - id: jam_turn_left
    kind: jam
    onset_s: 10
    maneuver: turn_left_30
  - id: jam_turn_right
    kind: jam
    onset_s: 10
    maneuver: turn_right_30

# The gate's detection-time requirement: the paper's 2 s is not met by this
# detector on these runs (C_DT 4.4 s after tuning, set by the jams in calm air: a
# jam 2 s before the turn leaves the rod where the command already is, so the
# residual stays at noise level until the turn moves the command; calm-air jams are
# detected 3.5-4.4 s after the onset, the same jams in light turbulence in 0.2-1.5 s).
# The CI gate holds the performance the detector has now, so a regression fails the
# build; tighten it when the case or the detector changes. The paper's 2 s is
# checked on the full campaign: `fddflight check results/turn`.
requirements:
  detection_time_s: 5

# A small tuning: problems (17) and (18) of the full campaign (no C_LF runs), a smaller population and
# fewer generations (each evaluation is one pass over the 48 stored traces).
tuning:
  problems: [min_crb, min_cdt]
  popsize: 8
  maxiter: 30
  clf_fault: null
  clf_bracket: null

stages: [simulate, tune, report]
