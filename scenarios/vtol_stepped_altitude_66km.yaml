# The paper's whole mission at its length (seed: orbslam3_multi_altitude_uav_evaluation.md, "a continuous
# 66.48 km mission ... at a cruise speed of approximately 85 km/hr", four altitude segments, Fig. 2's
# stepped descent): four straight 14.5 km legs at 250, 200, 150 and 100 m AGL joined by 540-degree
# loiters of 300 m radius in which the vehicle descends 50 m, 66.48 km in 2,814 s (46 min 54 s),
# 84,430 frames at 30 fps through the product's camera (IMX477, 6 mm, full resolution, default effects).
# Terrain: the paper's fragmented urban grid on a hillside (preset baguashan_town) with 100 m between
# the lowest and the highest ground, as vtol_stepped_altitude_paper.yaml, which flies the paper's
# 1.25 km segments of this mission for the fidelity report.
#
# Too long for one machine: a live run here is about 20 h (docs/scaling.md, measured per frame and
# multiplied out). Render it on Ray workers into the frame cache, then fly the cache in order:
#   harness run scenarios/vtol_stepped_altitude_66km.yaml --out runs/66km --render-workers 32
# (embedded Ray on one machine, or an existing cluster: docs/scaling.md). On a cluster, auto-exposure
# off (camera.effects.exposure.auto: false) lets the camera model run on the workers too.
name: vtol_stepped_altitude_66km
description: "The paper's 66.48 km stepped-altitude mission (250/200/150/100 m AGL at 85 km/h) over its urban grid"
seed: 5
terrain:
  preset: baguashan_town
  seed: 5
  params: {relief_m: 50.0}
trajectory:
  vehicle: vtol
  altitude_reference: agl
  start: {position_m: [-7250.0, 0.0], altitude_m: 250.0, heading_deg: 90.0, speed_mps: 23.6}
  segments:
    - kind: stepped_descent
      name: step
      altitudes_m: [250.0, 200.0, 150.0, 100.0]
      leg_length_m: 14484.0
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
