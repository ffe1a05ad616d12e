# Elevator servo-control (paper eq. 21-22) and elevator hinge-moment data of the
# project's A320 (fdda320), read by fddflight.plant.actuator.load_actuator_params and
# fddflight.plant.hinge.load_hinge_model. Every key is required; an unknown key is an
# error. SI units unless the key's suffix says otherwise. The source (or the reasoning,
# where no public source gives the number) is written beside each value.
#
# Architecture modelled: the paper's (Goupil 2010, Airbus) arrangement, one active
# servo-control per elevator side with the adjacent one in damping mode -- the A320's
# own arrangement (two servo-controls per elevator, one active, one damping).

# Rod <-> surface mapping: the rod is linear in surface angle through the horn lever arm,
#   rod displacement [m] = lever_arm_m * delta [rad],
#   rod speed [m/s]      = lever_arm_m * pi/180 * xdot [deg/s],
#   rod force [N]        = hinge moment [N m] / lever_arm_m (moment shared as in `hinge`).

actuator:
  # Paper sec. 5.1, eq. 24: k0 = k_ci k_p sqrt(dP(0)/dP_ref) = 15.7 1/s (63 ms). The paper
  # gives only the product; k_ci k_p = k0 / sqrt(dP0/dP_ref) = 9.064 1/s follows from the
  # two pressures below (ActuatorParams.k_ci_kp).
  k0_1ps: 15.7
  # Nominal differential supply pressure: 3000 psi, the A320's hydraulic system
  # pressure (Airbus A320 FCOM, Hydraulic: green, blue and yellow systems 3000 psi).
  # 3000 psi * 6894.757293168 Pa/psi. Return pressure neglected.
  dP0_Pa: 20684271.879504
  # Servo-valve reference differential pressure: 1000 psi, the standard rated-flow
  # pressure drop of flight-control servo-valves (rated flow quoted at 1000 psi / 70 bar
  # total valve drop, ISO 10770-1 / Moog catalogue convention).
  dP_ref_Pa: 6894757.293168
  # Effective piston area 30 cm^2: engineering assumption for a transport elevator
  # servo-control, giving a stall force S * dP0 = 62 kN at 3000 psi, i.e. a hinge-moment
  # capacity of 7.4 kN m per side with the lever arm below; at 275 KCAS (qbar 250 psf)
  # the full-travel hinge load is about 2/3 of it, so the surface blows down only near VD.
  piston_area_m2: 3.0e-3
  # Horn lever arm (hinge line to rod attachment) 0.12 m: engineering assumption, giving
  # a rod stroke of +/-36 mm for +/-0.3 rad and a rod speed of 0.105 m/s at the rate
  # limit, both typical of primary flight-control actuators.
  lever_arm_m: 0.12
  # Damping load of the adjacent servo-control in damping mode, k_d * v_rod^2 (paper
  # eq. 22). No public value: chosen so that the damping load at the rate limit
  # (v_rod = 0.105 m/s) is 5 % of the stall force (3.1 kN): 3102 N / 0.105^2 = 2.8e5.
  # For a 1 deg step (initial rate 15.7 deg/s, v_rod 0.033 m/s) it costs 0.25 % of gain.
  k_d_N_s2_per_m2: 280000.0
  # Surface travel: 30 deg trailing edge up (nose up) and 17 deg trailing edge down,
  # the A320's elevator deflections (Airbus A320 FCOM, Flight controls: elevator).
  # The JSBSim A320's FCS range is wider (-25..35 x 0.018 rad = -25.8..+36.1 deg), so
  # the trim's FCS path never clips before these stops.
  x_min_deg: -30.0
  x_max_deg: 17.0
  # Maximum surface rate at nominal pressure and no load, 50 deg/s: the middle of the
  # 40-60 deg/s typical of transport elevators (the JSBSim A320 has no rate limit). It
  # falls with the same sqrt pressure factor as the gain under an opposing load or a
  # pressure loss, and is never exceeded (see HydraulicActuator).
  rate_max_dps: 50.0

hinge:
  # Elevator area per side 43.4 ft^2: 26 % of the JSBSim A320 horizontal-tail area
  # (333.6 ft^2, A320.xml <htailarea>) shared by two sides, the fdd737's ratio (elevator
  # to tail area ratios of transports are 0.2-0.4, Sadraey, Aircraft Design, 2012).
  elevator_area_ft2: 43.4
  # Elevator chord aft of the hinge line: area per side / elevator span per side (about
  # 17.5 ft of the 20.4 ft tail half-span, A320 tail span 12.45 m) = 43.4 / 17.5 = 2.48 ft.
  elevator_chord_ft: 2.48
  # Tail arm l_t for the pitch-rate term: JSBSim A320 <htailarm> 44.4 ft.
  tail_arm_ft: 44.4
  # Downwash gradient, elliptic-wing estimate 2 CL_alpha / (pi A) (Etkin & Reid 1996,
  # sec. 2.3) with the JSBSim A320 lift slope CL_alpha = (0.73 - 0.25) / 0.09 = 5.33 /rad
  # (A320.xml CLalpha table, flaps 0) and A = 111.3^2 / 1317 = 9.41: 0.36.
  deps_dalpha: 0.36
  # Stabilizer incidence and zero-alpha downwash: taken as zero (tail at zero lift at
  # alpha = 0, delta = 0). The A320.xml has a Cm0 of +0.04 (flaps 0) that it does not
  # attribute to the tail; we do not either (an assumption, as for the fdd737).
  i_h_rad: 0.0
  eps0_rad: 0.0
  # Hinge-moment coefficients (per side, reference qbar S_e c_e, positive trailing edge
  # down). Ch0 = 0: symmetric tail section. Ch_alpha and Ch_delta: middle of the
  # typical ranges for a plain, aerodynamically balanced transport elevator with
  # c_e/c_h about 0.3 (Roskam, Airplane Design Part VI, 1987, ch. 10 (DATCOM method);
  # Etkin & Reid 1996, sec. 2.6): Ch_alpha -0.1..-0.3 /rad, Ch_delta -0.3..-0.6 /rad.
  # Chosen values, not a DATCOM computation for this geometry.
  Ch0: 0.0
  Ch_alpha_per_rad: -0.20
  Ch_delta_per_rad: -0.45
  # Load sharing: rod load = hinge moment per side * n_sides / (n_actuators_active *
  # lever_arm_m): two elevator sides, one active servo-control on each (paper's
  # active/damping arrangement), so each active rod carries one side's hinge moment.
  n_sides: 2
  n_actuators_active: 2
