# The paper's case on a third transport from data folders only (docs/aircraft.md):
# JSBSim's MD-11 (tests/data/aircraft/fddmd11/, found through $FDDFLIGHT_AIRCRAFT_PATH).
base: ../../scenarios/turn.yaml
name: turn_md11
aircraft: fddmd11
reference: {altitude_ft: 28750, cas_kt: 295, mass_t: 210, cg_mac: 25}
envelope:
  altitude_ft: [26000, 31500]
  cas_kt: [280, 310]
  mass_t: [190, 230]
  cg_mac: [20, 30]
