# The paper's experiment (seed: orbslam3_multi_altitude_uav_evaluation.md) made small enough for a
# 2-core machine, flown by real ORB-SLAM3: four straight 300 m legs at 250, 200, 150 and 100 m AGL at
# 85 km/h (23.6 m/s) over boreal terrain with 50 m of relief, joined by 180-degree loiters of 100 m
# radius in which the vehicle descends 50 m (the full mission flies 3 km legs and 540-degree loiters).
# The camera imitates the paper's (FLIR Blackfly S, 1440x1080 monochrome global shutter, 1.8 mm lens:
# 108 x 92 deg, pinhole model, 16 Hz) with the harness's IMX477 pipeline: the 2028x1520 mode at half
# resolution (1014x760, 1.24x coarser than 1440x1080), a 2.3 mm lens (107 x 90 deg), no rolling shutter,
# no colour filter, grey output, 16 fps; exposure, motion blur, noise and vignetting stay on.
# `benchmarks/paper_experiment.py --json` flies it under the NL / GS / LR protocols (docs/orbslam3.md).
name: vtol_stepped_altitude_orbslam3
description: "Paper experiment, short: 300 m legs at 250/200/150/100 m AGL, 180 deg loiters, paper-like camera"
seed: 5
terrain:
  kind: boreal
  seed: 5
  params: {relief_m: 50.0}
trajectory:
  vehicle: vtol
  altitude_reference: agl
  vertical_speed_mps: 5.0
  start: {position_m: [-150.0, 0.0], altitude_m: 250.0, heading_deg: 90.0, speed_mps: 23.6}
  segments:
    - kind: stepped_descent
      name: step
      altitudes_m: [250.0, 200.0, 150.0, 100.0]
      leg_length_m: 300.0
      speed_mps: 23.6
      loiter_radius_m: 100.0
      loiter_turn_deg: 180.0
      direction: left
camera:
  mode: 2028x1520
  lens_mm: 2.3
  fps: 16
  render_scale: 0.5
  output: grey
  effects:
    rolling_shutter: {enabled: false}
    noise: {bayer: false}
sensors:
  imu: {rate_hz: 200}
  barometer: {rate_hz: 25}
navigator: {kind: orbslam3}
recording: {enabled: false}
score: {align: sim3}
gate:
  criteria: ["coverage >= 0.8"]
