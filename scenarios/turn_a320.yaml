# scenarios/turn_a320.yaml -- the paper's case on the paper's aircraft class: JSBSim's
# Airbus A320 (aircraft/fdda320/), the same maneuver, disturbance and fault sets, FDD
# structure, requirements, tuning and worst-case options as scenarios/turn.yaml (this
# file is merged over it: only the keys below differ).
#
#   fddflight campaign run scenarios/turn_a320.yaml

base: turn.yaml

name: turn_a320             # results go to results/turn_a320/
description: >-
  Elevator actuator jam before a coordinated turn on the A320 ("Optimization based
  tuning of fault detection and diagnosis systems for safety critical systems",
  section 5): N = 16 envelope corners around an A320 cruise condition, the ten
  validation maneuvers, three disturbance levels, jam before a left and a right turn,
  a bias fault class for C_LF.
aircraft: fdda320           # JSBSim's A320, patched (aircraft/fdda320/)

# An A320 cruise condition: FL277, 280 KCAS (Mach 0.71), 66 t, 25 % MAC.
reference:
  altitude_ft: 27750
  cas_kt: 280
  mass_t: 66
  cg_mac: 25

# The paper's envelope sizes: altitude 5500 ft, airspeed 30 kt, CG 10 % MAC. Mass: the
# paper's 40 t range does not fit the A320 (the JSBSim model's empty weight plus the
# fixed fuel is 52.2 t and its maximum take-off weight 78 t), so the widest physical
# range is flown: 54-78 t (24 t; 54 t is the lightest mass whose payload reaches
# 30 % MAC, aircraft/fdda320/limits.yaml).
envelope:
  altitude_ft: [25000, 30500]
  cas_kt: [265, 295]
  mass_t: [54, 78]
  cg_mac: [20, 30]
