# ISR orbit over structured boreal terrain (seed: slam_navigation.txt, Worked Example 2): the Fischer 26
# VTOL in cruise flies a 3 km-radius orbit with a 6-minute period (52.4 m/s, bank 5.3 deg), 5 laps,
# 30 minutes, returning over the same ground every lap (loop closures). 300 m AGL.
name: isr_orbit_boreal
description: "ISR orbit, 3 km radius, 6 min period, 5 laps (30 min), 300 m AGL over boreal terrain"
seed: 23
terrain:
  kind: boreal
  seed: 23
  params: {relief_m: 14.0}
trajectory:
  vehicle: vtol
  altitude_reference: agl
  start: {position_m: [0.0, -3000.0], altitude_m: 300.0, heading_deg: 90.0, speed_mps: 52.36}
  segments:
    - {kind: orbit, name: orbit, radius_m: 3000.0, period_s: 360.0, laps: 5, direction: left}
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
