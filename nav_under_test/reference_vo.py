"""The built-in reference monocular VO: ORB features, a local map of 3-D points, PnP tracking.

How it works (ORB-SLAM's tracking front end, without its bundle adjustment and loop closing; the
IMU's gyro used as a VIO uses it, the autopilot's attitude for gravity):

1. Every frame: ORB features (nav_under_test.orb_features: 2000 / 8 levels / 1.15 / FAST 15,7),
   undistorted, then moved to where a global shutter at the frame time would have seen them: each
   row's rotation since the middle row, from the gyro's angular rate (a turn's roll-in otherwise
   bends the image by tens of pixels and PnP loses most inliers). Rotations between frames are the
   gyro's, integrated from the IMU samples (the autopilot's attitude changes without an IMU).
2. Initialisation: the first frame is the reference. Once the matches to it (the seed's ratio
   rule) have enough parallax, a RANSAC homography is fitted and decomposed (a nadir camera sees
   near-planar ground, where the essential matrix degenerates); of the decompositions whose
   rotation agrees with the gyro's, the one with most points in front of both cameras wins.
   Metric scale comes from the barometer: the ground below the reference camera (a plane through
   the deepest triangulated matches, so that tree crowns and roofs do not count) lies
   ``baro_alt_m`` below it, along gravity (as in 3). The first pose is then solved as every later one
   (3: the tilt from gravity, position and yaw fitted to the new map), not taken from the homography,
   whose tilt is tenths of a degree off: at 120 m that stood it 0.6 m from the next frame's pose.
3. Tracking: the points of the local map are projected with a prediction (translation at constant
   velocity, rotation from the gyro) and matched to the frame's features near their
   projection (search by projection, the seed's ratio rule within the window); RANSAC PnP (2 px)
   and Levenberg-Marquardt give the pose. When the prediction is off, the window widens, then the
   frame is matched to the last keyframe by descriptor alone. The gravity prior then takes roll and
   pitch from gravity and re-fits the translation: over near-planar ground a small tilt and a
   sideways shift look alike, and without it the tilt drifts (5 deg in 1.5 s on the demo). Gravity is
   the VO's own: levelled on the accelerometer in steady flight and carried by the gyro through
   manoeuvres (_Gravity); the autopilot's tilt only at the start, as its filter is pulled towards
   wings-level in a turn (by most of the bank) and recovers over tens of seconds after it. A map
   started on the autopilot's tilt takes the VO's first levelling in straight flight as a correction of
   its own gravity (_regravitate), not as a tilt of the camera against the map (a sideways step of the
   height times the difference).
4. Keyframes: when the tracked points fall below a fraction of what the keyframe started with (and
   the baseline allows triangulation), the frame becomes a keyframe. Its features that match no map
   point are matched to the previous keyframe's and triangulated from where each was first seen, so
   the baseline grows until the parallax suffices. Map points persist over many keyframes, which
   carries the scale; points unseen for ``map_max_age_frames`` are dropped.
5. Loss: after ``max_lost_frames`` frames without a pose the map is dropped, ``reset_counter``
   increments, and initialisation starts again in a new odometry frame. Its scale uses the ground
   height learnt from the old map (barometric altitude minus the camera's height above the ground),
   so a restart over a valley or a hill is not off by the relief.
6. Scale over the map's life (``baro_scale``): the map's scale drifts as keyframes triangulate new
   points (measured on the demo: 8 % long after 2 s, 4 % short after 14 s), so at each keyframe the
   ground fitted below it (as in 2) is compared with the barometric height (GroundHeightScale,
   nav_under_test/metric_scale.py), and the poses sent are the map's increments times that scale
   (MetricOdometry: no jumps). The ground offset learnt for a restart uses the corrected height.
7. Covariance (nav_under_test/vo_covariance.py): each pose's from its PnP residuals and Jacobian, with
   the tilt the gravity prior fixed carried by its error since the map's origin (``ahrs_tilt_sigma_deg``,
   ``level_tilt_sigma_deg``, ``gyro_bias_sigma_dps``, ``gyro_rotation_error``: over flat ground about the
   height times it), plus
   the drift since (re)initialisation: the keyframes' pose errors as a random walk (the seed's σ√N),
   their yaw errors turning the later displacement, the odometry frame's tilt (the autopilot's gravity
   at initialisation, ``ahrs_tilt_sigma_deg``) and the yaw error of turns (``yaw_error_per_turn``)
   turning the displacement after them, and the scale's sigma summed over the map's increments.

The odometry frame is the camera (RDF) frame of the first reference frame, in metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from nav_under_test.contract.geometry import se3, se3_inverse
from nav_under_test.contract.navigator import CameraCalibration, Estimate, Frame, Sensors, TrackingState
from nav_under_test.metric_scale import GroundHeightScale, MetricOdometry
from nav_under_test.orb_features import Features, OrbExtractor, OrbSettings, match_by_projection, match_descriptors
from nav_under_test.vo_covariance import Drift, PoseCovariance, pnp_covariance

#: image width the pixel thresholds are written for (IMX477 2x2 binned); they scale with the image
_REFERENCE_WIDTH_PX = 2028.0



def feature_sets(xy_px: np.ndarray, inliers: np.ndarray, outliers: np.ndarray, new: np.ndarray) -> dict:
    """Estimate.info["features"] for the recording: the (K, 2) pixels (as the sensor read them, 0.1 px) of the
    features that supported the pose (inliers), that matched the map but were rejected (outliers), and that
    became new map points at this frame (new)."""
    return {f"{name}_px": np.round(xy_px[np.asarray(idx, dtype=np.int64)], 1)
            for name, idx in (("inliers", inliers), ("outliers", outliers), ("new", new))}


class ReferenceVoParams(BaseModel):
    """Scenario parameters of the reference VO (navigator: {kind: reference_vo, params: {...}}).
    Pixel thresholds are for a 2028 px wide image and scale with the image width."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    n_features: int = Field(2000, ge=100)
    scale_factor: float = Field(1.15, gt=1.0)
    n_levels: int = Field(8, ge=1)
    ini_th_fast: int = Field(15, ge=1)
    min_th_fast: int = Field(7, ge=1)
    max_hamming_bits: int = Field(50, ge=1, le=256)
    ratio: float = Field(1.5, ge=1.0)
    ransac_reproj_px: float = Field(2.0, gt=0)
    search_radius_px: float = Field(20.0, gt=0, description="search-by-projection window")
    init_min_parallax_px: float = Field(60.0, gt=0, description="median flow before trying to initialise")
    init_max_rotation_error_deg: float = Field(3.0, gt=0, description=
        "an initial two-view rotation must agree this well with the autopilot's attitude change")
    min_pnp_inliers: int = Field(40, ge=6)
    keyframe_tracked_fraction: float = Field(0.5, gt=0, lt=1, description=
        "new keyframe when the tracked points fall below this fraction of the keyframe's first frame")
    min_tracked: int = Field(150, ge=6, description="new keyframe when fewer points are tracked")
    min_keyframe_baseline: float = Field(0.025, ge=0, description=
        "a new keyframe needs this baseline from the last one, as a fraction of the scene depth, "
        "so that its new points can be triangulated (1.5 deg of parallax at 0.026)")
    max_keyframe_gap_frames: int = Field(45, ge=1)
    max_lost_frames: int = Field(10, ge=1)
    min_parallax_deg: float = Field(1.5, ge=0)
    map_max_age_frames: int = Field(90, ge=1, description="drop map points unseen for this many frames")
    gravity_prior: bool = Field(True, description=
        "take roll and pitch from gravity, yaw and position from vision: a nadir view of near-planar "
        "ground barely tells a small tilt from a sideways shift")
    gravity_steady_accel_mps2: float = Field(0.3, gt=0, description=
        "steady flight: the specific force's magnitude, averaged over gravity_window_s, within this of g")
    gravity_steady_rate_dps: float = Field(0.5, gt=0, description=
        "steady flight: the body rate, averaged over gravity_window_s, below this")
    gravity_level_s: float = Field(2.0, gt=0, description=
        "time constant of levelling gravity on the accelerometer in steady flight")
    gravity_window_s: float = Field(1.0, gt=0, description=
        "averaging window of the steady-flight test and of the accelerometer's levelling")
    baro_scale: bool = Field(True, description=
        "keep the map's scale on the barometer over the map's life (at each keyframe, the barometric "
        "height over the fitted ground's: nav_under_test/metric_scale.py's GroundHeightScale), not only "
        "at initialisation")
    ground_sigma_m: float = Field(3.0, gt=0, description=
        "sigma of the fitted ground's height above the take-off point (relief, canopy), m")
    scale_drift_per_sqrt_s: float = Field(0.01, ge=0, description="relative random walk of the map's scale")
    ahrs_tilt_sigma_deg: float = Field(0.7, ge=0, description=
        "the autopilot's roll/pitch error, deg, in the covariance: the odometry frame's gravity is its, at "
        "initialisation (the harness's consumer AHRS; the ORB-SLAM3 bridge's default too), and the gravity "
        "prior's tilt until the VO's own levelling")
    level_tilt_sigma_deg: float = Field(0.2, ge=0, description=
        "the tilt error of gravity levelled on the accelerometer, deg, in the covariance: its bias over g "
        "(the harness's consumer MEMS part: 3 mg after calibration, 0.17 deg), which averaging does not remove")
    gyro_bias_sigma_dps: float = Field(0.05, ge=0, description=
        "the gyro's bias, deg/s, in the covariance: it tilts the gravity the gyro carries between levellings "
        "(the harness's consumer MEMS part: 0.005 deg/s/degC over 10 degC)")
    gyro_rotation_error: float = Field(0.0135, ge=0, description=
        "the gyro's error as a fraction of the rotation it measures (sensitivity and cross-axis "
        "errors), in the covariance: a turn carried on the gyro tilts its gravity by this much of the "
        "rotation turned (the harness's consumer MEMS part: 0.5 % and 1.25 %, 1.35 % together)")
    # The three yaw terms below are given for the 2028 px reference width and scale with the pixel's
    # size, as the pixel thresholds do; measured at half resolution on four boreal flights that are not
    # the demo (benchmarks/vo_error_model.py prints them at 2028 px).
    yaw_error_per_turn: float = Field(0.011, ge=0, description=
        "the VO's yaw error as a fraction of the rotation turned about gravity, in the covariance")
    init_yaw_sigma_deg: float = Field(0.016, ge=0, description=
        "the yaw error of a young map (its first second), in the covariance")
    keyframe_yaw_sigma_deg: float = Field(0.027, ge=0, description=
        "each keyframe's yaw error beyond its PnP residuals' (calibration, rolling shutter, the map's own "
        "error), a random walk over keyframes, in the covariance")

