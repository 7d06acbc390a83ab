# CI-short variant of isr_orbit_boreal: 20 s of the same 3 km orbit at 1/4 resolution (no loop closure).
name: isr_orbit_boreal_short
description: "ISR orbit over boreal terrain, CI-short: 20 s of the 3 km orbit at 1/4 resolution"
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
    - {kind: orbit, name: orbit, radius_m: 3000.0, period_s: 360.0, duration_s: 20.0, direction: left}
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
