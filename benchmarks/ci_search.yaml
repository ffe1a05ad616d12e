# benchmarks/ci_search.yaml -- the CI batch (campaigns/ci.yaml) plus what simulates
# after the campaign: C_LF of a bias (problem min_clf, bisection with new runs) and a
# small worst-case search. Used by benchmarks/bench_early_stop.py to measure the
# early stop of search runs (fddflight.execution.stop): 8 points x (4 maneuvers x 2
# disturbances + 3 faults x 2 disturbances) = 112 grid runs of 40 s.
base: ../campaigns/ci.yaml

name: ci_search

faults:
  - id: jam_turn_left
    kind: jam
    onset_s: 10
    maneuver: turn_left_30
  - id: jam_turn_right
    kind: jam
    onset_s: 10
    maneuver: turn_right_30
  - id: bias_turn_left
    kind: bias
    amplitude_deg: 0.5
    onset_s: 10
    maneuver: turn_left_30

tuning:
  problems: [min_crb, min_cdt, min_clf]
  popsize: 8
  maxiter: 30
  clf_fault: bias_turn_left
  clf_bracket: [0.005, 2.0]
  clf_rel_tol: 0.02

worstcase:
  maxiter: 5
  popsize: 4
  refine: true

stages: [simulate, tune, worstcase]
