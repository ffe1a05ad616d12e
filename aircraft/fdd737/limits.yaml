# Physical limits of the fdd737 (JSBSim's 737 as patched here). Scenario validation
# refuses an envelope or reference outside them, naming the aircraft and the limit.
# Each pair is [lo, hi].

# Pressure altitude: 1000 ft (the health check ends a run below 500 ft AGL) to
# 41000 ft, the 737NG's maximum operating altitude (FAA type certificate data sheet
# A16WE).
altitude_ft: [1000, 41000]
# Calibrated airspeed: 150 kt (clean, above the stall at the heaviest mass) to 340 kt,
# the 737NG's VMO (FAA TCDS A16WE).
cas_kt: [150, 340]
# Mass: the JSBSim model's empty weight (737.xml emptywt 83000 lb = 37.6 t) plus the
# fixed fuel of patch.yaml (4000 lb = 1.8 t) is 39.5 t; 42 t leaves payload for the
# CG range. 82 t: just below the 737-900ER's maximum take-off weight (85.1 t, Boeing
# 737 Airplane Characteristics for Airport Planning). Trim measured at the corners of
# scenarios/turn.yaml (42 and 82 t, tests/test_plant_trim.py).
mass_t: [42, 82]
# CG: 10-35 % MAC, the range kept since the project's first scenario (the 16 corners
# at 20 and 30 % trim, tests/test_plant_trim.py).
cg_mac: [10, 35]
