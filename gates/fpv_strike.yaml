# Gate profile: 5-minute one-way FPV strike, no loop closure, degraded (forest canopy) terrain.
#
# Source: shared/seeds/slam_navigation.txt, "Worked Example 1 - 5-minute FPV strike mission".
#   300 s x 30 FPS = 9000 frames; forest canopy (40 % match rate) doubles the per-frame error:
#   sigma_inc = 2 x 0.008 = 0.016 m/frame.
#   Random walk at impact: 0.016 * sqrt(9000) = 1.52 m; systematic calibration bias ~3 m over 5 min;
#   total 1 sigma = sqrt(1.52^2 + 3^2) = 3.36 ~ 3.4 m; 95 % interval ~ 6.7 m.
#   Flight: 2 km to the target in 5 min = 6.7 m/s.
#
# Alignment: the strike starts from a known launch pose and is never corrected afterwards, so the
# estimate is aligned at its first pose only (origin), not fitted to the whole run in hindsight.
name: fpv_strike
description: >
  5-min one-way FPV strike over forest canopy, no loop closure (seed Worked Example 1):
  1-sigma position budget 3.4 m, 95 % 6.7 m at impact.
score:
  align: origin
  min_coverage: 0.5
criteria:
  # tracking must hold through the run: more than 5 % lost frames is a tracking failure
  - coverage >= 0.95
  # 1-sigma budget over the run: sqrt(1.52^2 + 3^2) = 3.4 m
  - ate_rmse_m <= 3.4
  # the error at impact is the last pose's error: the 95 % interval, 6.7 m
  - final_error_m <= 6.7
  # the budget assumes at most 2x the 0.008 m/frame baseline (sigma_inc <= 0.016 m/frame)
  - drift_degradation <= 2.0
  # per 400 m (1800 frames): random walk 0.016 * sqrt(1800) = 0.68 m, bias 3 m * 400/2000 = 0.6 m,
  # together 0.91 m (0.23 %) 1 sigma; 2 sigma: 1.8 m, 0.5 %
  - drift_3d_m@400m <= 1.8
  - kitti_pos_only_pct@400m <= 0.5
  # KITTI's pose-relative error adds the start-heading error of each window: 2 % over 400 m is
  # 8 m, i.e. ~1.1 deg of heading on top of the 0.5 % position drift
  - kitti_trans_pct@400m <= 2.0
  # attitude: no seed budget; 2 deg keeps the heading-induced cross-track error within the 2 %
  # above (tan 1.15 deg = 2 %) and matches ORB-SLAM3's 2.11 deg geodesic RMSE in the paper
  - rot_rmse_deg <= 2.0
  # EKF3 fuses vision at 30 FPS (33 ms period) after ~5 ms processing on the Orin; 50 ms p95
  # (1.5 frames) is 0.33 m of lag at 6.7 m/s, 10 % of the 3.4 m budget (runner metric)
  - latency_p95_ms <= 50
