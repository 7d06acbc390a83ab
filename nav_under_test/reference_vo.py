"""The built-in reference monocular VO: ORB features, ratio-test matching, PnP against a keyframe map.

How it works (ORB-SLAM's tracking idea, without its back end):

1. Every frame: ORB features (nav_under_test.orb_features: 2000 / 8 levels / 1.15 / FAST 15,7),
   matched to the current keyframe by the seed's ratio rule.
2. Initialisation: the first frame is keyframe 0. Once the matches to it have enough parallax,
   a RANSAC homography is fitted and decomposed (a nadir camera sees near-planar ground, where the
   essential matrix degenerates); the decomposition whose triangulated points lie in front of both
   cameras wins. Metric scale comes from the barometer: the triangulated ground below the camera
   must lie ``baro_alt_m`` below it, along gravity as the autopilot's attitude gives it.
3. Tracking: the current keyframe's triangulated points matched in the frame give 2-D/3-D pairs;
   RANSAC PnP (2 px) followed by Levenberg-Marquardt refinement gives the camera pose.
4. Keyframes: when too few keyframe points are still tracked, the frame becomes the new keyframe.
   Its points are carried over from the old keyframe where matched, and triangulated from the two
   keyframe poses otherwise (parallax and reprojection checks), so the scale propagates through
   points seen by several keyframes.
5. Loss: after ``max_lost_frames`` frames without a pose the map is dropped, ``reset_counter``
   increments, and initialisation starts again in a new odometry frame.

The odometry frame is the camera (RDF) frame of the first keyframe, in metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from harness.geometry import se3, se3_inverse
from nav_under_test.interface import CameraCalibration, Estimate, Frame, Sensors, TrackingState
from nav_under_test.orb_features import Features, OrbExtractor, OrbSettings, match_descriptors


class ReferenceVoParams(BaseModel):
    """Scenario parameters of the reference VO (navigator: {kind: reference_vo, params: {...}})."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    n_features: int = Field(2000, ge=100)
    scale_factor: float = Field(1.15, gt=1.0)
    n_levels: int = Field(8, ge=1)
    ini_th_fast: int = Field(15, ge=1)
    min_th_fast: int = Field(7, ge=1)
    max_hamming_bits: int = Field(50, ge=1, le=256)
    ratio: float = Field(1.5, ge=1.0)
    ransac_reproj_px: float = Field(2.0, gt=0)
    init_min_parallax_px: float = Field(60.0, gt=0, description="median flow before trying to initialise")
    min_pnp_inliers: int = Field(40, ge=6)
    keyframe_tracked_fraction: float = Field(0.6, gt=0, lt=1, description=
        "new keyframe when PnP inliers fall below this fraction of the first frame's after the keyframe")
    min_tracked: int = Field(120, ge=6, description="new keyframe when fewer PnP inliers than this")
    min_keyframe_baseline: float = Field(0.025, ge=0, description=
        "a new keyframe needs this baseline from the last one, as a fraction of the scene depth, "
        "so that its new points can be triangulated (1.5 deg of parallax at 0.026)")
    max_keyframe_gap_frames: int = Field(45, ge=1)
    max_lost_frames: int = Field(10, ge=1)
    min_parallax_deg: float = Field(1.5, ge=0)


@dataclass
class _Keyframe:
    """A keyframe. odom_from_cam: (4, 4); xy_px: (N, 2) undistorted pixels; descriptors: (N, 32);
    xyz_odom: (N, 3) triangulated point of each feature in the odometry frame, metres (NaN: none)."""

    index: int
    odom_from_cam: np.ndarray
    xy_px: np.ndarray
    descriptors: np.ndarray
    xyz_odom: np.ndarray
    cov_odom_m2: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    n_tracked_ref: int = 0  # PnP inliers of the first frame tracked against this keyframe
    #: For features without a point: (N,) index into ``first_poses`` of the keyframe that saw the
    #: feature first (-1: this one), and (N, 2) its pixel there. Triangulating from the first sighting
    #: rather than from the previous keyframe keeps the baseline growing until the parallax suffices.
    first_pose_index: np.ndarray | None = None
    first_xy_px: np.ndarray | None = None
    first_poses: list = field(default_factory=list)  # odom_from_cam (4, 4) of earlier keyframes

    @property
    def n_points(self) -> int:
        return int(np.isfinite(self.xyz_odom[:, 0]).sum())

    @property
    def median_depth_m(self) -> float:
        """Median depth of the keyframe's points along its optical axis, metres."""
        xyz = self.xyz_odom[np.isfinite(self.xyz_odom[:, 0])]
        cam_from_odom = se3_inverse(self.odom_from_cam)
        depth = xyz @ cam_from_odom[2, :3] + cam_from_odom[2, 3]
        return float(np.median(depth)) if len(depth) else 1.0


