"""The uncertainty of a monocular VO without loop closure, from its own estimate: the covariance of a PnP
pose from its reprojection residuals and Jacobian, and the drift that accumulates behind it.

Everything is in the odometry frame (the first reference camera's RDF axes, metres): positions are the
camera centre ``c = -Rᵀ t`` of ``cam_from_odom = (R, t)``, rotations the left perturbation of
``odom_from_cam`` (``R_true = exp([e]x) R_est``, the Estimate contract), and "yaw" the rotation about
gravity (``down_odom``, the odometry frame's down).

1. **The frame against its map** (:func:`pnp_covariance`): Gauss-Newton's covariance of the pose,
   ``(JᵀJ)⁻¹ σ²``, J the (2K, 6) Jacobian of the K inliers' pixels over (rvec, tvec) (OpenCV's
   ``projectPoints``), σ² the residuals' variance with 6 degrees of freedom removed, at least the
   quantisation of a keypoint's pixel (1/12 px²). With the gravity prior the tilt is the gravity
   estimate's, so yaw and position are the Gaussian's conditional given the tilt (the tilt dropped from
   the information matrix), and the tilt's own error then moves them along the conditional's
   regression on it, ``A = Λ_bb⁻¹ Λ_ba`` (b: yaw and position, a: the two tilt axes): over near-flat
   ground a tilt δ and a sideways shift of the height times δ give nearly the same image, so a gravity
   estimate off by δ puts the position off by about H·δ (0.4° at 120 m: 0.8 m). That term,
   ``A T Aᵀ`` with T the gravity estimate's tilt variance, belongs to the frame alone: the points a
   keyframe triangulates from a pose off in that direction come out nearly where they are (the
   ambiguity is the image's), so the map does not inherit it and it is not part of the keyframes'
   random walk (``tilt_position_m2``, apart from ``position_m2``). The tilt sent is the gravity
   estimate's, with its variance.
2. **The drift** (:class:`Drift`), the error of a front end that tracks each frame against a map built
   from earlier keyframes and never closes a loop:

   - each keyframe's pose error relative to the map it was tracked on is inherited by every later pose:
     a random walk over keyframes, ``Σ_k P_k``, the seed's ``σ√N`` with each keyframe's own σ
     (../shared/seeds/slam_navigation.txt, "Drift accumulation": independent increments; between
     keyframes the frames track the same map, so N counts keyframes, not frames);
   - each keyframe's yaw error likewise (``Σ_k σ²_yaw,k``), and it turns every displacement after that
     keyframe: ``Σ_k σ²_yaw,k (g × (c - c_k))(g × (c - c_k))ᵀ``;
   - the barometric scale of the initialisation: the whole map is scaled by ``baro height / VO height``,
     so its relative error ``σ_s`` multiplies the displacement from the odometry origin,
     ``σ_s² c cᵀ``. ``σ_s`` is the ground fit's own spread: the VO's "ground" is a plane through the
     deepest fifth of the points per image cell, which canopy and relief pull off the true ground by
     about the roughness the fit sees (a systematic error that does not average out over the points,
     so the spread, not its standard error, is the uncertainty).

Not modelled: the barometer's own noise and the difference between the take-off ground and the ground
below at initialisation (not known to the VO), scale drift beyond the keyframe random walk, rolling
shutter and calibration errors.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

#: Variance of a keypoint's position from its integer pixel grid (uniform over one pixel), px².
PIXEL_QUANTISATION_PX2 = 1.0 / 12.0
_EPS = 1e-6


@dataclass(frozen=True)
class PoseCovariance:
    """position_m2: (3, 3) of the camera centre against the map; rotation_rad2: (3, 3) of the left rotation
    perturbation; yaw_var_rad2: the rotation's variance about gravity; tilt_position_m2 (3, 3) and
    tilt_yaw_var_rad2: what the gravity estimate's tilt error adds to this frame's position and yaw
    (module docstring, 1; not inherited by later keyframes). All in the odometry frame."""

    position_m2: np.ndarray
    rotation_rad2: np.ndarray
    yaw_var_rad2: float
    tilt_position_m2: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    tilt_yaw_var_rad2: float = 0.0


def _output_jacobian(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    """(6, 6) d(e, c)/d(rvec, tvec): e the left perturbation of odom_from_cam = Rᵀ, c = -Rᵀ t (numeric)."""
    r0 = np.asarray(rvec, float).ravel()
    t0 = np.asarray(tvec, float).ravel()
    rot0 = cv2.Rodrigues(r0)[0]
    c0 = -rot0.T @ t0
    jac = np.zeros((6, 6))
    for k in range(6):
        step = np.zeros(6)
        step[k] = _EPS
        rot = cv2.Rodrigues(r0 + step[:3])[0]
        # Rᵀ(r + dr) = exp([e]x) Rᵀ(r)  ->  exp([e]x) = Rᵀ(r + dr) R(r)
        jac[:3, k] = Rotation.from_matrix(rot.T @ rot0).as_rotvec() / _EPS
        jac[3:, k] = (-rot.T @ (t0 + step[3:]) - c0) / _EPS
    return jac


def _gravity_basis(down: np.ndarray) -> np.ndarray:
    """(3, 3) orthonormal columns [e1, e2, g]: two tilt axes and gravity."""
    g = np.asarray(down, float) / np.linalg.norm(down)
    e1 = np.cross(g, [1.0, 0.0, 0.0] if abs(g[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    return np.column_stack([e1, np.cross(g, e1), g])


def pnp_covariance(jac_px: np.ndarray, residual_px: np.ndarray, rvec: np.ndarray, tvec: np.ndarray,
                   down_odom: np.ndarray | None, tilt_known: bool, pixel_scale: float = 1.0,
                   tilt_var_rad2: float = 0.0) -> PoseCovariance | None:
    """The covariance of a PnP pose (module docstring, 1).

    jac_px: (2K, 6) d(pixels)/d(rvec, tvec) of cam_from_odom at the solution; residual_px: (K, 2) the
    inliers' reprojection residuals; rvec, tvec: (3,) the solution; down_odom: (3,) gravity in the
    odometry frame (None: yaw is taken about the frame's z); tilt_known: the gravity prior set the tilt;
    pixel_scale: image width / the reference width, for the quantisation floor; tilt_var_rad2: with
    tilt_known, the variance per tilt axis of the gravity the tilt was set from, rad². None when the
    pose is not determined (fewer than 4 inliers, singular information).
    """
    residual_px = np.asarray(residual_px, float).reshape(-1, 2)
    k = len(residual_px)
    if k < 4:
        return None
    sigma2 = max(float((residual_px ** 2).sum()) / (2 * k - 6), PIXEL_QUANTISATION_PX2 * pixel_scale ** 2)
    info_rt = np.asarray(jac_px, float).T @ np.asarray(jac_px, float) / sigma2
    try:
        m_inv = np.linalg.inv(_output_jacobian(rvec, tvec))
        info = m_inv.T @ info_rt @ m_inv  # information of (e, c)
        basis = _gravity_basis(down_odom if down_odom is not None else [0.0, 0.0, 1.0])
        to_new = np.zeros((6, 6))
        to_new[:3, :3], to_new[3:, 3:] = basis, np.eye(3)
        info_new = to_new.T @ info @ to_new  # coordinates (tilt1, tilt2, yaw, c)
        marginal = np.linalg.inv(info_new)
        given_tilt = np.linalg.inv(info_new[2:, 2:]) if tilt_known else marginal[2:, 2:]
    except np.linalg.LinAlgError:
        return None
    tilt_term = np.zeros((4, 4))  # of (yaw, c)
    if tilt_known:
        gain = given_tilt @ info_new[2:, :2]  # (4, 2) d(yaw, c) / d(tilt), the conditional's regression
        tilt_term = tilt_var_rad2 * gain @ gain.T
        rot_new = np.zeros((3, 3))
        rot_new[:2, :2] = np.eye(2) * tilt_var_rad2 if tilt_var_rad2 > 0 else marginal[:2, :2]
        rot_new[2, 2] = given_tilt[0, 0]
    else:
        rot_new = marginal[:3, :3]
    rotation = basis @ rot_new @ basis.T
    position = given_tilt[1:, 1:]
    tilt_position = tilt_term[1:, 1:]
    if not (np.isfinite(position).all() and np.isfinite(rotation).all() and np.isfinite(tilt_term).all()):
        return None
    return PoseCovariance(0.5 * (position + position.T), 0.5 * (rotation + rotation.T), float(given_tilt[0, 0]),
                          0.5 * (tilt_position + tilt_position.T), float(tilt_term[0, 0]))


@dataclass
class Drift:
    """The drift accumulated since (re)initialisation (module docstring, 2), odometry frame.

    scale_var: σ_s², the relative variance of the barometric scale. down_odom: (3,) gravity.
    Accumulated over keyframes: position_m2 (3, 3) Σ P_k; yaw_var_rad2 Σ σ²_yaw,k; and for the yaw turning
    later displacements, with u_k = g × c_k: s0 = Σ σ²_k, s1 = Σ σ²_k u_k (3,), s2 = Σ σ²_k u_k u_kᵀ (3, 3).
    """

    scale_var: float
    down_odom: np.ndarray
    tilt_var_rad2: float = 0.0
    yaw_per_turn: float = 0.0
    position_m2: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    yaw_var_rad2: float = 0.0
    s0: float = 0.0
    s1: np.ndarray = field(default_factory=lambda: np.zeros(3))
    s2: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    keyframes: int = 0
    turn_yaw_sigma_rad: float = 0.0
    turn_position_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    _last: tuple | None = None

    def _g(self) -> np.ndarray:
        return np.asarray(self.down_odom, float) / np.linalg.norm(self.down_odom)

    def add_keyframe(self, centre_odom_m: np.ndarray, pose: PoseCovariance) -> None:
        """A keyframe at camera centre (3,) m with its pose covariance (against the map it tracked)."""
        u = np.cross(self._g(), np.asarray(centre_odom_m, float))
        self.position_m2 = self.position_m2 + pose.position_m2
        self.yaw_var_rad2 += pose.yaw_var_rad2
        self.s0 += pose.yaw_var_rad2
        self.s1 = self.s1 + pose.yaw_var_rad2 * u
        self.s2 = self.s2 + pose.yaw_var_rad2 * np.outer(u, u)
        self.keyframes += 1

    def track(self, centre_odom_m: np.ndarray, odom_from_cam_rotation: np.ndarray) -> None:
        """Every tracked frame: camera centre (3,) m and rotation (3, 3), odometry frame. The yaw error
        that grows with the rotation turned about gravity (``yaw_per_turn`` rad per rad: the VO's yaw in
        turns is off by a fraction of the turn, the same sign through it, so it is summed, not added in
        quadrature) turns every displacement after it."""
        c = np.asarray(centre_odom_m, float)
        r = np.asarray(odom_from_cam_rotation, float)
        if self._last is not None:
            c_prev, r_prev = self._last
            turned = abs(float(Rotation.from_matrix(r @ r_prev.T).as_rotvec() @ self._g()))
            self.turn_yaw_sigma_rad += self.yaw_per_turn * turned
            self.turn_position_m = self.turn_position_m + self.turn_yaw_sigma_rad * np.cross(self._g(), c - c_prev)
        self._last = (c.copy(), r.copy())

    def position_cov(self, centre_odom_m: np.ndarray, frame: PoseCovariance) -> np.ndarray:
        """(3, 3) m²: the covariance of the camera centre (3,) m of a frame tracked with ``frame``: its own,
        the keyframes' random walk, the scale, the keyframes' yaw turning the displacement since each,
        the odometry frame's tilt (the autopilot's gravity at initialisation, ``tilt_var_rad2`` per
        axis) turning the displacement since the origin, and the turns' yaw error (``track``)."""
        c = np.asarray(centre_odom_m, float)
        g = self._g()
        u = np.cross(g, c)
        yaw_turn = self.s0 * np.outer(u, u) - np.outer(u, self.s1) - np.outer(self.s1, u) + self.s2
        tilt_axes = _gravity_basis(g)[:, :2].T
        tilt = sum(np.outer(np.cross(e, c), np.cross(e, c)) for e in tilt_axes)
        turns = np.outer(self.turn_position_m, self.turn_position_m)
        return (frame.position_m2 + frame.tilt_position_m2 + self.position_m2 + self.scale_var * np.outer(c, c)
                + yaw_turn + self.tilt_var_rad2 * tilt + turns)

    def rotation_cov(self, frame: PoseCovariance) -> np.ndarray:
        """(3, 3) rad²: the frame's rotation covariance plus the accumulated yaw variance about gravity
        (keyframes and turns) and the frame's yaw from the gravity estimate's tilt."""
        g = self._g()
        yaw_var = self.yaw_var_rad2 + self.turn_yaw_sigma_rad ** 2 + frame.tilt_yaw_var_rad2
        return frame.rotation_rad2 + yaw_var * np.outer(g, g)