class _PointMap:
    """The local map: M points in the odometry frame. xyz: (M, 3) m; desc: (M, 32) the descriptor of
    the latest keyframe observation; last_seen: (M,) frame index of the latest match."""

    _FIELDS = ("xyz", "desc", "last_seen")

    def __init__(self) -> None:
        self.xyz = np.zeros((0, 3))
        self.desc = np.zeros((0, 32), np.uint8)
        self.last_seen = np.zeros(0, np.int64)

    def __len__(self) -> int:
        return len(self.xyz)

    def add(self, xyz: np.ndarray, desc: np.ndarray, frame_index: int) -> np.ndarray:
        """Append K points: (K, 3) xyz in the odometry frame (m), (K, 32) descriptors, seen at
        ``frame_index``. Returns their (K,) row indices."""
        k = len(xyz)
        rows = np.arange(len(self.xyz), len(self.xyz) + k)
        new = (xyz, desc, np.full(k, frame_index))
        for name, value in zip(self._FIELDS, new):
            setattr(self, name, np.concatenate([getattr(self, name), value]))
        return rows

    def prune(self, frame_index: int, max_age: int) -> np.ndarray:
        """Drop points unseen for more than ``max_age`` frames; returns the old-row -> new-row map
        ((M,) int, -1 for dropped rows)."""
        keep = frame_index - self.last_seen <= max_age
        remap = np.full(len(keep), -1)
        remap[keep] = np.arange(int(keep.sum()))
        for name in self._FIELDS:
            setattr(self, name, getattr(self, name)[keep])
        return remap


@dataclass(frozen=True)
class _Inertial:
    """What the VO keeps of a frame: its time t_s (s), its Sensors, and ``g_from_body`` (3, 3): the body
    attitude integrated from the gyro since the first IMU sample (in a fixed frame g of its own), None
    while no IMU sample has arrived. Rotations between frames come from the gyro (as a VIO takes them),
    or from the autopilot's attitudes without an IMU."""

    t_s: float
    sensors: Sensors
    g_from_body: np.ndarray | None
    #: (3,) gravity in the camera frame as the VO believes it; trusted: whether the gravity prior may
    #: use it (the autopilot's tilt after steady flight, or that tilt carried by the gyro since)
    down_cam: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    down_trusted: bool = False
    #: the 1-sigma tilt error of down_cam per axis relative to the map origin's, rad, and down's error
    #: coefficients (alpha, beta) at this frame (_Gravity)
    down_tilt_sigma_rad: float = 0.0
    down_error_coeffs: tuple[float, float] = (1.0, 0.0)


