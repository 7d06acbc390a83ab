"""Metric scale for an up-to-scale monocular pose stream, from the barometer (the seed's recipe).

Monocular SLAM (ORB-SLAM3 sets the initial median depth to 1) gives camera poses in its own units.
ArduPilot needs metres, so this module turns SLAM units into metres with two barometric observations,
combined by weighted least squares over a sliding window:

(A) vertical displacement: the barometric altitude b_i and the camera height along gravity in SLAM
    units z_i = c_i . up_slam satisfy b_i - mean(b) = s (z_i - mean(z)) (terrain-independent; noise
    sigma_baro_m per sample, plus the SLAM's own vertical jitter). Informative whenever the vehicle
    climbs or descends by more than min_vertical_range_m within the window (terrain-following at
    constant AGL counts); below that the regression fits noise (its slope can even be negative: the
    errors are in both variables), so it is left out.
(B) height above the ground seen: the barometer's height above the take-off point b is a proxy for
    the camera's height above the map points it tracks, h = the height_percentile-th percentile of
    (c - X) . up_slam in SLAM units (a high percentile: the points on the ground, not on the canopy):
    mean(b) = s mean(h), one observation per window with sigma agl_sigma_m. Its error does not average
    out: the relief between the take-off point and the ground below, and the height of what the
    features stand on (measured at 120 m AGL over 16 m boreal forest: +14 % with the median height,
    +7 % with the 90th percentile).

    s = (sum_i zc_i bc_i / sigma_A^2 + h_bar b_bar / sigma_agl^2)
        / (sum_i zc_i^2 / sigma_A^2 + h_bar^2 / sigma_agl^2),   sigma_A^2 = sigma_baro^2 + sigma_slam_z^2

In level flight only (B) speaks and the scale is as good as "AGL = baro altitude" (error ~ the relief
relative to the altitude); a descent makes (A) dominate. "up" in the SLAM frame comes from the
autopilot's attitude (AHRS) and the SLAM camera rotation, averaged over the map's life (the SLAM world
frame does not rotate within one map).

``MetricOdometry`` then integrates scaled increments, p(t) = p(t-1) + s(t) (c(t) - c(t-1)), so a
scale that is refined as the window fills never rescales the path already flown, and a loop-closure
correction of c passes through as the jump it is. Pure numerics; no ORB-SLAM3 here.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

#: (3,) "up" in local NED
UP_NED = np.array([0.0, 0.0, -1.0])


@dataclass(frozen=True)
class ScaleEstimate:
    """scale_m_per_unit: metres per SLAM unit (None until the first observation); sigma: its 1-sigma
    from the least-squares information, m/unit; samples: frames in the window; vertical_range_m: the
    barometric altitude range within the window (how much (A) could speak), metres."""

    scale_m_per_unit: float | None
    sigma: float | None
    samples: int
    vertical_range_m: float


class BaroScale:
    """Sliding-window barometric scale (module docstring). window_s: seconds of history;
    sigma_baro_m: per-sample barometer noise; sigma_slam_z_m: the SLAM's vertical jitter, metres;
    agl_sigma_m: error of "baro altitude = height above the ground seen"; min_vertical_range_m: the
    barometric altitude range within the window below which (A) is left out; min_points: map points
    needed for observation (B) in a frame; height_percentile: which percentile of the points' heights
    below the camera is taken as the ground's."""

    def __init__(self, window_s: float = 20.0, sigma_baro_m: float = 0.3, agl_sigma_m: float = 15.0,
                 min_points: int = 20, sigma_slam_z_m: float = 0.3, min_vertical_range_m: float = 3.0,
                 height_percentile: float = 90.0):
        self.height_percentile = float(height_percentile)
        self.window_s = float(window_s)
        self.sigma_baro_m = float(sigma_baro_m)
        self.sigma_slam_z_m = float(sigma_slam_z_m)
        self.agl_sigma_m = float(agl_sigma_m)
        self.min_vertical_range_m = float(min_vertical_range_m)
        self.min_points = int(min_points)
        self.reset()

    def reset(self) -> None:
        """Forget everything (a new SLAM map has its own units and axes)."""
        self._rows: deque[tuple[float, float, np.ndarray, float]] = deque()  # (t, baro, centre, h or nan)
        self._up_sum = np.zeros(3)
        self._last: ScaleEstimate = ScaleEstimate(None, None, 0, 0.0)

    @property
    def up_slam(self) -> np.ndarray | None:
        """(3,) unit "up" in the SLAM world frame, averaged so far, or None."""
        n = np.linalg.norm(self._up_sum)
        return self._up_sum / n if n > 0 else None

    def update(self, t_s: float, slam_from_cam: np.ndarray, ned_from_cam_rotation: np.ndarray, baro_alt_m: float,
               points_slam: np.ndarray | None) -> ScaleEstimate:
        """One frame. slam_from_cam: (4, 4) camera RDF pose in the SLAM world (SLAM units);
        ned_from_cam_rotation: (3, 3) camera attitude in local NED from the autopilot's AHRS and the
        mount; baro_alt_m: barometric altitude above the take-off point, m (up); points_slam: (N, 3)
        the map points tracked in this frame, SLAM world, or None."""
        r_wc = np.asarray(slam_from_cam, dtype=float)[:3, :3]
        centre = np.asarray(slam_from_cam, dtype=float)[:3, 3].copy()
        # up in camera axes from the AHRS, into SLAM axes with the SLAM rotation
        up_cam = np.asarray(ned_from_cam_rotation, dtype=float).T @ UP_NED
        self._up_sum += r_wc @ up_cam
        up = self.up_slam
        h = np.nan
        if points_slam is not None and len(points_slam) >= self.min_points:
            heights = (centre[None, :] - np.asarray(points_slam, dtype=float)) @ up
            heights = heights[np.isfinite(heights) & (heights > 0)]
            if len(heights) >= self.min_points:
                h = float(np.percentile(heights, self.height_percentile))
        self._rows.append((float(t_s), float(baro_alt_m), centre, h))
        while self._rows and self._rows[0][0] < t_s - self.window_s:
            self._rows.popleft()
        self._last = self._solve(up)
        return self._last

    @property
    def estimate(self) -> ScaleEstimate:
        return self._last

    def _solve(self, up: np.ndarray) -> ScaleEstimate:
        rows = self._rows
        baro = np.array([r[1] for r in rows])
        z = np.array([r[2] @ up for r in rows])
        h = np.array([r[3] for r in rows])
        bc, zc = baro - baro.mean(), z - z.mean()
        vertical = float(baro.max() - baro.min()) if len(baro) else 0.0
        num = den = 0.0
        if vertical >= self.min_vertical_range_m and float(zc @ bc) > 0:
            wa = 1.0 / (self.sigma_baro_m ** 2 + self.sigma_slam_z_m ** 2)
            num, den = wa * float(zc @ bc), wa * float(zc @ zc)
        ok = np.isfinite(h)
        if ok.any():
            wb = 1.0 / self.agl_sigma_m ** 2
            h_bar, b_bar = float(h[ok].mean()), float(baro[ok].mean())
            num += wb * h_bar * b_bar
            den += wb * h_bar * h_bar
        if den <= 0 or num <= 0:
            return ScaleEstimate(self._last.scale_m_per_unit, self._last.sigma, len(rows), vertical)
        return ScaleEstimate(num / den, float(1.0 / np.sqrt(den)), len(rows), vertical)


class MetricOdometry:
    """Integrates scaled SLAM increments into a metric odometry frame (the SLAM world axes, metres)."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self._last_centre: np.ndarray | None = None
        self._position = np.zeros(3)

    def update(self, slam_from_cam: np.ndarray, scale_m_per_unit: float) -> np.ndarray:
        """(4, 4) camera pose in the SLAM world (SLAM units) and the current metres per unit -> (4, 4)
        odom_from_cam: the same rotation, the position integrated from scaled increments, metres."""
        pose = np.asarray(slam_from_cam, dtype=float)
        centre = pose[:3, 3]
        if self._last_centre is None:
            self._position = scale_m_per_unit * centre
        else:
            self._position = self._position + scale_m_per_unit * (centre - self._last_centre)
        self._last_centre = centre.copy()
        out = np.eye(4)
        out[:3, :3] = pose[:3, :3]
        out[:3, 3] = self._position
        return out
