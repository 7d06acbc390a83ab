"""Metric scale for an up-to-scale monocular pose stream, from the barometer (the seed's recipe).

Monocular SLAM (ORB-SLAM3 sets the initial median depth to 1) gives camera poses in its own units.
ArduPilot needs metres, so ``BaroScale`` estimates the scale s (metres per SLAM unit) with a small
extended Kalman filter over the whole life of one SLAM map: s is a slowly varying state (a random walk
of relative rate ``scale_drift_per_sqrt_s``), every frame's observations update it with their own
variances, and a new map (``reset``) starts it afresh. State, all in one map's frame:

    x = [s, o, d, a_1, a_2]
    s      metres per SLAM unit
    o      barometric altitude of the map's reference point (the camera centre at the map's first
           frame), m; absorbs the barometer's bias and the SLAM's vertical drift (random walk)
    d      height above the take-off point of the surface the tracked points lie on, below the camera,
           m (terrain relief and canopy): a first-order Gauss-Markov process in the distance flown
           (stationary sigma agl_sigma_m, correlation surface_correlation_m)
    a      (2,) the lean, s * tau, m per SLAM unit: tau is the error of the reference "up" in the SLAM
           frame, rad, along two axes e_1, e_2 perpendicular to it (true up ~ u_ref + E tau). u_ref is
           the first frame's "up" from the autopilot's AHRS and the SLAM camera rotation, so tau starts
           with the AHRS's roll/pitch error (prior sigma ahrs_tilt_sigma_deg). Carrying s * tau rather
           than tau keeps (A) and (B) linear in the state (an EKF on s and tau drifted along the
           direction only the prior fixes: 5 % in 10 s of level flight on synthetic data).

With c the camera centre relative to the reference point (SLAM units), z = c . u_ref its height along
the reference up and w = E^T c its horizontal coordinates, the observations are:

(A) the barometer, b = s z + a . w + o + noise (sigma_baro_m, and the SLAM's vertical jitter
    sigma_slam_z_m); a reading equal to the previous one is the same sample and is not used twice.
    It carries the scale when the vehicle climbs or descends. The tilt term is why a straight descent
    at ground speed v_h and climb rate v_z gives the scale only to ~ (v_h / v_z) * tilt: the AHRS
    error leaks the horizontal motion into the height along "up", the same on every frame, and on a
    straight track it cannot be told from the scale (20 m/s at 2.5 m/s down with the default 0.7 deg:
    10 %); a turn or a change of climb rate separates them.
(B) the height above the tracked points: 0 = s (z - g) + a . w + o - d + noise (height_sigma_m),
    g the height_percentile-th percentile of the points' heights below the camera along up, SLAM units
    (a high percentile: the points on the ground rather than on the canopy). It ties the barometric
    altitude to the height above the ground seen. Its error is d, a state, so it does not average out
    over frames (measured at 120 m AGL over 16 m boreal forest: +14 % with the median, +7 % with the
    90th percentile), only over the distances in which the ground seen changes; and as d follows the
    terrain, its frame-to-frame changes (new keyframes change the point set) say little about the
    vertical motion, which is (A)'s job. In level flight it is all there is, and the scale is as good
    as "AGL = baro altitude" (agl_sigma_m / altitude).
(C) the AHRS: every 2 ahrs_correlation_time_s the mean up it gives since the last one, E^T u = a / s
    + noise (ahrs_tilt_sigma_deg): its roll/pitch errors are correlated over that time (harness:
    sensors.ahrs.correlation_time_s), so one observation per two correlation times.

The random walk of s (tau fixed, so a moves with it) comes with the matching change of o that keeps
the height at the current point:
a drifting SLAM scale rescales the motion from here on, not the height already flown. Without map
points (an external pipeline's trajectory file) only (A) and (C) speak; the filter then starts once the
barometric altitude has changed by min_vertical_range_m, from a least-squares fit of the frames so far
(replayed through the filter).

``MetricOdometry`` turns SLAM poses into metres with the current scale by integrating scaled
increments, p(t) = p(t-1) + s(t) (c(t) - c(t-1)) (docs/orbslam3.md says why, measured). Pure numerics;
no ORB-SLAM3 here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: (3,) "up" in local NED
UP_NED = np.array([0.0, 0.0, -1.0])

#: state indices
_S, _O, _D, _A = 0, 1, 2, slice(3, 5)


@dataclass(frozen=True)
class ScaleEstimate:
    """scale_m_per_unit: metres per SLAM unit (None until the filter has started); sigma: its 1-sigma,
    m/unit; samples: frames since the map started; vertical_range_m: the barometric altitude range
    since the map started (how much (A) could speak), m."""

    scale_m_per_unit: float | None
    sigma: float | None
    samples: int
    vertical_range_m: float


def _perpendicular_basis(u: np.ndarray) -> np.ndarray:
    """(3, 2) orthonormal columns perpendicular to the unit vector u (3,)."""
    helper = np.eye(3)[int(np.argmin(np.abs(u)))]
    e1 = np.cross(u, helper)
    e1 /= np.linalg.norm(e1)
    return np.column_stack([e1, np.cross(u, e1)])


class BaroScale:
    """Barometric scale filter over one SLAM map at a time (module docstring).

    sigma_baro_m: the barometer's white noise, m (the harness's default barometer: 0.15);
    sigma_slam_z_m: the SLAM's vertical position jitter, m; agl_sigma_m: prior sigma of d, the height of
    the surface the tracked points lie on above the take-off point, m; height_sigma_m: the frame-to-frame
    noise of the height above those points, m; ahrs_tilt_sigma_deg: the AHRS's roll/pitch error sigma
    (the harness's default AHRS, Mahony over the consumer
    MEMS IMU: 0.68 deg pitch RMSE on scenarios/orbslam3_boreal_short.yaml; tactical grade: 0.30); ahrs_correlation_time_s: its correlation time (harness: 10 s);
    scale_drift_per_sqrt_s: relative random walk of the SLAM's scale, 1/sqrt(s); offset_walk_m_per_sqrt_s:
    random walk of o (barometer bias, SLAM vertical drift); surface_correlation_m: the distance flown
    over which d, the ground seen, decorrelates, m; min_points: map points needed
    for (B) in a frame; height_percentile: which percentile of the points' heights below the camera is
    the ground's; min_vertical_range_m: without (B), the altitude change the filter waits for to start.
    """

    def __init__(self, sigma_baro_m: float = 0.15, agl_sigma_m: float = 15.0, sigma_slam_z_m: float = 0.05,
                 height_sigma_m: float = 0.5, ahrs_tilt_sigma_deg: float = 0.7, ahrs_correlation_time_s: float = 10.0,
                 scale_drift_per_sqrt_s: float = 0.002, offset_walk_m_per_sqrt_s: float = 0.02,
                 surface_correlation_m: float = 1000.0, min_points: int = 20, height_percentile: float = 90.0,
                 min_vertical_range_m: float = 3.0):
        for name, value in (("sigma_baro_m", sigma_baro_m), ("agl_sigma_m", agl_sigma_m),
                            ("height_sigma_m", height_sigma_m), ("ahrs_tilt_sigma_deg", ahrs_tilt_sigma_deg),
                            ("ahrs_correlation_time_s", ahrs_correlation_time_s)):
            if not value > 0:
                raise ValueError(f"BaroScale: {name} must be > 0, got {value!r}")
        self.sigma_baro_m = float(sigma_baro_m)
        self.agl_sigma_m = float(agl_sigma_m)
        self.sigma_slam_z_m = float(sigma_slam_z_m)
        self.height_sigma_m = float(height_sigma_m)
        self.tilt_sigma_rad = float(np.radians(ahrs_tilt_sigma_deg))
        self.ahrs_interval_s = 2.0 * float(ahrs_correlation_time_s)
        self.scale_drift_per_sqrt_s = float(scale_drift_per_sqrt_s)
        self.offset_walk_m_per_sqrt_s = float(offset_walk_m_per_sqrt_s)
        self.surface_correlation_m = float(surface_correlation_m)
        self.min_points = int(min_points)
        self.height_percentile = float(height_percentile)
        self.min_vertical_range_m = float(min_vertical_range_m)
        self.reset()

    def reset(self) -> None:
        """Forget everything (a new SLAM map has its own units and axes)."""
        self._x: np.ndarray | None = None      # (5,) state, None until started
        self._p: np.ndarray | None = None      # (5, 5) covariance
        self._u_ref: np.ndarray | None = None  # (3,) reference up, SLAM axes
        self._e: np.ndarray | None = None      # (3, 2) axes of tau and a
        self._c_ref: np.ndarray | None = None  # (3,) reference point, SLAM units
        self._t_last: float | None = None
        self._c_last: np.ndarray | None = None
        self._baro_last: float | None = None
        self._pending: list[tuple[float, np.ndarray, float]] = []  # (t, c, baro) before the start, (A) only
        self._ahrs_sum = np.zeros(3)
        self._ahrs_t0 = 0.0
        self._samples = 0
        self._baro_min = np.inf
        self._baro_max = -np.inf
        self._last = ScaleEstimate(None, None, 0, 0.0)

    @property
    def up_slam(self) -> np.ndarray | None:
        """(3,) unit "up" in the SLAM world frame, the reference corrected by the tilt estimate, or None."""
        if self._u_ref is None:
            return None
        u = self._u_ref + (self._e @ self._x[_A] / self._x[_S] if self._x is not None else 0.0)
        return u / np.linalg.norm(u)

    @property
    def estimate(self) -> ScaleEstimate:
        return self._last

    def update(self, t_s: float, slam_from_cam: np.ndarray, ned_from_cam_rotation: np.ndarray, baro_alt_m: float,
               points_slam: np.ndarray | None) -> ScaleEstimate:
        """One frame. slam_from_cam: (4, 4) camera RDF pose in the SLAM world (SLAM units);
        ned_from_cam_rotation: (3, 3) camera attitude in local NED from the autopilot's AHRS and the
        mount; baro_alt_m: barometric altitude above the take-off point, m (up); points_slam: (N, 3)
        the map points tracked in this frame, SLAM world, or None."""
        pose = np.asarray(slam_from_cam, dtype=float)
        centre = pose[:3, 3].copy()
        # up in camera axes from the AHRS, into SLAM axes with the SLAM rotation
        up_k = pose[:3, :3] @ (np.asarray(ned_from_cam_rotation, dtype=float).T @ UP_NED)
        t_s, baro = float(t_s), float(baro_alt_m)
        if self._u_ref is None:
            self._u_ref = up_k / np.linalg.norm(up_k)
            self._e = _perpendicular_basis(self._u_ref)
            self._c_ref = centre
            self._ahrs_t0 = t_s
        self._samples += 1
        self._baro_min, self._baro_max = min(self._baro_min, baro), max(self._baro_max, baro)
        c = centre - self._c_ref
        height = self._height_above_points(centre, points_slam)

        if self._x is None:
            self._start(t_s, c, baro, height)
        else:
            self._predict(t_s, c)
            if baro != self._baro_last:
                self._update_baro(c, baro)
            if height is not None:
                self._update_height(c, height)
        self._baro_last = baro
        self._t_last, self._c_last = t_s, c
        self._ahrs_sum += up_k / np.linalg.norm(up_k)
        if self._x is not None and t_s - self._ahrs_t0 >= self.ahrs_interval_s:
            self._update_ahrs(self._ahrs_sum / np.linalg.norm(self._ahrs_sum))
            self._ahrs_sum, self._ahrs_t0 = np.zeros(3), t_s
        vertical = float(self._baro_max - self._baro_min)
        if self._x is None:
            self._last = ScaleEstimate(None, None, self._samples, vertical)
        else:
            self._last = ScaleEstimate(float(self._x[_S]), float(np.sqrt(self._p[_S, _S])), self._samples, vertical)
        return self._last

    # ---- the filter ----------------------------------------------------------------------
    def _height_above_points(self, centre: np.ndarray, points_slam: np.ndarray | None) -> float | None:
        """g: the height_percentile-th percentile of the points' heights below the camera along up,
        SLAM units, or None with too few points."""
        if points_slam is None or len(points_slam) < self.min_points:
            return None
        heights = (centre[None, :] - np.asarray(points_slam, dtype=float)) @ self.up_slam
        heights = heights[np.isfinite(heights) & (heights > 0)]
        if len(heights) < self.min_points:
            return None
        return float(np.percentile(heights, self.height_percentile))

    def _start(self, t_s: float, c: np.ndarray, baro: float, height: float | None) -> None:
        """Start the filter: from the height above the points when there is one, else (A only) from a
        least-squares fit once the altitude has changed by min_vertical_range_m."""
        z = float(c @ self._u_ref)
        if height is not None and height > z:
            s0 = baro / (height - z) if baro > 0 else None
            if s0 is not None:
                # loose in s and o: this frame's own observations below pin them
                self._x = np.array([s0, baro - s0 * z, 0.0, 0.0, 0.0])
                self._p = self._prior(s0)
                self._update_baro(c, baro)
                self._update_height(c, height)
                self._pending = []
                return
        self._pending.append((t_s, c, baro))
        baros = np.array([r[2] for r in self._pending])
        if float(np.ptp(baros)) < self.min_vertical_range_m:
            return
        zs = np.array([r[1] @ self._u_ref for r in self._pending])
        slope, intercept = np.polyfit(zs, baros, 1)
        if not slope > 0:
            return
        pending, self._pending = self._pending, []
        self._x = np.array([slope, intercept, 0.0, 0.0, 0.0])
        self._p = self._prior(slope)
        t_prev, c_prev, b_prev = None, None, None
        for t_i, c_i, b_i in pending:  # replay the frames so far through the filter
            if t_prev is not None:
                self._t_last, self._c_last = t_prev, c_prev
                self._predict(t_i, c_i)
            if b_i != b_prev:
                self._update_baro(c_i, b_i)
            t_prev, c_prev, b_prev = t_i, c_i, b_i

    def _prior(self, s0: float) -> np.ndarray:
        """(5, 5) the starting covariance around a first scale s0: loose in s and o, d from agl_sigma_m,
        the lean from the AHRS's tilt sigma at that scale."""
        lean_var = (s0 * self.tilt_sigma_rad) ** 2
        return np.diag([(0.5 * s0) ** 2, self.agl_sigma_m ** 2, self.agl_sigma_m ** 2, lean_var, lean_var])

    def _predict(self, t_s: float, c: np.ndarray) -> None:
        """Random walks from the previous frame to this one; the scale's walk keeps the height at the
        previous frame's point (o moves with it)."""
        dt = max(0.0, t_s - self._t_last)
        x, p = self._x, self._p
        s = x[_S]
        c_prev = self._c_last
        tau = x[_A] / s
        g = np.zeros(5)  # d state / d (scale step), tau fixed, the height at the previous point kept
        g[_S], g[_A] = 1.0, tau
        g[_O] = -(c_prev @ self._u_ref + (self._e.T @ c_prev) @ tau)
        q = np.outer(g, g) * (self.scale_drift_per_sqrt_s * s) ** 2 * dt
        q[_O, _O] += self.offset_walk_m_per_sqrt_s ** 2 * dt
        # d: first-order Gauss-Markov in the distance flown, stationary sigma agl_sigma_m
        flown_m = s * float(np.linalg.norm(self._e.T @ (c - c_prev)))
        phi = float(np.exp(-flown_m / self.surface_correlation_m))
        f = np.eye(5)
        f[_D, _D] = phi
        self._x = f @ x
        q[_D, _D] += self.agl_sigma_m ** 2 * (1.0 - phi * phi)
        self._p = f @ p @ f.T + q

    def _correct(self, h_row: np.ndarray, innovation: float, variance: float) -> None:
        """Scalar Kalman update (Joseph form): measurement Jacobian h_row (5,), innovation y - h(x)."""
        p = self._p
        ph = p @ h_row
        k = ph / (float(h_row @ ph) + variance)
        self._x = self._x + k * innovation
        a = np.eye(5) - np.outer(k, h_row)
        self._p = a @ p @ a.T + variance * np.outer(k, k)

    def _update_baro(self, c: np.ndarray, baro: float) -> None:
        """(A): b = s z + a . w + o."""
        h_row = np.zeros(5)
        h_row[_S], h_row[_O], h_row[_A] = float(c @ self._u_ref), 1.0, self._e.T @ c
        self._correct(h_row, baro - float(h_row @ self._x), self.sigma_baro_m ** 2 + self.sigma_slam_z_m ** 2)

    def _update_height(self, c: np.ndarray, height: float) -> None:
        """(B): 0 = s (z - g) + a . w + o - d."""
        h_row = np.zeros(5)
        h_row[_S], h_row[_O], h_row[_D], h_row[_A] = float(c @ self._u_ref) - height, 1.0, -1.0, self._e.T @ c
        self._correct(h_row, -float(h_row @ self._x), self.height_sigma_m ** 2)

    def _update_ahrs(self, up_mean: np.ndarray) -> None:
        """(C): the AHRS's mean up over the last interval, E^T u = tau = a / s (linearised)."""
        y = self._e.T @ up_mean
        s = self._x[_S]
        for i in range(2):
            a_i = self._x[3 + i]
            h_row = np.zeros(5)
            h_row[_S], h_row[3 + i] = -a_i / s ** 2, 1.0 / s
            self._correct(h_row, float(y[i] - a_i / s), self.tilt_sigma_rad ** 2)


