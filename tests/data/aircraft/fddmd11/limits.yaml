# Physical limits of the fddmd11 (worked example; see docs/aircraft.md).
# Altitude: MD-11 maximum operating altitude 43000 ft (FAA TCDS A22WE).
altitude_ft: [1000, 43000]
# CAS: MD-11 VMO 365 kt (FAA TCDS A22WE).
cas_kt: [150, 365]
# Mass: JSBSim empty weight 378300 lb (171.6 t) + fixed fuel 19703 lb (8.9 t) = 180.5 t;
# upper 286 t, the MD-11's maximum take-off weight (630500 lb, FAA TCDS A22WE).
mass_t: [185, 286]
# CG: the range the two payload stations reach at 185 t and above, rounded inwards.
cg_mac: [15, 35]
