# The paper's multi-altitude VTOL mission (seed: orbslam3_multi_altitude_uav_evaluation.md): steps at
# 250, 200, 150 and 100 m AGL at about 85 km/h (23.6 m/s) over mixed terrain with relief, with loiter
# turns (radius 300 m) between the steps in which the vehicle descends to the next altitude. Each step
# is a 3 km leg; a loiter turns 540 deg so that the legs go back and forth over one strip of ground.
# (The paper's camera was a 1440x1080 global-shutter Blackfly S; this flies the IMX477 of the harness.)
name: vtol_stepped_altitude
description: "Stepped descent 250/200/150/100 m AGL at 85 km/h with loiter turns between steps"
seed: 5
terrain:
  kind: boreal
  seed: 5
  params: {relief_m: 50.0}
trajectory:
  vehicle: vtol
  altitude_reference: agl
  start: {position_m: [-1500.0, 0.0], altitude_m: 250.0, heading_deg: 90.0, speed_mps: 23.6}
  segments:
    - kind: stepped_descent
      name: step
      altitudes_m: [250.0, 200.0, 150.0, 100.0]
      leg_length_m: 3000.0
      speed_mps: 23.6
      loiter_radius_m: 300.0
      loiter_turn_deg: 540.0
      direction: left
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
