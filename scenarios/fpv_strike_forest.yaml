# FPV strike over forest canopy (seed: slam_navigation.txt, Worked Example 1): a multirotor launches from
# the platoon position, climbs to 120 m AGL and flies 2 km one way to the target in 5 minutes; no loop
# closure. Poor features (forest canopy). The camera looks straight down.
name: fpv_strike_forest
description: "FPV strike, 2 km one-way over forest canopy, 5 min, 120 m AGL, no loop closure"
seed: 11
terrain:
  kind: forest_canopy
  seed: 11
  params: {}
trajectory:
  vehicle: multirotor
  altitude_reference: agl
  start: {position_m: [0.0, 0.0], altitude_m: 40.0, heading_deg: 60.0, speed_mps: 0.0}
  acceleration_mps2: 1.0
  vertical_speed_mps: 2.5
  segments:
    - {kind: climb, name: launch_climb, altitude_m: 120.0, speed_mps: 7.0}
    - {kind: straight, name: ingress, length_m: 1800.0, speed_mps: 7.0}
    - {kind: hover, name: target, duration_s: 15.0}
camera:
  mode: 2028x1520
  lens_mm: 6
  fps: 30
  mount: nadir
sensors:
  imu: {rate_hz: 200}
  barometer: {rate_hz: 25}
navigator: {kind: reference_vo}
gate:
  criteria: ["coverage >= 0.95"]