class ReferenceVO:
    """Monocular VO with barometric scale. Implements nav_under_test.interface.Navigator."""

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
        self._reset_counter = 0
        self._restart()

    def process(self, frame: Frame, sensors: Sensors) -> Estimate:
        if self._calib is None:
            raise RuntimeError("ReferenceVO.process called before reset()")
        gray = frame.image if frame.image.ndim == 2 else cv2.cvtColor(frame.image, cv2.COLOR_RGB2GRAY)
        feats = self._extractor.detect_and_compute(np.ascontiguousarray(gray))
        xy = self._undistort(feats.xy_px)
        if self._keyframe is None:
            return self._initialise(frame, sensors, feats, xy)
        return self._track(frame, feats, xy)

    def close(self) -> None:
        self._keyframe = None

    # ---- internals -----------------------------------------------------------------------
    def _restart(self) -> None:
        self._keyframe: _Keyframe | None = None
        self._init_ref: tuple | None = None  # (frame index, features, undistorted xy, sensors)
        self._last_pose: np.ndarray | None = None
        self._velocity: np.ndarray = np.eye(4)  # prev_from_current of the last step
        self._lost_frames = 0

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

    def _estimate(self, frame: Frame, state: TrackingState, pose=None, cov=None, n=0, kp=None, **info) -> Estimate:
        return Estimate(t_s=frame.t_s, state=state, odom_from_cam=pose, position_cov_m2=cov,
                        rotation_cov_rad2=None if pose is None else np.eye(3) * np.radians(0.5) ** 2,
                        reset_counter=self._reset_counter, num_tracked=n, keypoints_px=kp, info=info)

    def _initialise(self, frame: Frame, sensors: Sensors, feats: Features, xy: np.ndarray) -> Estimate:
        p = self.params
        if self._init_ref is None or len(self._init_ref[1]) < 100:
            self._init_ref = (frame.index, feats, xy, sensors)
            return self._estimate(frame, TrackingState.NOT_INITIALIZED)
        _, ref_feats, ref_xy, ref_sensors = self._init_ref
        m = match_descriptors(feats.descriptors, ref_feats.descriptors, p.max_hamming_bits, p.ratio)
        if len(m) < 100:
            self._init_ref = (frame.index, feats, xy, sensors)  # lost the reference: start over here
            return self._estimate(frame, TrackingState.NOT_INITIALIZED)
        flow = np.median(np.linalg.norm(xy[m[:, 0]] - ref_xy[m[:, 1]], axis=1))
        if flow < p.init_min_parallax_px:
            return self._estimate(frame, TrackingState.NOT_INITIALIZED, matches=len(m))
        result = self._two_view_init(ref_xy[m[:, 1]], xy[m[:, 0]], ref_sensors)
        if result is None:  # not enough parallax yet: keep the reference, wait for a wider baseline
            return self._estimate(frame, TrackingState.NOT_INITIALIZED, matches=len(m))
        ref_from_cur, xyz_ref, inlier = result
        # Keyframe 0 is the reference frame (the odometry origin); this frame becomes keyframe 1.
        n_ref = len(ref_feats)
        xyz0 = np.full((n_ref, 3), np.nan)
        xyz0[m[inlier, 1]] = xyz_ref
        kf0 = _Keyframe(self._init_ref[0], np.eye(4), ref_xy, ref_feats.descriptors, xyz0)
        xyz1 = np.full((len(feats), 3), np.nan)
        xyz1[m[inlier, 0]] = xyz_ref
        self._keyframe = _Keyframe(frame.index, ref_from_cur, xy, feats.descriptors, xyz1)
        del kf0  # keyframe 0 only defines the frame; tracking continues against keyframe 1
        self._last_pose = ref_from_cur
        self._velocity = np.eye(4)
        self._init_ref = None
        cov = self._keyframe.cov_odom_m2 + np.eye(3) * 0.05**2
        return self._estimate(frame, TrackingState.OK, ref_from_cur, cov, int(inlier.sum()),
                              feats.xy_px[m[inlier, 0]], initialised=True)

    def _two_view_init(self, x_ref: np.ndarray, x_cur: np.ndarray, ref_sensors: Sensors):
        """Homography init. x_ref, x_cur: (M, 2) matched undistorted pixels. Returns
        (ref_from_cur (4, 4) metric, xyz in the ref camera frame (K, 3) m, inlier mask (M,)) or None."""
        p = self.params
        K = self._K
        H, mask = cv2.findHomography(x_ref, x_cur, cv2.RANSAC, 3.0)
        if H is None or mask.sum() < 60:
            return None
        inl = mask.ravel().astype(bool)
        n_sol, rotations, translations, normals = cv2.decomposeHomographyMat(H, K)
        best = None
        for R, t, n in zip(rotations, translations, normals):
            # (R, t) maps ref-camera points to current-camera points: X_cur = R X_ref + t, with |t| = baseline / d.
            cur_from_ref = se3(R, t.ravel())
            xyz, good = self._triangulate(np.eye(4), cur_from_ref, x_ref[inl], x_cur[inl])
            score = int(good.sum())
            if best is None or score > best[0]:
                best = (score, cur_from_ref, xyz, good)
        score, cur_from_ref, xyz, good = best
        if score < 50:
            return None
        # Metric scale: the ground straight below the reference camera is baro_alt_m below it.
        cam_from_ned = (ref_sensors.attitude_ned_from_body @ self._calib.body_from_cam[:3, :3]).T
        down_cam = cam_from_ned @ np.array([0.0, 0.0, 1.0])
        height_vo = self._ground_height(xyz[good], x_ref[inl][good], down_cam)
        if height_vo is None or ref_sensors.baro_alt_m <= 1.0:
            return None
        scale = ref_sensors.baro_alt_m / height_vo
        ref_from_cur = se3_inverse(cur_from_ref)
        ref_from_cur[:3, 3] *= scale
        inlier = np.zeros(len(x_ref), bool)
        idx = np.flatnonzero(inl)[good]
        inlier[idx] = True
        return ref_from_cur, xyz[good] * scale, inlier

    def _ground_height(self, xyz_cam: np.ndarray, xy_px: np.ndarray, down_cam: np.ndarray) -> float | None:
        """Height of the camera above the ground at its nadir, in the units of ``xyz_cam`` (K, 3) points
        of the camera frame seen at (K, 2) pixels; down_cam: (3,) gravity in the camera frame.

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
        for c in np.unique(cell):
            in_cell = cell == c
            if in_cell.sum() >= 8:
                ground |= in_cell & (depth >= np.percentile(depth[in_cell], 80))
        if ground.sum() < 10:
            return None
        # Horizontal axes of the camera frame (perpendicular to gravity) for the plane's slope.
        e1 = np.cross(down_cam, [0.0, 0.0, 1.0] if abs(down_cam[2]) < 0.9 else [1.0, 0.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(down_cam, e1)
        p = xyz_cam[ground]
        A = np.column_stack([np.ones(len(p)), p @ e1, p @ e2])
        coef, *_ = np.linalg.lstsq(A, depth[ground], rcond=None)
        height = float(coef[0])  # the plane's depth straight below the camera
        return height if np.isfinite(height) and height > 0 else None

    def _triangulate(self, a_from_odom: np.ndarray, b_from_odom: np.ndarray, xa: np.ndarray, xb: np.ndarray):
        """Triangulate (M, 2) pixel pairs seen by cameras a and b (poses given as cam_from_odom).
        Returns (M, 3) points in the odometry frame and a (M,) mask of points that pass the checks:
        in front of both cameras, reprojection < ransac_reproj_px, parallax > min_parallax_deg."""
        K = self._K
        Pa = K @ a_from_odom[:3]
        Pb = K @ b_from_odom[:3]
        X = cv2.triangulatePoints(Pa, Pb, xa.T.astype(np.float64), xb.T.astype(np.float64))
        with np.errstate(divide="ignore", invalid="ignore"):
            xyz = (X[:3] / X[3]).T
        good = np.isfinite(xyz).all(axis=1)
        xyz_a = xyz @ a_from_odom[:3, :3].T + a_from_odom[:3, 3]
        xyz_b = xyz @ b_from_odom[:3, :3].T + b_from_odom[:3, 3]
        good &= (xyz_a[:, 2] > 0) & (xyz_b[:, 2] > 0)
        tol = self.params.ransac_reproj_px
        with np.errstate(divide="ignore", invalid="ignore"):
            for xyz_c, x in ((xyz_a, xa), (xyz_b, xb)):
                proj = xyz_c[:, :2] / xyz_c[:, 2:3] * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
                good &= np.linalg.norm(proj - x, axis=1) < tol
            ca = -a_from_odom[:3, :3].T @ a_from_odom[:3, 3]
            cb = -b_from_odom[:3, :3].T @ b_from_odom[:3, 3]
            ra = xyz - ca
            rb = xyz - cb
            cosang = np.sum(ra * rb, axis=1) / (np.linalg.norm(ra, axis=1) * np.linalg.norm(rb, axis=1))
        good &= cosang < np.cos(np.radians(self.params.min_parallax_deg))
        return xyz, good

    def _track(self, frame: Frame, feats: Features, xy: np.ndarray) -> Estimate:
        p = self.params
        kf = self._keyframe
        m = match_descriptors(feats.descriptors, kf.descriptors, p.max_hamming_bits, p.ratio)
        has3d = np.isfinite(kf.xyz_odom[m[:, 1], 0]) if len(m) else np.zeros(0, bool)
        m3 = m[has3d]
        pose = None
        if len(m3) >= p.min_pnp_inliers:
            pose, inliers, cov = self._solve_pnp(kf.xyz_odom[m3[:, 1]], xy[m3[:, 0]])
        if pose is None or len(inliers) < p.min_pnp_inliers:
            return self._lost(frame)
        self._lost_frames = 0
        self._velocity = se3_inverse(self._last_pose) @ pose
        self._last_pose = pose
        n_in = len(inliers)
        if kf.n_tracked_ref == 0:
            kf.n_tracked_ref = n_in
        baseline = np.linalg.norm(pose[:3, 3] - kf.odom_from_cam[:3, 3]) / kf.median_depth_m
        weak = n_in < p.keyframe_tracked_fraction * kf.n_tracked_ref or n_in < p.min_tracked
        if (weak and baseline >= p.min_keyframe_baseline) or n_in < 1.5 * p.min_pnp_inliers \
                or frame.index - kf.index >= p.max_keyframe_gap_frames:
            self._new_keyframe(frame, feats, xy, m, m3[inliers], pose, cov)
        total_cov = self._keyframe.cov_odom_m2 + cov
        return self._estimate(frame, TrackingState.OK, pose, total_cov, n_in, feats.xy_px[m3[inliers, 0]],
                              keyframe=self._keyframe.index)

    def _solve_pnp(self, xyz_odom: np.ndarray, xy_px: np.ndarray):
        """RANSAC PnP + LM refinement. Returns (odom_from_cam (4, 4), inlier indices, (3, 3) position
        covariance m^2 in the odometry frame) or (None, [], None)."""
        p = self.params
        K = self._K
        guess = se3_inverse(self._last_pose @ self._velocity)  # cam_from_odom, constant velocity
        rvec0, _ = cv2.Rodrigues(guess[:3, :3])
        tvec0 = guess[:3, 3].reshape(3, 1).copy()
        ok, rvec, tvec, inliers = cv2.solvePnPRansac(
            xyz_odom, xy_px, K, None, rvec0.copy(), tvec0.copy(), useExtrinsicGuess=True,
            iterationsCount=100, reprojectionError=p.ransac_reproj_px, confidence=0.999,
            flags=cv2.SOLVEPNP_ITERATIVE)
        if not ok or inliers is None or len(inliers) < p.min_pnp_inliers:
            return None, [], None
        inliers = inliers.ravel()
        rvec, tvec = cv2.solvePnPRefineLM(xyz_odom[inliers], xy_px[inliers], K, None, rvec, tvec)
        proj, jac = cv2.projectPoints(xyz_odom[inliers], rvec, tvec, K, None)
        resid = proj.reshape(-1, 2) - xy_px[inliers]
        keep = np.linalg.norm(resid, axis=1) < p.ransac_reproj_px
        inliers = inliers[keep]
        R, _ = cv2.Rodrigues(rvec)
        cam_from_odom = se3(R, tvec.ravel())
        odom_from_cam = se3_inverse(cam_from_odom)
        # Covariance of the camera centre from the reprojection Jacobian (rvec, tvec) and residuals.
        J = jac[:, :6].reshape(-1, 2, 6)[keep].reshape(-1, 6)
        sigma2 = max(float(np.mean(resid[keep] ** 2)), 0.25**2)
        try:
            cov6 = np.linalg.inv(J.T @ J) * sigma2
        except np.linalg.LinAlgError:
            cov6 = np.eye(6)
        # c = -R^T t; d c / d t = -R^T (the rotation term is second order for small angles).
        cov_c = R.T @ cov6[3:, 3:] @ R
        return odom_from_cam, inliers, cov_c

    def _new_keyframe(self, frame: Frame, feats: Features, xy: np.ndarray, m: np.ndarray, m3_inl: np.ndarray,
                      pose: np.ndarray, cov: np.ndarray) -> None:
        kf = self._keyframe
        n = len(feats)
        xyz = np.full((n, 3), np.nan)
        xyz[m3_inl[:, 0]] = kf.xyz_odom[m3_inl[:, 1]]  # carried over: the scale anchor
        # Earlier keyframe poses still referenced by features of the old keyframe, plus the old one.
        poses = list(kf.first_poses) + [kf.odom_from_cam]
        own = len(poses) - 1
        kf_first = np.full(len(kf.xy_px), own) if kf.first_pose_index is None else \
            np.where(kf.first_pose_index < 0, own, kf.first_pose_index)
        kf_first_xy = kf.xy_px if kf.first_xy_px is None else \
            np.where((kf.first_pose_index < 0)[:, None], kf.xy_px, kf.first_xy_px)
        first_index = np.full(n, -1)
        first_xy = xy.copy()
        fresh = m[~np.isfinite(kf.xyz_odom[m[:, 1], 0]) & ~np.isfinite(xyz[m[:, 0], 0])]
        cam_from_odom = se3_inverse(pose)
        for k in np.unique(kf_first[fresh[:, 1]]) if len(fresh) else []:
            sel = fresh[kf_first[fresh[:, 1]] == k]
            pts, good = self._triangulate(se3_inverse(poses[k]), cam_from_odom, kf_first_xy[sel[:, 1]], xy[sel[:, 0]])
            xyz[sel[good, 0]] = pts[good]
            # Not enough parallax yet: remember where the feature was first seen.
            first_index[sel[~good, 0]] = k
            first_xy[sel[~good, 0]] = kf_first_xy[sel[~good, 1]]
        # Keep only the poses still referenced, and renumber.
        used = np.unique(first_index[first_index >= 0])
        renumber = {int(k): i for i, k in enumerate(used)}
        first_index = np.array([renumber.get(int(k), -1) for k in first_index])
        self._keyframe = _Keyframe(frame.index, pose, xy, feats.descriptors, xyz, kf.cov_odom_m2 + cov,
                                   first_pose_index=first_index, first_xy_px=first_xy,
                                   first_poses=[poses[int(k)] for k in used])

    def _lost(self, frame: Frame) -> Estimate:
        self._lost_frames += 1
        if self._lost_frames > self.params.max_lost_frames:
            self._reset_counter += 1
            self._restart()
            return self._estimate(frame, TrackingState.LOST)
        return self._estimate(frame, TrackingState.RECENTLY_LOST)
