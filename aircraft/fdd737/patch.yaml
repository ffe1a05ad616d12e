# The project's patch of JSBSim's bundled Boeing 737 for fault-detection work.
# fddflight.plant.aircraft applies it at run time to the installed jsbsim package's
# aircraft/737/737.xml (no JSBSim file is committed here) and caches the result,
# keyed by the jsbsim version and the hash of this file and of the builder.
# docs/aircraft.md describes every key.

base_model: 737          # folder under jsbsim.get_default_root_dir()/aircraft
name: fdd737             # must equal this folder's name

elevator:
  # The stock pitch channel (737.xml <channel name="Pitch">) ends in the component
  # "Elevator Control", which writes fcs/elevator-pos-rad; we rename that output and
  # put a switch in front of the aerodynamics: FCS path during trim, Python's
  # actuator position after the hand-over (fcs/elevator-external = 1). The surface
  # limits Python applies after the hand-over are actuator.yaml's x_min_deg/x_max_deg.
  channel: Pitch
  component: Elevator Control
  fcs_output: fcs/elevator-fcs-rad
  external_input: fcs/elevator-ext-rad
  select: fcs/elevator-external

aileron:
  # Aileron surface travel per unit normalised command: the stock "Left Aileron
  # Control" range +/-0.35 rad (737.xml) = 20.05 deg; converts a roll doublet's
  # amplitude in degrees to the normalised command.
  deg_per_norm: 20.053523

# Mean aerodynamic chord: the stock file gives chord 12.31 ft (147.72 in) and the
# aerodynamic reference point AERORP at x = 625 in. AERORP is at the quarter chord of
# the MAC, so the MAC leading edge is LEMAC = 625 - 0.25 * 147.72 = 588.07 in, and
#   cg_mac [%] = 100 * (x_cg - LEMAC) / MAC.
mac:
  chord_in: 147.72
  lemac_in: 588.07

# Payload as two point masses, fore and aft of the wing box (cabin stations), so that
# mass and CG are set independently and pitch/yaw inertia grow with payload
# (JSBSim adds m * r^2 of each point mass about the CG).
payload:
  forward: {x_in: 350.0, y_in: 0.0, z_in: 0.0}
  aft:     {x_in: 900.0, y_in: 0.0, z_in: 0.0}

# Fuel is held fixed so that mass and CG are the only mass-properties variables.
# The stock tanks sit forward of the CG (x = 480-520 in); 4000 lb total, split
# evenly between the wing tanks, centre tank empty.
fuel_lbs: [2000.0, 2000.0, 0.0]

# Cruise configuration, held from the initial condition through trim and every run.
# JSBSim's initial condition leaves the gear extended (gear-pos-norm 1: about 40 % of
# the cruise drag at 275 KCAS); command and position are both set to `value` before
# the trim, the trim checks them, every trace logs the three positions
# (gear_pos_norm, flap_pos_norm, speedbrake_pos_norm) and the health check ends a run
# whose configuration departs from them. Property names: the stock 737.xml kinematic
# components "Gear Control", "Flaps Control" and "Flight Spoilers Control".
configuration:
  gear:       {command: gear/gear-cmd-norm, position: gear/gear-pos-norm, value: 0.0}
  flaps:      {command: fcs/flap-cmd-norm, position: fcs/flap-pos-norm, value: 0.0}
  speedbrake: {command: fcs/speedbrake-cmd-norm, position: fcs/speedbrake-pos-norm, value: 0.0}

# Elements stripped from the stock file: its telnet/UDP sockets (ports 5137/5139).
strip: [input, output]
