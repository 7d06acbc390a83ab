# CI-short variant of fpv_strike_forest: the end of the launch climb and the start of the ingress,
# 15 s at a quarter of the resolution.
# What it shows (measured 2026-12-18, `harness run scenarios/fpv_strike_forest_short.yaml`, reference VO):
# a scale a barometer cannot give over closed canopy. The reference VO tracks 97 % of the frames (coverage
# 0.973) but its map is metric on the crowns, not the ground: 110 m of barometric height over a canopy 24 m
# high on average makes the scale 1.17 (frame_conventions fails), anchored ATE 8.2 m (7.7 % of 106 m), its
# covariance 77x over-confident on it (NEES 231: it assumes the fitted ground within ground_sigma_m = 3 m of the
# take-off ground, and a closed canopy puts it some 20 m up),
# 5 unflagged jumps; the gate FAILS, as it should for a navigator whose metres are 17 % long. (Before the
# map's gravity took the VO's first levelling, 21a7ac4: scale 1.23, 12.1 %, NEES 57.)
name: fpv_strike_forest_short
description: "FPV strike over forest canopy, CI-short: 15 s of climb-out and ingress at 1/4 resolution"
seed: 11
terrain:
  kind: forest_canopy
  seed: 11
  params: {}
trajectory:
  vehicle: multirotor
  altitude_reference: agl
  start: {position_m: [0.0, 0.0], altitude_m: 110.0, heading_deg: 60.0, speed_mps: 7.0}
  vertical_speed_mps: 2.5
  segments:
    - {kind: climb, name: launch_climb, altitude_m: 120.0, speed_mps: 7.0}
    - {kind: straight, name: ingress, duration_s: 11.0, speed_mps: 7.0}
camera:
  mode: 2028x1520
  lens_mm: 6
  fps: 30
  render_scale: 0.25
sensors:
  imu: {rate_hz: 200}
navigator: {kind: reference_vo}
gate:
  criteria: ["coverage >= 0.95"]
