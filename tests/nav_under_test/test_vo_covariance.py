"""The reference VO's covariance (nav_under_test/vo_covariance.py): the PnP covariance against a Monte Carlo
of OpenCV's own solver, the drift against a simulated random walk, and the VO on real rendered frames."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from nav_under_test.vo_covariance import Drift, PoseCovariance, pnp_covariance

K = np.array([[1000.0, 0.0, 1014.0], [0.0, 1000.0, 760.0], [0.0, 0.0, 1.0]])
DOWN = np.array([0.0, 0.0, 1.0])  # a nadir camera's odometry frame: z (forward) is down


def _scene(rng, n=200):
    """A nadir camera 80 m east and 50 m south of the odometry origin, turned 50 deg, over (n, 3) ground points
    110..130 m below it: the points, the pose (rvec, tvec) of cam_from_odom, its exact pixels and Jacobian."""
    centre = np.array([80.0, -50.0, 5.0])
    rvec = np.array([0.02, -0.01, 0.9])
    rot = cv2.Rodrigues(rvec)[0]
    tvec = -rot @ centre
    xyz_cam = np.column_stack([rng.uniform(-60, 60, (n, 2)), rng.uniform(110, 130, n)])
    xyz = (xyz_cam - tvec) @ rot  # odometry frame
    proj, jac = cv2.projectPoints(xyz, rvec, tvec, K, None)
    return xyz, rvec, tvec, proj.reshape(-1, 2), jac[:, :6]


def test_pnp_covariance_matches_a_monte_carlo_of_the_solver():
    rng = np.random.default_rng(0)
    xyz, rvec, tvec, uv, jac = _scene(rng)
    sigma_px = 0.7
    cov = pnp_covariance(jac, rng.normal(0.0, sigma_px, uv.shape), rvec, tvec, DOWN, tilt_known=False)
    rot_true = cv2.Rodrigues(rvec)[0]
    centres, rotations = [], []
    for _ in range(400):
        _, rv, tv = cv2.solvePnP(xyz, uv + rng.normal(0.0, sigma_px, uv.shape), K, None, rvec.reshape(3, 1).copy(),
                                 tvec.reshape(3, 1).copy(), useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE)
        rot = cv2.Rodrigues(rv)[0]
        centres.append(-rot.T @ tv.ravel())
        # left perturbation of odom_from_cam: R_true^T = exp([e]x) R_est^T
        rotations.append(Rotation.from_matrix(rot_true.T @ rot).as_rotvec())
    mc_pos = np.cov(np.array(centres).T)
    mc_rot = np.cov(np.array(rotations).T)
    assert np.diag(cov.position_m2) / np.diag(mc_pos) == pytest.approx([1.0] * 3, rel=0.3)
    assert np.diag(cov.rotation_rad2) / np.diag(mc_rot) == pytest.approx([1.0] * 3, rel=0.3)
    assert cov.yaw_var_rad2 == pytest.approx(cov.rotation_rad2[2, 2])


def test_a_known_tilt_narrows_yaw_and_position_and_keeps_the_tilt_variance():
    rng = np.random.default_rng(1)
    xyz, rvec, tvec, uv, jac = _scene(rng)
    resid = rng.normal(0.0, 0.5, uv.shape)
    free = pnp_covariance(jac, resid, rvec, tvec, DOWN, tilt_known=False)
    given = pnp_covariance(jac, resid, rvec, tvec, DOWN, tilt_known=True)
    assert np.linalg.eigvalsh(free.position_m2 - given.position_m2).min() > -1e-12  # never wider
    assert given.position_m2[0, 0] < 0.2 * free.position_m2[0, 0]  # nadir: a tilt and a shift look alike
    assert given.yaw_var_rad2 <= free.yaw_var_rad2
    assert given.rotation_rad2[:2, :2] == pytest.approx(free.rotation_rad2[:2, :2])


def test_a_tilt_error_of_the_gravity_moves_the_position_as_the_covariance_says():
    """The gravity prior fixes the tilt at the gravity estimate's; an error of that estimate moves the
    position re-fitted to the map by about the height times the error (a nadir view of near-flat
    ground: a tilt and a sideways shift look alike). Monte Carlo: tilt errors of 0.3 deg sigma, the
    translation re-fitted with the rotation held (as the VO's levelling does), exact pixels; the
    spread of the centres against ``tilt_position_m2``."""
    from scipy.optimize import least_squares

    rng = np.random.default_rng(5)
    xyz, rvec, tvec, uv, jac = _scene(rng)
    sigma_rad = np.radians(0.3)
    given = pnp_covariance(jac, np.zeros_like(uv), rvec, tvec, DOWN, tilt_known=True, tilt_var_rad2=sigma_rad ** 2)
    untold = pnp_covariance(jac, np.zeros_like(uv), rvec, tvec, DOWN, tilt_known=True)
    assert np.all(untold.tilt_position_m2 == 0.0)
    rot = cv2.Rodrigues(rvec)[0]
    centres = []
    for _ in range(300):
        tilt = np.array([*rng.normal(0.0, sigma_rad, 2), 0.0])  # about the odometry frame's horizontal axes
        rot_wrong = rot @ Rotation.from_rotvec(tilt).as_matrix().T  # odom_from_cam = exp([tilt]x) R^T
        rv = cv2.Rodrigues(rot_wrong)[0]
        fit = least_squares(lambda t: (cv2.projectPoints(xyz, rv, t, K, None)[0].reshape(-1, 2) - uv).ravel(), tvec)
        centres.append(-rot_wrong.T @ fit.x)
    spread = np.cov(np.array(centres).T)
    horizontal = np.diag(given.tilt_position_m2)[:2]
    assert horizontal / np.diag(spread)[:2] == pytest.approx([1.0, 1.0], rel=0.3)
    assert np.sqrt(horizontal) == pytest.approx([120.0 * sigma_rad] * 2, rel=0.25)  # ~ the height times the tilt
    assert given.rotation_rad2[:2, :2] == pytest.approx(np.eye(2) * sigma_rad ** 2)  # the tilt sent is the gravity's
    # the frame's own term: a keyframe does not hand it on
    drift = Drift(0.0, DOWN)
    drift.add_keyframe(np.zeros(3), given)
    assert np.allclose(drift.position_m2, given.position_m2)


def test_the_residuals_set_the_scale_with_the_quantisation_as_floor():
    rng = np.random.default_rng(2)
    xyz, rvec, tvec, uv, jac = _scene(rng)
    noisy = pnp_covariance(jac, rng.normal(0.0, 2.0, uv.shape), rvec, tvec, DOWN, False)
    exact = pnp_covariance(jac, np.zeros_like(uv), rvec, tvec, DOWN, False)
    ratio = np.trace(noisy.position_m2) / np.trace(exact.position_m2)
    assert ratio == pytest.approx(4.0 * 12.0, rel=0.15)  # 2 px against 1/sqrt(12) px
    assert pnp_covariance(jac[:6], np.zeros((3, 2)), rvec, tvec, DOWN, False) is None  # 3 points: undetermined


def test_drift_is_the_random_walk_of_keyframes_their_yaw_and_the_scale():
    """Simulate the errors the model assumes (independent keyframe position and yaw errors, one scale error)
    and compare their covariance at the end of a turning track with Drift's."""
    rng = np.random.default_rng(3)
    track = np.column_stack([np.linspace(0, 300, 25), 40 * np.sin(np.linspace(0, 2, 25)), np.zeros(25)])
    kf_cov = PoseCovariance(np.diag([0.02, 0.03, 0.05]) ** 2, np.eye(3) * 1e-6, 3e-5)
    drift = Drift(scale_var=0.02 ** 2, down_odom=DOWN)
    for c in track[:-1]:
        drift.add_keyframe(c, kf_cov)
    end = track[-1]
    predicted = drift.position_cov(end, PoseCovariance(np.zeros((3, 3)), np.zeros((3, 3)), 0.0))
    n = 20000
    err = rng.normal(0.0, 0.02, n)[:, None] * end  # scale
    for c in track[:-1]:
        err += rng.multivariate_normal(np.zeros(3), kf_cov.position_m2, n)
        yaw = rng.normal(0.0, np.sqrt(kf_cov.yaw_var_rad2), n)
        err += yaw[:, None] * np.cross(DOWN, end - c)[None, :]
    simulated = np.cov(err.T)
    assert np.abs(predicted - simulated).max() < 0.05 * simulated.max()
    assert drift.rotation_cov(kf_cov)[2, 2] == pytest.approx(1e-6 + 24 * 3e-5)
    assert drift.keyframes == 24


def test_the_odometry_frames_tilt_and_the_turns_yaw_turn_the_displacement_as_simulated():
    """The autopilot's tilt error at initialisation (the odometry frame's gravity) rotates every
    displacement from the origin; a yaw error that grows with the rotation turned (summed, one sign through
    a turn) rotates every displacement after it. Simulated with those errors, the end of a 90 deg turn's
    covariance is Drift's; the yaw variance grows with the turn alone."""
    rng = np.random.default_rng(5)
    n_steps, tilt_sd, k = 200, np.radians(0.7), 0.02
    heading = np.concatenate([np.zeros(50), np.linspace(0.0, np.pi / 2, 100), np.full(50, np.pi / 2)])
    step = 2.0 * np.column_stack([np.cos(heading), np.sin(heading), np.zeros(n_steps)])
    centres = np.vstack([np.zeros(3), np.cumsum(step, axis=0)])
    drift = Drift(scale_var=0.0, down_odom=DOWN, tilt_var_rad2=tilt_sd ** 2, yaw_per_turn=k)
    yaws = np.concatenate([[0.0], heading])
    for c, yaw in zip(centres, yaws):
        drift.track(c, Rotation.from_rotvec(yaw * DOWN).as_matrix())
    zero = PoseCovariance(np.zeros((3, 3)), np.zeros((3, 3)), 0.0)
    predicted = drift.position_cov(centres[-1], zero)
    m = 20000
    tilt = rng.normal(0.0, tilt_sd, (m, 2))
    err = tilt[:, :1] * np.cross([1.0, 0.0, 0.0], centres[-1]) + tilt[:, 1:] * np.cross([0.0, 1.0, 0.0], centres[-1])
    unit = rng.normal(0.0, 1.0, m)  # the turn's yaw error: one draw, k * (rotation turned so far)
    turned = np.cumsum(np.abs(np.diff(yaws)))
    for d, t in zip(np.diff(centres, axis=0), turned):
        err += (unit * k * t)[:, None] * np.cross(DOWN, d)[None, :]
    simulated = np.cov(err.T)
    assert np.abs(predicted - simulated).max() < 0.05 * simulated.max()
    assert simulated[2, 2] > 1.0 and simulated[0, 0] > 1.0  # both terms matter here
    assert np.sqrt(drift.rotation_cov(zero)[2, 2]) == pytest.approx(k * np.pi / 2, rel=1e-6)


@pytest.fixture(scope="module")
def vo_run():
    """The reference VO over the demo's first 45 frames (rendered through the frame cache)."""
    from harness.run.conformance import load_sequence
    from nav_under_test.reference_vo import ReferenceVO

    calibration, sims = load_sequence()
    vo = ReferenceVO()
    vo.reset(calibration)
    estimates = [vo.process(s.frame, s.sensors) for s in sims]
    vo.close()
    return sims, estimates


def test_the_reference_vo_reports_a_covariance_that_grows_along_the_track(vo_run):
    sims, estimates = vo_run
    posed = [e for e in estimates if e.odom_from_cam is not None]
    assert len(posed) > 30 and all(e.position_cov_m2 is not None and e.rotation_cov_rad2 is not None for e in posed)
    along = [np.sqrt(np.linalg.eigvalsh(e.position_cov_m2).max()) for e in posed]
    dist = [np.linalg.norm(e.odom_from_cam[:3, 3] - posed[0].odom_from_cam[:3, 3]) for e in posed]
    assert along[-1] > 2.0 * along[0] and dist[-1] > 20.0
    # the scale term: its σ grows with the displacement, a few per cent of it (not a constant 5 cm)
    assert 0.002 < along[-1] / dist[-1] < 0.1
    yaw_sd = [np.sqrt(e.rotation_cov_rad2[2, 2]) for e in posed]  # odometry z = down for the nadir camera
    assert len(set(np.round(yaw_sd, 9))) > 10 and max(yaw_sd) < np.radians(0.5)  # from the PnP, per frame
