# Elevator servo-control (paper eq. 21-22) and elevator hinge-moment data of the
# project's 737 (fdd737), read by fddflight.plant.actuator.load_actuator_params and
# fddflight.plant.hinge.load_hinge_model. Every key is required; an unknown key is an
# error. SI units unless the key's suffix says otherwise. The source (or the reasoning,
# where no public source gives the number) is written beside each value.
#
# Architecture modelled: the paper's (Goupil 2010, Airbus-style) arrangement, one active
# servo-control per elevator side with the adjacent one in damping mode. (The real
# 737NG drives both elevators through a torque tube with two active PCUs on hydraulic
# systems A and B; we follow the paper, not the 737, here.)
#
# Rod <-> surface mapping: the rod is linear in surface angle through the horn lever arm,
#   rod displacement [m] = lever_arm_m * delta [rad],
#   rod speed [m/s]      = lever_arm_m * pi/180 * xdot [deg/s],
#   rod force [N]        = hinge moment [N m] / lever_arm_m (moment shared as in `hinge`).

actuator:
  # Paper sec. 5.1, eq. 24: k0 = k_ci k_p sqrt(dP(0)/dP_ref) = 15.7 1/s (63 ms). The paper
  # gives only the product; k_ci k_p = k0 / sqrt(dP0/dP_ref) = 9.064 1/s follows from the
  # two pressures below (ActuatorParams.k_ci_kp).
  k0_1ps: 15.7
  # Nominal differential supply pressure: 3000 psi, the 737 (and most transport)
  # hydraulic system pressure (Boeing 737 FCOM, Hydraulics: systems A and B 3000 psi).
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
  # Surface travel +/-0.3 rad (= 17.1887 deg): the JSBSim 737 pitch channel's
  # aerosurface_scale range (737.xml, "Elevator Control"); Python applies it after the
  # hand-over (the trim refuses a point trimmed at a stop).
  x_min_deg: -17.188733853924695
  x_max_deg: 17.188733853924695
  # Maximum surface rate at nominal pressure and no load, 50 deg/s: the middle of the
  # 40-60 deg/s typical of transport elevators (the JSBSim 737 has no rate limit). It
  # falls with the same sqrt pressure factor as the gain under an opposing load or a
  # pressure loss, and is never exceeded (see HydraulicActuator).
  rate_max_dps: 50.0

hinge:
  # Elevator area per side 45 ft^2: 26 % of the JSBSim 737 horizontal-tail area
  # (348 ft^2, 737.xml <htailarea>) shared by two sides (0.26 * 348 / 2 = 45.2); elevator
  # to tail area ratios of transports are 0.2-0.4 (Sadraey, Aircraft Design, 2012,
  # ch. 12); 25-30 % taken for the 737-800 class.
  elevator_area_ft2: 45.0
  # Elevator mean chord aft of the hinge line, the hinge-moment reference chord: area per
  # side / elevator span per side (about 20 ft of the 23.5 ft tail half-span of the
  # 737NG, 47.1 ft tail span) = 45 / 20 = 2.25 ft, i.e. c_e/c_h = 0.30 of the 7.4 ft mean
  # tail chord (348 ft^2 / 47.1 ft).
  elevator_chord_ft: 2.25
  # Tail arm l_t for the pitch-rate term q l_t / V: JSBSim 737 <htailarm> 48.04 ft.
  tail_arm_ft: 48.04
  # Downwash gradient: elliptic-wing estimate deps/dalpha = 2 CL_alpha / (pi A)
  # (Etkin & Reid, Dynamics of Flight, 1996, sec. 2.3; Nelson, Flight Stability and
  # Automatic Control, 1998, ch. 2) with the JSBSim 737 lift slope CL_alpha = 4.35 /rad
  # (737.xml CLalpha table, 0.20 at 0 rad to 1.20 at 0.23 rad) and aspect ratio
  # A = 94.7^2 / 1171 = 7.66: 2 * 4.35 / (pi * 7.66) = 0.36.
  deps_dalpha: 0.36
  # Stabilizer incidence and zero-alpha downwash. The JSBSim 737 has no stabilizer
  # (trim is on the elevator) and no Cm0: its pitching moment vanishes at alpha = 0,
  # delta = 0, i.e. the implied tail is at zero lift there, so i_h - eps0 = 0.
  i_h_rad: 0.0
  eps0_rad: 0.0
  # Hinge-moment coefficients (per side, reference qbar S_e c_e, positive trailing edge
  # down). Ch0 = 0: symmetric tail section. Ch_alpha and Ch_delta: middle of the
  # typical ranges for a plain, aerodynamically balanced transport elevator with
  # c_e/c_h = 0.3 (Roskam, Airplane Design Part VI, 1987, ch. 10 (DATCOM method);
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
