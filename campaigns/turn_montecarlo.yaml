# campaigns/turn_montecarlo.yaml -- statistical verification of the paper's case:
# independent draws of turbulence, gusts and sensor noise for the nominal and every
# tuned eta, each with its grid threshold (docs/montecarlo.md).
#
#   fddflight campaign run scenarios/turn.yaml             # the grid, tuning, ... first
#   fddflight campaign run campaigns/turn_montecarlo.yaml  # then the draws: results/turn/montecarlo/
#   fddflight check results/turn                           # gates the two bounds below too
#
# `base:` loads scenarios/turn.yaml and merges this file over it. The montecarlo
# section and the two requirements do not change what the grid simulates, so this
# file uses the same results folder (results/turn) as the base and adds only the draws.
#
# Size: 16 corners x (10 maneuvers x 3 disturbances + 2 jams x 3 disturbances) x 5
# draws = 2880 runs of 60 s (2400 fault-free = 40 flight hours, 480 jams); about
# 2.5 min of simulation on 2 quiet cores, 1.5 GB of traces.
base: ../scenarios/turn.yaml

montecarlo:
  draws: 5                   # per point and case; raising it keeps the draws already flown
  points: {plan: grid}       # the 16 corners (or {plan: lhs, n: N})
  confidence: 0.95           # of every bound (the one-sided upper bounds are gated)
  faults: [jam_turn_left, jam_turn_right]   # the paper's case (the bias is the C_LF class)
  gust:                      # moderate_turbulence_gust gets a new gust per draw
    start_s: [5, 55]
    duration_s: [1, 4]
    amplitude_fps: [-25, 25]

requirements:
  max_false_alarm_per_hour: 0.1   # 95 % upper bound of false alarms per flight hour
  max_missed_probability: 0.01    # 95 % upper bound of P(no detection within t_d)

stages: [montecarlo, report]