class _Gravity:
    """Which way is down, from the IMU. In steady flight (over the last ``gravity_window_s`` the specific
    force's magnitude within ``gravity_steady_accel_mps2`` of g, the body rate below
    ``gravity_steady_rate_dps``) the accelerometer reads minus gravity: down is levelled towards it
    with the time constant ``gravity_level_s``. A flight that starts in a steady turn (an orbit) would
    never level that way and the prior would stay off (at 300 m PnP's tilt then wanders by 1-3 deg a
    frame, each a 5-15 m sideways error): until the first levelling, once the VO has a velocity of its
    own, a steady turn levels too, on the specific force less the turn's acceleration omega x v (the
    gyro's mean rate times the VO's velocity, body frame), as ArduPilot's DCM does with its airspeed;
    steady then means the rate changed by less than ``gravity_steady_rate_dps`` between the window's
    halves. After it, only straight steady flight levels (levelling in every turn on the VO's own
    velocity made the demo's position covariance 3.6 times over-confident at half resolution). Down
    is kept in the integrated gyro's frame g, so through a manoeuvre the gyro carries it. Before the
    first steady window it is the autopilot's tilt (the mission starts in cruise, where the AHRS has
    levelled), and untrusted if the first window is not steady. Without IMU samples: the autopilot's tilt, always.

    The autopilot's own tilt is not used after the start: its filter levels on the same accelerometer,
    which a turn's centripetal acceleration pulls towards wings-level by most of the bank, and its
    integrator winds up, so it recovers over tens of seconds after the turn.

    The tilt error of that down, per axis, is tracked as e = alpha a + beta b + the gyro's: a the
    autopilot's tilt error at the start (sigma ``ahrs_tilt_sigma_deg``), b the accelerometer's levelling
    error (its bias, the same at every levelling: ``level_tilt_sigma_deg``), the gyro's bias
    (``gyro_bias_sigma_dps``) and its error in proportion to the rotation turned (``gyro_rotation_error``:
    a 90 deg turn on the consumer part tilts down by about 1.2 deg, measured on the demo) summed linearly
    for as long as the gyro carries down; a levelling of gain k
    takes e to (1 - k) e + k b. What moves a frame's PnP position is the error relative to the map's
    origin (``mark_origin``: the odometry frame's down is the down of then), e - e_origin:
    ``relative_tilt_sigma_rad``. Without an IMU it is the autopilot's tilt sigma (its error wanders)."""

    G_MPS2 = 9.80665

    def __init__(self, params: ReferenceVoParams) -> None:
        self._p = params
        self._recent = np.zeros((0, 7))
        self._first_sample_s = np.inf
        self._t_s = -np.inf
        self._down_g: np.ndarray | None = None   # (3,) gravity in the gyro's frame g
        self._levelled = False                    # down comes from the accelerometer (not the AHRS at start)
        self._trusted = True
        self._alpha, self._beta = 1.0, 0.0       # e's coefficients on a and b (class docstring)
        self._gyro_rad = 0.0                      # the gyro's part of e since the origin, rad (linear)
        self._g_from_body_last: np.ndarray | None = None
        self._origin = (1.0, 0.0)                 # (alpha, beta) at the map's origin
        self._no_imu = False
        self.straight_levelling_now = False       # this update levelled on the accelerometer in straight flight

    @property
    def down_g(self) -> np.ndarray | None:
        """(3,) gravity in the gyro's frame g, or None before the first update with an IMU."""
        return None if self._down_g is None else self._down_g.copy()

    @property
    def error_coeffs(self) -> tuple[float, float]:
        """(alpha, beta) of down's error now (class docstring)."""
        return self._alpha, self._beta

    @property
    def origin_on_ahrs(self) -> bool:
        """Whether the map's gravity is (mostly) the autopilot's tilt of the start, not a levelling."""
        return self._origin[0] > 0.5

    def mark_origin(self, coeffs: tuple[float, float]) -> None:
        """The map starts: its odometry frame's down is the down whose error_coeffs were ``coeffs`` (the
        reference frame's, a few frames back); the gyro's part counts from now."""
        self._origin = coeffs
        self._gyro_rad = 0.0

    @property
    def relative_tilt_sigma_rad(self) -> float:
        """The 1-sigma tilt error of down relative to the map origin's, per axis, rad."""
        p = self._p
        if self._no_imu:
            return float(np.radians(p.ahrs_tilt_sigma_deg))
        a0, b0 = self._origin
        return float(np.hypot((self._alpha - a0) * np.radians(p.ahrs_tilt_sigma_deg),
                              (self._beta - b0) * np.radians(p.level_tilt_sigma_deg)) + self._gyro_rad)

    def update(self, t_s: float, imu: np.ndarray, ned_from_body: np.ndarray,
               g_from_body: np.ndarray | None, velocity_body_mps: np.ndarray | None = None) -> tuple[np.ndarray, bool]:
        """Add this frame's (K, 7) IMU samples (t_s, gyro rad/s, specific force m/s^2, body FRD) -> (3,)
        gravity in body FRD at t_s, and whether the gravity prior may use it. velocity_body_mps: (3,) the
        VO's own velocity in body FRD, m/s (None before it tracks)."""
        p = self._p
        ahrs_down = ned_from_body.T @ np.array([0.0, 0.0, 1.0])
        imu = np.asarray(imu, dtype=float).reshape(-1, 7)
        self._no_imu = g_from_body is None
        self.straight_levelling_now = False
        if g_from_body is None:
            return ahrs_down, True
        if np.isfinite(self._t_s):
            self._gyro_rad += np.radians(p.gyro_bias_sigma_dps) * max(0.0, t_s - self._t_s)
        if self._g_from_body_last is not None:
            turned = np.linalg.norm(cv2.Rodrigues(self._g_from_body_last.T @ g_from_body)[0])
            self._gyro_rad += p.gyro_rotation_error * float(turned)
        self._g_from_body_last = np.array(g_from_body, dtype=float)
        if self._down_g is None:
            self._down_g = g_from_body @ ahrs_down
        if len(imu):
            self._first_sample_s = min(self._first_sample_s, imu[0, 0])
            self._recent = np.vstack([self._recent, imu])
            self._recent = self._recent[self._recent[:, 0] > imu[-1, 0] - p.gravity_window_s]
        # judged on a full window only: a single sample is mostly vibration
        if len(imu) and imu[-1, 0] - self._first_sample_s >= 0.9 * p.gravity_window_s:
            rates = self._recent[:, 1:4]
            rate = rates.mean(axis=0)
            force = self._recent[:, 4:7].mean(axis=0)
            if velocity_body_mps is None or self._levelled:
                still = np.linalg.norm(rate) < np.radians(p.gravity_steady_rate_dps)
            else:  # a start in a steady turn: the rate constant over the window, its acceleration omega x v known
                half = len(rates) // 2
                still = half > 0 and (np.linalg.norm(rates[:half].mean(axis=0) - rates[half:].mean(axis=0))
                                      < np.radians(p.gravity_steady_rate_dps))
                force = force - np.cross(rate, velocity_body_mps)   # = minus gravity
            steady = still and abs(np.linalg.norm(force) - self.G_MPS2) < p.gravity_steady_accel_mps2
            if steady:
                measured = g_from_body @ (-force / np.linalg.norm(force))
                gain = 1.0 if not self._levelled else min(1.0, (t_s - self._t_s) / p.gravity_level_s)
                down = self._down_g + gain * (measured - self._down_g)
                self._down_g = down / np.linalg.norm(down)
                # straight: the mean rate small, so the turn's omega x v took nothing off (the VO's own
                # velocity, whose error would tilt the levelling in a turn)
                self.straight_levelling_now = bool(np.linalg.norm(rate) < np.radians(p.gravity_steady_rate_dps))
                self._levelled = self._trusted = True
                self._alpha, self._beta = (1.0 - gain) * self._alpha, (1.0 - gain) * self._beta + gain
                self._gyro_rad *= 1.0 - gain
            elif not self._levelled:
                self._trusted = False   # the autopilot's tilt at a start in a manoeuvre: not levelled
        self._t_s = t_s
        return g_from_body.T @ self._down_g, self._trusted


class _GyroIntegrator:
    """The body attitude g_from_body integrated from the IMU's gyro samples (trapezoidal between
    samples), extrapolated with the last rate to a frame's time."""

    def __init__(self) -> None:
        self._g_from_body: np.ndarray | None = None
        self._t_s = -np.inf
        self._rate = np.zeros(3)

    def at(self, t_s: float, imu: np.ndarray) -> np.ndarray | None:
        """Add (K, 7) samples (t_s, gyro rad/s, accel m/s^2; those after the last one added) and return
        (3, 3) g_from_body at t_s, or None before the first sample."""
        for row in np.asarray(imu, dtype=float).reshape(-1, 7):
            t, rate = row[0], row[1:4]
            if t <= self._t_s:
                continue
            if self._g_from_body is None:
                self._g_from_body = np.eye(3)
            else:
                step = 0.5 * (self._rate + rate) * (t - self._t_s)
                self._g_from_body = self._g_from_body @ cv2.Rodrigues(step)[0]
            self._t_s, self._rate = t, rate
        if self._g_from_body is None:
            return None
        return self._g_from_body @ cv2.Rodrigues(self._rate * max(0.0, t_s - self._t_s))[0]


@dataclass
class _Keyframe:
    """A keyframe. odom_from_cam: (4, 4); xy_px: (N, 2) undistorted pixels; descriptors: (N, 32);
    point_row: (N,) the map row each feature observes (-1: none)."""

    index: int
    odom_from_cam: np.ndarray
    xy_px: np.ndarray
    descriptors: np.ndarray
    point_row: np.ndarray
    n_tracked_ref: int = 0  # points tracked in the first frame after this keyframe
    #: For features without a point: (N,) index into ``first_poses`` of the keyframe that saw the
    #: feature first (-1: this one), and (N, 2) its pixel there. Triangulating from the first sighting
    #: rather than from the previous keyframe keeps the baseline growing until the parallax suffices.
    first_pose_index: np.ndarray | None = None
    first_xy_px: np.ndarray | None = None
    first_poses: list = field(default_factory=list)  # odom_from_cam (4, 4) of earlier keyframes


