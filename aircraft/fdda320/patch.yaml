# The project's patch of JSBSim's bundled Airbus A320 (aircraft/A320/A320.xml of the
# installed jsbsim package; no JSBSim file is committed here), built at run time like
# the fdd737. docs/aircraft.md describes every key.

base_model: A320         # folder under jsbsim.get_default_root_dir()/aircraft
name: fdda320            # must equal this folder's name

elevator:
  # A320.xml <channel name="Pitch"> ends in "Elevator Control" (aerosurface_scale,
  # gain 0.018, range -25..35, output fcs/elevator-pos-rad): redirected as for the 737.
  channel: Pitch
  component: Elevator Control
  fcs_output: fcs/elevator-fcs-rad
  external_input: fcs/elevator-ext-rad
  select: fcs/elevator-external

aileron:
  # A320.xml "Left Aileron Control": range -20..15 times gain 0.02 = -0.40..+0.30 rad;
  # the mean travel 0.35 rad = 20.05 deg per unit command converts a roll doublet.
  deg_per_norm: 20.053523

# MAC: A320.xml chord 14.1 ft (169.2 in) and AERORP x = 672 in, taken as the quarter
# chord of the MAC: LEMAC = 672 - 0.25 * 169.2 = 629.7 in.
mac:
  chord_in: 169.2
  lemac_in: 629.7

# Payload point masses at the forward and aft cabin (A320.xml: nose gear at x = 196 in,
# CG and AERORP at 672 in; the cabin of the 37.6 m fuselage spans roughly 200-1250 in).
payload:
  forward: {x_in: 300.0, y_in: 0.0, z_in: 0.0}
  aft:     {x_in: 1100.0, y_in: 0.0, z_in: 0.0}

# Fuel held fixed, as for the fdd737: 4000 lb split between the two wing tanks
# (A320.xml tanks 0 and 1, x = 600 in, 23940 lb capacity each; stock contents 15000 lb).
fuel_lbs: [2000.0, 2000.0]

# Cruise configuration (A320.xml kinematic components "Gear Control", "Flaps
# Control" with its normaliser "Flap position normalized", and "Speedbrake").
configuration:
  gear:       {command: gear/gear-cmd-norm, position: gear/gear-pos-norm, value: 0.0}
  flaps:      {command: fcs/flap-cmd-norm, position: fcs/flap-pos-norm, value: 0.0}
  speedbrake: {command: fcs/speedbrake-cmd-norm, position: fcs/speedbrake-pos-norm, value: 0.0}

# The stock A320.xml has no <input>/<output> sockets; nothing else is stripped.
strip: [input, output]
