# Control-law gains of the fdd737 (fddflight.plant.control.ControlGains, every key
# required, unknown keys refused). Units are in the names. Tuned by hand on the
# closed loop over scenarios/turn.yaml's envelope (tests/test_plant_closed_loop.py,
# tests/test_plant_turn.py); docs/aircraft.md says how to tune them for another model.
#
# Schedule: the two elevator gains are in degrees of elevator per unit of error at
# the run's trimmed dynamic pressure and scale with qbar_trim / qbar (elevator
# effectiveness grows with qbar). The other loops are not scheduled: over the
# envelope of scenarios/turn.yaml their gain and phase margins change little.

# altitude -> vertical-speed command (1/s) and its limit (ft/s): 25 ft/s = 1500 fpm
altitude_to_vs_1ps: 0.12
max_vs_fps: 25.0
# flight-path error -> pitch-attitude command, PI (rad/rad, 1/s), limit +/-0.17 rad
gamma_to_pitch: 1.6
gamma_to_pitch_int_1ps: 0.5
max_pitch_offset_rad: 0.17
# pitch command rate limit: 0.5 deg/s, about 0.1 g at these speeds
max_pitch_cmd_rate_rps: 0.008726646259971648
# pitch attitude and pitch rate -> elevator (deg/rad, deg/(rad/s)) at qbar_trim
pitch_to_elevator_deg_per_rad: 130.0
q_to_elevator_deg_per_rps: 110.0
# bank -> aileron, PI, with bank-rate damping (normalised command per rad, rad s, rad/s)
bank_to_aileron_per_rad: 3.0
bank_to_aileron_int_per_rad_s: 1.0
p_to_aileron_per_rps: 1.5
# sideslip -> rudder, PI (normalised per rad, per rad s)
beta_to_rudder_per_rad: 4.0
beta_to_rudder_int_per_rad_s: 2.0
# CAS -> throttle, PI (per kt, per kt s)
cas_to_throttle_per_kt: 0.03
cas_to_throttle_int_per_kt_s: 0.006
# heading mode: heading error -> bank command (rad/rad), roll-rate limit 5 deg/s
heading_to_bank: 1.2
max_roll_rate_rps: 0.08726646259971647
# the outer loops (altitude, sideslip, speed) run at 30 Hz, the inner every step
outer_rate_hz: 30.0