class GroundHeightScale:
    """The scale of a map that is metric from its initialisation but drifts (the reference VO's): a scalar
    Kalman filter on s, the true metres per map metre, starting at 1 (sigma ``initial_sigma``), a random
    walk of relative rate ``scale_drift_per_sqrt_s``, observed at each keyframe by the barometric height
    above the take-off point over the height of the ground below the camera fitted in map metres:
    ``z = baro / h_map``, its relative variance ``(roughness² + ground_sigma_m²) / h_map²``, with
    ground_sigma_m the unknown height of the ground seen above the take-off point (relief, and how far
    the fitted ground sits in the canopy). Unlike BaroScale it has no surface state: the ground fit is
    redone on each keyframe's points, so its error is taken as independent between keyframes that far
    apart (an approximation: it holds over a surface that varies less than ground_sigma_m)."""

    def __init__(self, ground_sigma_m: float = 3.0, scale_drift_per_sqrt_s: float = 0.01,
                 initial_sigma: float = 0.1) -> None:
        if not ground_sigma_m > 0 or not initial_sigma > 0 or scale_drift_per_sqrt_s < 0:
            raise ValueError("GroundHeightScale: ground_sigma_m and initial_sigma must be > 0, the drift >= 0")
        self.ground_sigma_m = float(ground_sigma_m)
        self.scale_drift_per_sqrt_s = float(scale_drift_per_sqrt_s)
        self.initial_sigma = float(initial_sigma)
        self.reset()

    def reset(self) -> None:
        """A new map: s = 1 again (its initialisation made it metric)."""
        self._s, self._p, self._t = 1.0, self.initial_sigma ** 2, None
        self.updates = 0
        self._bias_floor = 0.0

    @property
    def estimate(self) -> tuple[float, float]:
        """(s, its 1-sigma)."""
        return self._s, float(np.sqrt(self._p))

    @property
    def sigma_with_bias(self) -> float:
        """The 1-sigma of s for the covariance sent: the filter's, but never below ground_sigma_m over the
        last ground height. The filter takes each keyframe's ground error as independent, and its sigma
        shrinks as keyframes come; over one kind of canopy or relief the fitted ground sits off the
        take-off ground by the same amount keyframe after keyframe, which averages nothing away (on the
        demo at seed 4 the first 6 s flew 3-5 % long while the filter's sigma fell below 2 %)."""
        return max(float(np.sqrt(self._p)), self._bias_floor)

    def predict(self, t_s: float) -> None:
        """The random walk up to t_s (seconds)."""
        if self._t is not None:
            self._p += (self.scale_drift_per_sqrt_s * self._s) ** 2 * max(0.0, t_s - self._t)
        self._t = float(t_s)

    def update(self, t_s: float, baro_height_m: float, ground_height_map_m: float, roughness_map_m: float) -> None:
        """One keyframe: barometric height above the take-off point (m) and the fitted ground's height
        below the camera and its roughness (map metres)."""
        self.predict(t_s)
        if not (baro_height_m > 1.0 and ground_height_map_m > 1.0):
            return
        z = baro_height_m / ground_height_map_m
        self._bias_floor = self.ground_sigma_m / ground_height_map_m
        r = z * z * (roughness_map_m ** 2 + self.ground_sigma_m ** 2 / (z * z)) / ground_height_map_m ** 2
        k = self._p / (self._p + r)
        self._s += k * (z - self._s)
        self._p *= 1.0 - k
        self.updates += 1


class MetricOdometry:
    """Integrates scaled SLAM increments into a metric odometry frame (the SLAM world axes, metres)."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self._last_centre: np.ndarray | None = None
        self._position = np.zeros(3)

    @property
    def last_centre(self) -> np.ndarray | None:
        """(3,) the last pose's camera centre in the SLAM world (SLAM units), None before the first."""
        return None if self._last_centre is None else self._last_centre.copy()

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
