# Physical limits of the fdda320 (JSBSim's A320 as patched here). Scenario validation
# refuses an envelope or reference outside them. Each pair is [lo, hi].

# Pressure altitude: 1000 ft to 39800 ft, the A320's maximum operating altitude
# (EASA type certificate data sheet TCDS.A.064, A320 family).
altitude_ft: [1000, 39800]
# Calibrated airspeed: 150 kt to 350 kt, the A320's VMO (EASA TCDS.A.064).
cas_kt: [150, 350]
# Mass: the JSBSim model's empty weight (A320.xml emptywt 111000 lb = 50.3 t) plus the
# fixed fuel of patch.yaml (4000 lb = 1.8 t) is 52.2 t; at 53.5 t the aft station's
# payload first reaches 30 % MAC, so 54 t. Upper: 78 t, the A320-200's highest
# maximum take-off weight variant (Airbus A320 Aircraft Characteristics - Airport and
# Maintenance Planning, weight variants up to 78 t).
mass_t: [54, 78]
# CG: 18-32 % MAC: what the two payload stations reach at 54 t (18.4-31.7 % MAC with
# all the payload forward or aft), rounded inwards.
cg_mac: [18, 32]