class ReferenceVO:
    """Monocular VO with barometric scale. Implements nav_under_test.contract.navigator.Navigator."""

    Params = ReferenceVoParams

    def __init__(self, params: ReferenceVoParams | dict | None = None):
        self.params = params if isinstance(params, ReferenceVoParams) else ReferenceVoParams(**(params or {}))
        p = self.params
        self._extractor = OrbExtractor(OrbSettings(p.n_features, p.scale_factor, p.n_levels,
                                                   p.ini_th_fast, p.min_th_fast))
        self._calib: CameraCalibration | None = None

    # ---- Navigator interface -------------------------------------------------------------
    def reset(self, calibration: CameraCalibration) -> None:
        self._calib = calibration
        self._K = calibration.K
        self._px = calibration.width_px / _REFERENCE_WIDTH_PX  # pixel-threshold scale
        # Thresholds on measurement noise (RANSAC, the robust weights) do not shrink below their reference
        # pixels: a keypoint is located to about a pixel whatever the image's size, so at a quarter of the
        # resolution a 2 px RANSAC threshold scaled to 0.5 px rejected most true matches (tracking lost
        # on 53 % of the frames of fpv_strike_forest_short, 3 % with the floor).
        self._noise_px = max(self._px, 1.0)
        self._reset_counter = 0
        self._ground_offsets_m: list[float] = []  # barometric altitude minus height above the ground below
        self._prev_frame_sensors: _Inertial | None = None  # the last frame's, for the rolling shutter
        self._gyro = _GyroIntegrator()
        self._gravity = _Gravity(self.params)
        p = self.params
        self._scale = GroundHeightScale(p.ground_sigma_m, p.scale_drift_per_sqrt_s)
        self._odometry = MetricOdometry()
        self._restart()

    def process(self, frame: Frame, sensors: Sensors) -> Estimate:
        if self._calib is None:
            raise RuntimeError("ReferenceVO.process called before reset()")
        gray = frame.image if frame.image.ndim == 2 else cv2.cvtColor(frame.image, cv2.COLOR_RGB2GRAY)
        feats = self._extractor.detect_and_compute(np.ascontiguousarray(gray))
        g_from_body = self._gyro.at(frame.t_s, sensors.imu)
        down_body, trusted = self._gravity.update(frame.t_s, sensors.imu, sensors.attitude_ned_from_body, g_from_body,
                                                  self._velocity_body_mps)
        if self._gravity.straight_levelling_now and self._gravity.origin_on_ahrs:
            self._regravitate()
        sensors = _Inertial(frame.t_s, sensors, g_from_body, self._calib.body_from_cam[:3, :3].T @ down_body, trusted,
                            self._gravity.relative_tilt_sigma_rad, self._gravity.error_coeffs)
        xy = self._unroll(feats.xy_px, self._undistort(feats.xy_px), sensors)
        self._prev_frame_sensors = sensors
        if self._keyframe is None:
            estimate = self._initialise(frame, sensors, feats, xy)
        else:
            estimate = self._track(frame, sensors, feats, xy)
        return self._metric(estimate) if self.params.baro_scale else estimate

    def _regravitate(self) -> None:
        """A levelling on the accelerometer in straight flight replaced the autopilot's tilt the map started
        from: that says where gravity is, not that the camera moved against its map. So the map's
        gravity (the odometry frame's down) takes the same correction, carried into the map by the last
        tracked pose and its gyro attitude, rather than the next PnP tilting the camera against the map
        by the difference (at 120 m a 0.4 deg difference is a 0.8 m step sideways). Once per map. Not
        for a levelling in a turn, which rests on the VO's own velocity (omega x v): on the ISR orbit
        taking it as the map's gravity tilted the whole orbit (anchored ATE 2.5 -> 4.3 %)."""
        last, inertial = self._last_pose, self._last_sensors
        if self._down_odom is None or last is None or inertial is None or inertial.g_from_body is None:
            return
        odom_from_g = last[:3, :3] @ self._calib.body_from_cam[:3, :3].T @ inertial.g_from_body.T
        down = odom_from_g @ self._gravity.down_g
        self._down_odom = down / np.linalg.norm(down)
        self._gravity.mark_origin(self._gravity.error_coeffs)
        if self._drift is not None:
            self._drift.down_odom = self._down_odom
            self._drift.tilt_var_rad2 = np.radians(self.params.level_tilt_sigma_deg) ** 2

    def _metric(self, estimate: Estimate) -> Estimate:
        """The estimate with the map's scale kept on the barometer: the map's pose (map metres, scaled once
        at initialisation) through the keyframes' scale (GroundHeightScale, updated in _new_keyframe) and
        MetricOdometry (scaled increments, no jumps).
        The position covariance is scaled with it, plus the scale's own uncertainty over the distance
        flown since the map started (its errors do not average out: they are summed, not added in
        quadrature)."""
        pose = estimate.odom_from_cam
        if pose is None:
            return estimate
        self._scale.predict(estimate.t_s)
        s, sigma = self._scale.estimate[0], self._scale.sigma_with_bias
        previous = self._odometry.last_centre
        out = self._odometry.update(pose, s)
        if previous is not None:
            self._scale_error_m = self._scale_error_m + sigma * (pose[:3, 3] - previous)
        cov = estimate.position_cov_m2
        if cov is not None:
            cov = s * s * np.asarray(cov) + np.outer(self._scale_error_m, self._scale_error_m)
        info = {**estimate.info, "scale": round(float(s), 5)}
        return replace(estimate, odom_from_cam=out, position_cov_m2=cov, info=info)

    def close(self) -> None:
        self._keyframe = None

    # ---- internals -----------------------------------------------------------------------
    def _restart(self) -> None:
        self._keyframe: _Keyframe | None = None
        self._map = _PointMap()
        self._down_odom: np.ndarray | None = None  # (3,) gravity direction in the odometry frame
        self._drift: Drift | None = None  # the error accumulated since initialisation
        self._init_ref: tuple | None = None  # (frame index, features, undistorted xy, sensors)
        self._last_pose: np.ndarray | None = None
        self._last_sensors: _Inertial | None = None  # at the last pose
        self._velocity: np.ndarray = np.eye(4)  # prev_from_current of the last step
        self._velocity_body_mps: np.ndarray | None = None  # (3,) body FRD, m/s (_window_velocity)
        self._window_poses: list[tuple[float, np.ndarray]] = []  # (t_s, odom_from_cam) over gravity_window_s
        self._lost_frames = 0
        self._scale.reset()  # a new map: its own scale, from its own initialisation
        self._odometry.reset()
        self._scale_error_m = np.zeros(3)  # the scale's sigma summed over the map's increments, m

    def _undistort(self, xy_px: np.ndarray) -> np.ndarray:
        c = self._calib
        if c.distortion_model == "none" or not len(xy_px) or not any(c.distortion):
            return xy_px.astype(np.float64)
        pts = xy_px.reshape(-1, 1, 2).astype(np.float64)
        if c.distortion_model == "kannala_brandt":
            out = cv2.fisheye.undistortPoints(pts, self._K, np.array(c.distortion[:4]), P=self._K)
        else:
            out = cv2.undistortPoints(pts, self._K, np.array(c.distortion), P=self._K)
        return out.reshape(-1, 2)

    def _pixels(self, xyz_cam: np.ndarray) -> np.ndarray:
        """(N, 3) points or rays in the camera frame -> (N, 2) pinhole pixels (inf/NaN behind)."""
        K = self._K
        with np.errstate(divide="ignore", invalid="ignore"):
            return xyz_cam[:, :2] / xyz_cam[:, 2:3] * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]

    def _rays(self, xy_px: np.ndarray) -> np.ndarray:
        """(N, 2) undistorted pixels -> (N, 3) rays (x, y, 1) in the camera frame."""
        return np.column_stack([xy_px, np.ones(len(xy_px))]) @ np.linalg.inv(self._K).T

    def _unroll(self, raw_xy_px: np.ndarray, xy_px: np.ndarray, sensors: _Inertial) -> np.ndarray:
        """Rolling-shutter compensation for rotation: each row is exposed at its own time, so in a
        roll or a turn a global-shutter model misplaces features by tens of pixels. Rotate each
        feature's bearing from its row's time to the middle row's (the frame's timestamp) with the
        camera's angular rate over the last frame interval (from the gyro). raw_xy_px:
        (N, 2) pixels as the sensor read them (for the row), xy_px: (N, 2) undistorted. Returns the
        (N, 2) undistorted pixels a global shutter at the frame time would have seen. The
        translation during the readout is left alone: at constant velocity it is the same every
        frame."""
        c = self._calib
        prev = self._prev_frame_sensors
        if not c.line_time_s or prev is None or not len(xy_px):
            return xy_px
        # Angular rate in the camera frame: cam_prev_from_cam_cur = exp([w] dt).
        dt = sensors.t_s - prev.t_s if sensors.t_s > prev.t_s else 1.0 / c.fps
        rotvec = cv2.Rodrigues(self._cur_from_ref_rotation(prev, sensors).T)[0].ravel() / dt
        dt_row = (raw_xy_px[:, 1] - (c.height_px - 1) / 2.0) * c.line_time_s  # (N,) s after the middle row
        bearing = self._rays(xy_px)
        # First order: exp([w dt]) b ~ b + (w dt) x b (a few tenths of a degree at most).
        bearing = bearing + np.cross(rotvec[None, :] * dt_row[:, None], bearing)
        return self._pixels(bearing)

    def _estimate(self, frame: Frame, state: TrackingState, pose=None, cov: PoseCovariance | None = None, n=0,
                  kp=None, **info) -> Estimate:
        """The Estimate of this frame; ``cov`` the pose's own covariance (against its map), to which the
        drift since initialisation is added (None: no covariance sent)."""
        position_cov = rotation_cov = None
        if pose is not None and cov is not None and self._drift is not None:
            position_cov = self._drift.position_cov(pose[:3, 3], cov)
            rotation_cov = self._drift.rotation_cov(cov)
        return Estimate(t_s=frame.t_s, state=state, odom_from_cam=pose, position_cov_m2=position_cov,
                        rotation_cov_rad2=rotation_cov, reset_counter=self._reset_counter, num_tracked=n,
                        keypoints_px=kp, info=info)

    @staticmethod
    def _down_cam(sensors: _Inertial) -> np.ndarray:
        """(3,) gravity direction in the camera frame (see _Gravity)."""
        return sensors.down_cam

    def _initialise(self, frame: Frame, sensors: _Inertial, feats: Features, xy: np.ndarray) -> Estimate:
        p = self.params
        if self._init_ref is None or len(self._init_ref[1]) < 100:
            self._init_ref = (frame.index, feats, xy, sensors)
            return self._estimate(frame, TrackingState.NOT_INITIALIZED)
        _, ref_feats, ref_xy, ref_sensors = self._init_ref
        m = match_descriptors(feats.descriptors, ref_feats.descriptors, p.max_hamming_bits, p.ratio)
        if len(m) < 100:
            self._init_ref = (frame.index, feats, xy, sensors)  # lost the reference: start over here
            return self._estimate(frame, TrackingState.NOT_INITIALIZED)
        # Parallax from translation only: take out the rotation the gyro measured between the frames.
        cur_from_ref = self._cur_from_ref_rotation(ref_sensors, sensors)
        derotated = self._pixels(self._rays(ref_xy[m[:, 1]]) @ cur_from_ref.T)
        flow = np.median(np.linalg.norm(xy[m[:, 0]] - derotated, axis=1))
        if flow < p.init_min_parallax_px * self._px:
            return self._estimate(frame, TrackingState.NOT_INITIALIZED, matches=len(m))
        result = self._two_view_init(ref_xy[m[:, 1]], xy[m[:, 0]], ref_sensors, sensors)
        if result is None:  # not enough parallax yet: keep the reference, wait for a wider baseline
            return self._estimate(frame, TrackingState.NOT_INITIALIZED, matches=len(m))
        ref_from_cur, xyz_ref, inlier, scale_var = result
        self._down_odom = self._down_cam(ref_sensors)  # the odometry frame is the reference camera's
        self._gravity.mark_origin(ref_sensors.down_error_coeffs)
        if p.gravity_prior and sensors.down_trusted:
            # Solved as every later frame will be (the tilt the autopilot's, position and yaw fitted to
            # the new map): the homography's own tilt differs from the autopilot's by tenths of a degree,
            # which at 120 m puts this pose half a metre from where the next frame's PnP puts it.
            cam_from_ref = se3_inverse(ref_from_cur)
            rvec, tvec = self._level(cv2.Rodrigues(cam_from_ref[:3, :3])[0], cam_from_ref[:3, 3].reshape(3, 1),
                                     xyz_ref, xy[m[inlier, 0]], self._down_cam(sensors))
            ref_from_cur = se3_inverse(se3(cv2.Rodrigues(rvec)[0], tvec.ravel()))
        # The reference frame is the odometry origin; this frame becomes the first keyframe.
        rows = self._map.add(xyz_ref, feats.descriptors[m[inlier, 0]], frame.index)
        point_row = np.full(len(feats), -1)
        point_row[m[inlier, 0]] = rows
        self._keyframe = _Keyframe(frame.index, ref_from_cur, xy, feats.descriptors, point_row)
        self._last_pose = ref_from_cur
        self._last_sensors = sensors
        self._velocity = np.eye(4)
        self._init_ref = None
        self._drift = Drift(0.0 if p.baro_scale else scale_var, self._down_odom,  # the scale filter's own
                            tilt_var_rad2=np.radians(p.ahrs_tilt_sigma_deg) ** 2, yaw_per_turn=p.yaw_error_per_turn / self._px)
        self._drift.track(ref_from_cur[:3, 3], ref_from_cur[:3, :3])
        zero = np.zeros((3, 3))  # the young map's yaw error turns everything flown from here
        self._drift.add_keyframe(ref_from_cur[:3, 3], PoseCovariance(zero, zero, np.radians(p.init_yaw_sigma_deg / self._px) ** 2))
        cov = self._pose_covariance(xyz_ref, xy[m[inlier, 0]], se3_inverse(ref_from_cur),
                                    tilt_known=p.gravity_prior and sensors.down_trusted)
        estimate = self._estimate(frame, TrackingState.OK, ref_from_cur, cov, int(inlier.sum()),
                                  feats.xy_px[m[inlier, 0]], initialised=True,
                                  features=feature_sets(feats.xy_px, m[inlier, 0], m[~inlier, 0], m[inlier, 0]))
        if cov is not None:
            self._drift.add_keyframe(ref_from_cur[:3, 3], cov)
        return estimate

    def _cur_from_ref_rotation(self, ref_sensors: _Inertial, cur_sensors: _Inertial) -> np.ndarray:
        """(3, 3) rotation of the camera between two frames, cam_cur_from_cam_ref: from the gyro, or
        from the autopilot's attitudes when there is no IMU. The autopilot's attitude is its filter's:
        sampled at its own rate, delivered late, and pulled by the accelerometer's levelling in turns."""
        body_from_cam = self._calib.body_from_cam[:3, :3]
        if ref_sensors.g_from_body is not None and cur_sensors.g_from_body is not None:
            ref, cur = ref_sensors.g_from_body, cur_sensors.g_from_body
        else:
            ref, cur = ref_sensors.sensors.attitude_ned_from_body, cur_sensors.sensors.attitude_ned_from_body
        return (cur @ body_from_cam).T @ (ref @ body_from_cam)

    def _two_view_init(self, x_ref: np.ndarray, x_cur: np.ndarray, ref_sensors: _Inertial, cur_sensors: _Inertial):
        """Homography init. x_ref, x_cur: (M, 2) matched undistorted pixels. Returns
        (ref_from_cur (4, 4) metric, xyz in the ref camera frame (K, 3) m, (M,) mask of the matches
        triangulated, the relative variance of the barometric scale) or None.

        Of the up to four decompositions, only those whose rotation agrees with the autopilot's
        rotation between the two frames (the gyro's; within ``init_max_rotation_error_deg``) compete."""
        K = self._K
        cur_from_ref_ahrs = self._cur_from_ref_rotation(ref_sensors, cur_sensors)
        H, mask = cv2.findHomography(x_ref, x_cur, cv2.RANSAC, 3.0 * self._noise_px)
        if H is None or mask.sum() < 60:
            return None
        inl = mask.ravel().astype(bool)
        _, rotations, translations, _ = cv2.decomposeHomographyMat(H, K)
        best = None
        max_err = np.radians(self.params.init_max_rotation_error_deg)
        for R, t in zip(rotations, translations):
            # (R, t) maps ref-camera points to current-camera points: X_cur = R X_ref + t, |t| = baseline / d.
            if np.arccos(np.clip((np.trace(R.T @ cur_from_ref_ahrs) - 1) / 2, -1, 1)) > max_err:
                continue
            cur_from_ref = se3(R, t.ravel())
            xyz, good = self._triangulate(np.eye(4), cur_from_ref, x_ref[inl], x_cur[inl])
            score = int(good.sum())
            if best is None or score > best[0]:
                best = (score, cur_from_ref, xyz, good)
        if best is None or best[0] < 50:
            return None
        # The map starts from the homography's inliers (the dominant plane: over forest, the crowns).
        score, cur_from_ref, xyz_in, good_in = best
        good = np.zeros(len(x_ref), bool)
        good[np.flatnonzero(inl)[good_in]] = True
        xyz = np.full((len(x_ref), 3), np.nan)
        xyz[np.flatnonzero(inl)] = xyz_in
        # The scale needs the ground, which is mostly the homography's outliers when the crowns are
        # its plane (16 m trees at 120 m: 8 px of extra parallax): with the motion known, every match
        # that triangulates consistently counts for the ground height.
        xyz_all, good_all = self._triangulate(np.eye(4), cur_from_ref, x_ref, x_cur)
        ground = self._ground_height(xyz_all[good_all], x_ref[good_all], self._down_cam(ref_sensors))
        height_m = ref_sensors.sensors.baro_alt_m - self._ground_offset_m()
        if ground is None or height_m <= 1.0:
            return None
        height_vo, roughness = ground
        scale = height_m / height_vo
        ref_from_cur = se3_inverse(cur_from_ref)
        ref_from_cur[:3, 3] *= scale
        return ref_from_cur, xyz[good] * scale, good, (roughness / height_vo) ** 2

    def _ground_height(self, xyz_cam: np.ndarray, xy_px: np.ndarray,
                       down_cam: np.ndarray) -> tuple[float, float] | None:
        """(height, roughness): the height of the camera above the ground at its nadir and the robust spread
        of the ground candidates about the fitted plane (1.4826 MAD), both in the units of ``xyz_cam``
        (K, 3) points of the camera frame seen at (K, 2) pixels; down_cam: (3,) gravity in the camera frame.
        None when the plane cannot be fitted.

        Features lie on tree crowns and roofs as much as on the ground, so the median depth would
        measure the height above the canopy (13 % short over 16 m trees at 120 m). The ground is
        the deepest surface: in each cell of a 4 x 3 image grid the deepest fifth of the points are
        ground candidates, and a plane through them (least squares, slope allowed) gives the depth
        below the camera."""
        depth = xyz_cam @ down_cam
        w, h = self._calib.width_px, self._calib.height_px
        cell = (np.clip((xy_px[:, 0] * 4 / w).astype(int), 0, 3) * 3
                + np.clip((xy_px[:, 1] * 3 / h).astype(int), 0, 2))
        ground = np.zeros(len(depth), bool)
        cells_used = 0
        for c in np.unique(cell):
            in_cell = cell == c
            if in_cell.sum() >= 8:
                ground |= in_cell & (depth >= np.percentile(depth[in_cell], 80))
                cells_used += 1
        if cells_used < 6 or ground.sum() < 10:
            return None  # the plane would be extrapolated from one side of the image
        # Horizontal axes of the camera frame (perpendicular to gravity) for the plane's slope.
        e1 = np.cross(down_cam, [0.0, 0.0, 1.0] if abs(down_cam[2]) < 0.9 else [1.0, 0.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(down_cam, e1)
        pts = xyz_cam[ground]
        A = np.column_stack([np.ones(len(pts)), pts @ e1, pts @ e2])
        b = depth[ground]
        coef, *_ = np.linalg.lstsq(A, b, rcond=None)
        resid = b - A @ coef  # one refit without gross outliers (mistriangulated points)
        mad = np.median(np.abs(resid - np.median(resid))) + 1e-9
        keep = np.abs(resid) < 3.0 * 1.4826 * mad
        if keep.sum() >= 10:
            coef, *_ = np.linalg.lstsq(A[keep], b[keep], rcond=None)
            resid = b[keep] - A[keep] @ coef
        height = float(coef[0])  # the plane's depth straight below the camera
        roughness = 1.4826 * float(np.median(np.abs(resid - np.median(resid))))
        return (height, roughness) if np.isfinite(height) and height > 0 else None

    def _triangulate(self, a_from_odom: np.ndarray, b_from_odom: np.ndarray, xa: np.ndarray, xb: np.ndarray):
        """Triangulate (M, 2) pixel pairs seen by cameras a and b (poses given as cam_from_odom).
        Returns (M, 3) points in the odometry frame and a (M,) mask of points that pass the checks:
        in front of both cameras, reprojection < ransac_reproj_px, parallax > min_parallax_deg."""
        K = self._K
        X = cv2.triangulatePoints(K @ a_from_odom[:3], K @ b_from_odom[:3], xa.T.astype(np.float64),
                                  xb.T.astype(np.float64))
        with np.errstate(divide="ignore", invalid="ignore"):
            xyz = (X[:3] / X[3]).T
        good = np.isfinite(xyz).all(axis=1)
        xyz_a = xyz @ a_from_odom[:3, :3].T + a_from_odom[:3, 3]
        xyz_b = xyz @ b_from_odom[:3, :3].T + b_from_odom[:3, 3]
        good &= (xyz_a[:, 2] > 0) & (xyz_b[:, 2] > 0)
        tol = self.params.ransac_reproj_px * self._noise_px
        with np.errstate(divide="ignore", invalid="ignore"):
            for xyz_c, x in ((xyz_a, xa), (xyz_b, xb)):
                good &= np.linalg.norm(self._pixels(xyz_c) - x, axis=1) < tol
            ca = -a_from_odom[:3, :3].T @ a_from_odom[:3, 3]
            cb = -b_from_odom[:3, :3].T @ b_from_odom[:3, 3]
            ra = xyz - ca
            rb = xyz - cb
            cosang = np.sum(ra * rb, axis=1) / (np.linalg.norm(ra, axis=1) * np.linalg.norm(rb, axis=1))
        good &= cosang < np.cos(np.radians(self.params.min_parallax_deg))
        return xyz, good

    def _project(self, cam_from_odom: np.ndarray, xyz_odom: np.ndarray, margin_px: float):
        """Map points -> (M, 2) pixels under a pose and the (M,) mask of those in front and in view."""
        pc = xyz_odom @ cam_from_odom[:3, :3].T + cam_from_odom[:3, 3]
        front = pc[:, 2] > 1e-3
        uv = self._pixels(pc)
        w, h = self._calib.width_px, self._calib.height_px
        inside = front & (uv[:, 0] > -margin_px) & (uv[:, 0] < w + margin_px) & \
            (uv[:, 1] > -margin_px) & (uv[:, 1] < h + margin_px)
        return uv, inside

    def _match_map(self, feats: Features, xy: np.ndarray, predicted_odom_from_cam: np.ndarray, radius_px: float):
        """Search by projection: (K, 2) (map row, feature) pairs."""
        uv, visible = self._project(se3_inverse(predicted_odom_from_cam), self._map.xyz, radius_px)
        rows = np.flatnonzero(visible)
        pairs = match_by_projection(self._map.desc[rows], uv[rows], feats.descriptors, xy, radius_px,
                                    self.params.max_hamming_bits, self.params.ratio)
        pairs[:, 0] = rows[pairs[:, 0]]
        return pairs

    def _match_keyframe(self, feats: Features) -> np.ndarray:
        """Descriptor-only matching to the last keyframe's points: (K, 2) (map row, feature) pairs."""
        kf = self._keyframe
        m = match_descriptors(feats.descriptors, kf.descriptors, self.params.max_hamming_bits, self.params.ratio)
        rows = kf.point_row[m[:, 1]] if len(m) else np.zeros(0, np.int64)
        ok = rows >= 0
        return np.column_stack([rows[ok], m[ok, 0]]).astype(np.int64)

    def _track(self, frame: Frame, sensors: _Inertial, feats: Features, xy: np.ndarray) -> Estimate:
        p = self.params
        # Prediction: translation at constant velocity, rotation from the gyro (as a VIO takes it): a
        # turn's roll-in is a sudden rotation no model predicts.
        predicted = self._last_pose @ self._velocity
        predicted[:3, :3] = self._last_pose[:3, :3] @ self._cur_from_ref_rotation(self._last_sensors, sensors).T
        pose = None
        # Widening search: the prediction's window, three times it, then descriptors alone.
        for attempt in range(3):
            if attempt < 2:
                pairs = self._match_map(feats, xy, predicted, p.search_radius_px * self._px * (1 + 2 * attempt))
            else:
                pairs = self._match_keyframe(feats)
            if len(pairs) >= p.min_pnp_inliers:
                pose, inliers, cov = self._solve_pnp(self._map.xyz[pairs[:, 0]], xy[pairs[:, 1]], predicted, sensors)
                if pose is not None and len(inliers) >= p.min_pnp_inliers:
                    break
                pose = None
        if pose is None:
            return self._lost(frame)
        tracked = pairs[inliers]
        self._map.last_seen[tracked[:, 0]] = frame.index
        self._lost_frames = 0
        self._velocity = se3_inverse(self._last_pose) @ pose
        self._velocity_body_mps = self._window_velocity(sensors.t_s, pose)
        self._last_pose = pose
        self._last_sensors = sensors
        kf = self._keyframe
        n_in = len(tracked)
        if kf.n_tracked_ref == 0:
            kf.n_tracked_ref = n_in
        baseline = np.linalg.norm(pose[:3, 3] - kf.odom_from_cam[:3, 3]) / self._median_depth(kf)
        weak = n_in < p.keyframe_tracked_fraction * kf.n_tracked_ref or n_in < p.min_tracked
        new_keyframe = ((weak and baseline >= p.min_keyframe_baseline) or n_in < 1.5 * p.min_pnp_inliers
                        or frame.index - kf.index >= p.max_keyframe_gap_frames)
        new = self._new_keyframe(frame, sensors, feats, xy, tracked, pose) if new_keyframe else np.zeros(0, np.int64)
        outliers = np.setdiff1d(np.delete(pairs[:, 1], inliers), tracked[:, 1])  # matched, never an inlier
        self._drift.track(pose[:3, 3], pose[:3, :3])
        estimate = self._estimate(frame, TrackingState.OK, pose, cov, n_in, feats.xy_px[tracked[:, 1]],
                                  keyframe=self._keyframe.index, map_points=len(self._map),
                                  features=feature_sets(feats.xy_px, tracked[:, 1], outliers, new))
        if new_keyframe and cov is not None:  # its error, against the map it tracked, is every later pose's
            floor = np.radians(p.keyframe_yaw_sigma_deg / self._px) ** 2
            self._drift.add_keyframe(pose[:3, 3], replace(cov, yaw_var_rad2=cov.yaw_var_rad2 + floor))
        return estimate

    def _window_velocity(self, t_s: float, odom_from_cam: np.ndarray) -> np.ndarray | None:
        """(3,) the mean velocity over the last gravity_window_s, m/s (map metres), in the body FRD frame of
        the window's middle pose, as _Gravity takes it with the window's mean rate; None until the poses
        span most of a window (a frame-to-frame velocity carries the pose jitter: metres per second)."""
        window_s = self.params.gravity_window_s
        self._window_poses.append((t_s, odom_from_cam))
        self._window_poses = [(t, q) for t, q in self._window_poses if t >= t_s - window_s]
        t0, first = self._window_poses[0]
        if t_s - t0 < 0.9 * window_s:
            return None
        middle = self._window_poses[len(self._window_poses) // 2][1]
        v_odom = (odom_from_cam[:3, 3] - first[:3, 3]) / (t_s - t0)
        return self._calib.body_from_cam[:3, :3] @ middle[:3, :3].T @ v_odom

    def _median_depth(self, kf: _Keyframe) -> float:
        """Median depth of the keyframe's points along its optical axis, metres."""
        rows = kf.point_row[kf.point_row >= 0]
        if not len(rows):
            return 1.0
        cam_from_odom = se3_inverse(kf.odom_from_cam)
        depth = self._map.xyz[rows] @ cam_from_odom[2, :3] + cam_from_odom[2, 3]
        return float(np.median(depth))

    def _solve_pnp(self, xyz_odom: np.ndarray, xy_px: np.ndarray, predicted_odom_from_cam: np.ndarray,
                   sensors: _Inertial):
        """RANSAC PnP + LM refinement (then the gravity prior, when on). xyz_odom: (K, 3) map points,
        xy_px: (K, 2) undistorted pixels. Returns (odom_from_cam (4, 4), inlier indices, the pose's
        covariance against the map (PoseCovariance, odometry frame; None when undetermined)) or
        (None, [], None)."""
        p = self.params
        K = self._K
        tol = p.ransac_reproj_px * self._noise_px
        guess = se3_inverse(predicted_odom_from_cam)  # cam_from_odom
        rvec0, _ = cv2.Rodrigues(guess[:3, :3])
        tvec0 = guess[:3, 3].reshape(3, 1).copy()
        ok, rvec, tvec, inliers = cv2.solvePnPRansac(
            xyz_odom, xy_px, K, None, rvec0.copy(), tvec0.copy(), useExtrinsicGuess=True,
            iterationsCount=100, reprojectionError=tol, confidence=0.999, flags=cv2.SOLVEPNP_ITERATIVE)
        if not ok or inliers is None or len(inliers) < p.min_pnp_inliers:
            return None, [], None
        inliers = inliers.ravel()
        rvec, tvec = cv2.solvePnPRefineLM(xyz_odom[inliers], xy_px[inliers], K, None, rvec, tvec)
        leveled = p.gravity_prior and self._down_odom is not None and sensors.down_trusted
        if leveled:
            rvec, tvec = self._level(rvec, tvec, xyz_odom[inliers], xy_px[inliers], self._down_cam(sensors))
        proj, _ = cv2.projectPoints(xyz_odom[inliers], rvec, tvec, K, None)
        keep = np.linalg.norm(proj.reshape(-1, 2) - xy_px[inliers], axis=1) < tol
        inliers = inliers[keep]
        R, _ = cv2.Rodrigues(rvec)
        odom_from_cam = se3_inverse(se3(R, tvec.ravel()))
        cov = self._pose_covariance(xyz_odom[inliers], xy_px[inliers], se3(R, tvec.ravel()), tilt_known=leveled,
                                    tilt_sigma_rad=sensors.down_tilt_sigma_rad)
        return odom_from_cam, inliers, cov

    def _pose_covariance(self, xyz_odom: np.ndarray, xy_px: np.ndarray, cam_from_odom: np.ndarray,
                         tilt_known: bool, tilt_sigma_rad: float = 0.0) -> PoseCovariance | None:
        """The covariance of pose ``cam_from_odom`` (4, 4) fitted to (K, 3) points seen at (K, 2) undistorted
        pixels, from the reprojection residuals and Jacobian (nav_under_test/vo_covariance.py); with
        tilt_known, tilt_sigma_rad is the gravity's tilt error relative to the map's origin, rad."""
        rvec = cv2.Rodrigues(cam_from_odom[:3, :3])[0]
        tvec = cam_from_odom[:3, 3].reshape(3, 1)
        proj, jac = cv2.projectPoints(np.asarray(xyz_odom, np.float64), rvec, tvec, self._K, None)
        resid = proj.reshape(-1, 2) - xy_px
        return pnp_covariance(jac[:, :6], resid, rvec, tvec, self._down_odom, tilt_known, self._noise_px,
                              tilt_sigma_rad ** 2)

    def _level(self, rvec: np.ndarray, tvec: np.ndarray, xyz_odom: np.ndarray, xy_px: np.ndarray,
               down_cam: np.ndarray):
        """The gravity prior: rotate the PnP attitude by the smallest rotation that brings the odometry
        frame's gravity onto the autopilot's (``down_cam`` (3,), camera frame), keeping yaw, then
        re-fit the translation alone to the (K, 3) points and (K, 2) pixels (Gauss-Newton). Returns
        (rvec, tvec) of cam_from_odom."""
        R, _ = cv2.Rodrigues(rvec)
        a = R @ self._down_odom
        axis = np.cross(a, down_cam)
        angle = np.arctan2(np.linalg.norm(axis), float(a @ down_cam))
        if angle > 1e-9:
            R = cv2.Rodrigues(axis / np.linalg.norm(axis) * angle)[0] @ R
        K = self._K
        t = tvec.ravel().astype(float).copy()
        xyz_r = xyz_odom @ R.T
        for _ in range(5):
            pc = xyz_r + t
            z = pc[:, 2]
            r = np.concatenate([K[0, 0] * pc[:, 0] / z + K[0, 2] - xy_px[:, 0], K[1, 1] * pc[:, 1] / z + K[1, 2] - xy_px[:, 1]])
            zero = np.zeros_like(z)
            J = np.concatenate([np.column_stack([K[0, 0] / z, zero, -K[0, 0] * pc[:, 0] / z**2]),
                                np.column_stack([zero, K[1, 1] / z, -K[1, 1] * pc[:, 1] / z**2])])
            # Huber weights, so that an outlier PnP kept does not pull the translation.
            w = np.minimum(1.0, 2.0 * self._noise_px / np.maximum(np.abs(r), 1e-9))
            step = np.linalg.lstsq(J * w[:, None], -r * w, rcond=None)[0]
            t += step
            if np.linalg.norm(step) < 1e-6:
                break
        return cv2.Rodrigues(R)[0], t.reshape(3, 1)

    def _new_keyframe(self, frame: Frame, sensors: _Inertial, feats: Features, xy: np.ndarray, tracked: np.ndarray,
                      pose: np.ndarray) -> np.ndarray:
        """Make this frame the keyframe; returns the indices of its features that became new map points."""
        kf = self._keyframe
        new = []
        n = len(feats)
        point_row = np.full(n, -1)
        point_row[tracked[:, 1]] = tracked[:, 0]
        self._map.desc[tracked[:, 0]] = feats.descriptors[tracked[:, 1]]  # keep the appearance fresh
        # Features seen by no map point: match to the old keyframe's pointless features, triangulate.
        free = np.flatnonzero(point_row < 0)
        kf_free = np.flatnonzero(kf.point_row < 0)
        m = match_descriptors(feats.descriptors[free], kf.descriptors[kf_free], self.params.max_hamming_bits,
                              self.params.ratio)
        fresh = np.column_stack([free[m[:, 0]], kf_free[m[:, 1]]]) if len(m) else np.zeros((0, 2), np.int64)
        poses = list(kf.first_poses) + [kf.odom_from_cam]
        own = len(poses) - 1
        kf_first = np.full(len(kf.xy_px), own) if kf.first_pose_index is None else \
            np.where(kf.first_pose_index < 0, own, kf.first_pose_index)
        kf_first_xy = kf.xy_px if kf.first_xy_px is None else \
            np.where((kf.first_pose_index < 0)[:, None], kf.xy_px, kf.first_xy_px)
        first_index = np.full(n, -1)
        first_xy = xy.copy()
        cam_from_odom = se3_inverse(pose)
        for k in np.unique(kf_first[fresh[:, 1]]) if len(fresh) else []:
            sel = fresh[kf_first[fresh[:, 1]] == k]
            pts, good = self._triangulate(se3_inverse(poses[k]), cam_from_odom, kf_first_xy[sel[:, 1]], xy[sel[:, 0]])
            if good.any():
                point_row[sel[good, 0]] = self._map.add(pts[good], feats.descriptors[sel[good, 0]], frame.index)
                new.append(sel[good, 0])
            # Not enough parallax yet: remember where the feature was first seen.
            first_index[sel[~good, 0]] = k
            first_xy[sel[~good, 0]] = kf_first_xy[sel[~good, 1]]
        used = np.unique(first_index[first_index >= 0])
        renumber = np.full(len(poses), -1)
        renumber[used] = np.arange(len(used))
        first_index = np.where(first_index >= 0, renumber[np.maximum(first_index, 0)], -1)
        self._update_ground_offset(pose, point_row, xy, sensors)
        remap = self._map.prune(frame.index, self.params.map_max_age_frames)
        point_row = np.where(point_row >= 0, remap[np.maximum(point_row, 0)], -1)
        self._keyframe = _Keyframe(frame.index, pose, xy, feats.descriptors, point_row,
                                   first_pose_index=first_index, first_xy_px=first_xy,
                                   first_poses=[poses[int(k)] for k in used])
        return np.concatenate(new) if new else np.zeros(0, np.int64)

    def _ground_offset_m(self) -> float:
        """Height of the ground below above the barometer's zero (the take-off ground), metres: the
        median over the last keyframes (0 before the first map: the vehicle starts above home)."""
        return float(np.median(self._ground_offsets_m[-15:])) if self._ground_offsets_m else 0.0

    def _update_ground_offset(self, pose: np.ndarray, point_row: np.ndarray, xy: np.ndarray,
                              sensors: _Inertial) -> None:
        """Learn how far the ground below lies from the barometer's zero (the take-off ground), for the
        scale of a restart: offset = baro altitude - the camera's height above the ground below it."""
        seen = point_row >= 0
        if seen.sum() < 100:
            return
        cam_from_odom = se3_inverse(pose)
        xyz_cam = self._map.xyz[point_row[seen]] @ cam_from_odom[:3, :3].T + cam_from_odom[:3, 3]
        ground = self._ground_height(xyz_cam, xy[seen], self._down_cam(sensors))
        if ground is not None:
            if self.params.baro_scale:
                self._scale.update(sensors.t_s, sensors.sensors.baro_alt_m, ground[0], ground[1])
            s = self._scale.estimate[0] if self.params.baro_scale else 1.0
            self._ground_offsets_m.append(float(sensors.sensors.baro_alt_m - s * ground[0]))

    def _lost(self, frame: Frame) -> Estimate:
        self._lost_frames += 1
        if self._lost_frames > self.params.max_lost_frames:
            self._reset_counter += 1
            self._restart()
            return self._estimate(frame, TrackingState.LOST)
        return self._estimate(frame, TrackingState.RECENTLY_LOST)
