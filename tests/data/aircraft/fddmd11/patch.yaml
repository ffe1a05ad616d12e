# A third transport from a data folder only (docs/aircraft.md, worked example):
# JSBSim's bundled McDonnell Douglas MD-11 (aircraft/MD11/MD11.xml of the installed
# jsbsim package), patched at run time like the fdd737 and the fdda320.

base_model: MD11
name: fddmd11

elevator:
  # MD11.xml <channel name="Pitch">: "Elevator Control" (range -0.35..0.30 rad) writes
  # fcs/elevator-pos-rad.
  channel: Pitch
  component: Elevator Control
  fcs_output: fcs/elevator-fcs-rad
  external_input: fcs/elevator-ext-rad
  select: fcs/elevator-external

aileron:
  # MD11.xml "Left Aileron Control" range +/-0.35 rad = 20.05 deg.
  deg_per_norm: 20.053523

# MD11.xml chord 21.52 ft (258.24 in), AERORP x = 1325.5 in at the quarter chord:
# LEMAC = 1325.5 - 0.25 * 258.24 = 1260.94 in.
mac:
  chord_in: 258.24
  lemac_in: 1260.94

# Forward and aft cabin stations (MD11.xml CG and AERORP at 1325.5 in; the 61.6 m
# fuselage's cabin spans roughly 300-2200 in).
payload:
  forward: {x_in: 500.0, y_in: 0.0, z_in: 0.0}
  aft:     {x_in: 2100.0, y_in: 0.0, z_in: 0.0}

# Fuel fixed at the stock contents of the four tanks (MD11.xml, 4925.8 lb each).
fuel_lbs: [4925.8, 4925.8, 4925.8, 4925.8]

configuration:
  gear:       {command: gear/gear-cmd-norm, position: gear/gear-pos-norm, value: 0.0}
  flaps:      {command: fcs/flap-cmd-norm, position: fcs/flap-pos-norm, value: 0.0}
  speedbrake: {command: fcs/speedbrake-cmd-norm, position: fcs/speedbrake-pos-norm, value: 0.0}

strip: [input, output]
