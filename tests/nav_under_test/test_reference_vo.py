"""The reference monocular VO (nav_under_test/reference_vo.py) on a synthetic planar scene with known
motion: initialisation with barometric scale, PnP tracking, keyframes and triangulation, the restart
after a loss, and the reset-before-process rule.

The scene is built here, without the harness's renderer: a nadir pinhole camera over a flat textured
ground sees a homography of the ground texture, so each frame is a cv2.warpPerspective of one large,
seeded texture. Frames: world NED (ground plane at down = 0), body FRD level and heading north
(ned_from_body = I), camera RDF mounted nadir (BODY_FROM_CAM_NADIR: image up = north, right = east).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from itertools import pairwise

import cv2
import numpy as np
import pytest

from nav_under_test.contract.conventions import BODY_FROM_CAM_NADIR
from nav_under_test.contract.geometry import rotation_angle_rad, se3, se3_inverse
from nav_under_test.contract.navigator import CameraCalibration, Estimate, Frame, Sensors, TrackingState
from nav_under_test.reference_vo import ReferenceVO

W_PX, H_PX, F_PX = 640, 480, 600.0
FPS = 10.0
HEIGHT_M = 100.0
#: (3,) NED displacement per frame, m: 2.5 m a frame (25 m/s), north-east, heading north (crabbing)
STEP_NED_M = np.array([2.0, 1.5, 0.0])
N_FRAMES = 40
CALIBRATION = CameraCalibration(W_PX, H_PX, F_PX, F_PX, (W_PX - 1) / 2, (H_PX - 1) / 2, FPS, BODY_FROM_CAM_NADIR)
NED_FROM_BODY = np.eye(3)  # level, heading north


@dataclass(frozen=True)
class Ground:
    """A flat textured ground at NED down = 0. texture: (rows, cols) uint8, row 0 the northern edge,
    column 0 the western edge; north_max_m, east_min_m: NED position of texture pixel (0, 0); gsd_m:
    metres per texture pixel."""

    texture: np.ndarray
    north_max_m: float
    east_min_m: float
    gsd_m: float

    def render(self, ned_from_cam: np.ndarray, K: np.ndarray, size_px: tuple[int, int]) -> np.ndarray:
        """(H, W) uint8 image of a pinhole camera at pose ned_from_cam (4, 4), camera matrix K (3, 3),
        size (W, H). The ground is the plane down = 0, so texture_from_image is a homography."""
        R, c = ned_from_cam[:3, :3], ned_from_cam[:3, 3]
        ned_from_pixel = R @ np.linalg.inv(K)  # ray direction in NED of pixel (u, v, 1)
        # Ray c + s d meets down = 0 at s = -c_d / d_d: (north, east) = (c_n d_d - c_d d_n, c_e d_d - c_d d_e) / d_d.
        ground_from_pixel = np.array([c[0] * ned_from_pixel[2] - c[2] * ned_from_pixel[0],
                                      c[1] * ned_from_pixel[2] - c[2] * ned_from_pixel[1],
                                      ned_from_pixel[2]])
        texture_from_ground = np.array([[0.0, 1.0 / self.gsd_m, -self.east_min_m / self.gsd_m],
                                        [-1.0 / self.gsd_m, 0.0, self.north_max_m / self.gsd_m],
                                        [0.0, 0.0, 1.0]])
        return cv2.warpPerspective(self.texture, texture_from_ground @ ground_from_pixel, size_px,
                                   flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderValue=0)


def _ground_texture(rows: int, cols: int, seed: int) -> np.ndarray:
    """(rows, cols) uint8: multi-scale Gaussian noise plus random discs, rich in corners at every
    pyramid level."""
    rng = np.random.default_rng(seed)
    out = np.zeros((rows, cols), np.float32)
    for sigma_px in (1.2, 3.0, 8.0, 20.0, 50.0):
        layer = cv2.GaussianBlur(rng.standard_normal((rows, cols)).astype(np.float32), (0, 0), sigma_px)
        out += layer / layer.std()
    for _ in range(rows * cols // 700):
        centre = (int(rng.integers(0, cols)), int(rng.integers(0, rows)))
        cv2.circle(out, centre, int(rng.integers(3, 25)), float(rng.uniform(-3.0, 3.0)), -1)
    out = cv2.GaussianBlur(out, (0, 0), 0.8)
    out = (out - out.mean()) / out.std()
    return np.clip(128.0 + 40.0 * out, 1, 255).astype(np.uint8)  # 0 is left for "off the texture"


def _ned_from_cam(i: int, height_m: float = HEIGHT_M) -> np.ndarray:
    """(4, 4) true camera pose at frame i: straight and level flight at height_m above the ground."""
    ned_from_body = se3(NED_FROM_BODY, STEP_NED_M * i + [0.0, 0.0, -height_m])
    return ned_from_body @ BODY_FROM_CAM_NADIR


def _true_ref_from_cam(ref: int, i: int) -> np.ndarray:
    """(4, 4) true pose of frame i's camera in frame ref's camera frame (the VO's odometry frame)."""
    return se3_inverse(_ned_from_cam(ref)) @ _ned_from_cam(i)


@pytest.fixture(scope="module")
def images() -> list[np.ndarray]:
    """N_FRAMES (H, W) uint8 images of the flight."""
    gsd_m, margin_m = 0.08, 60.0  # finer than the camera's 0.17 m: sharp corners at every octave
    end = STEP_NED_M * (N_FRAMES - 1)
    north_max, north_min = end[0] + margin_m, -margin_m
    east_min, east_max = -margin_m, end[1] + margin_m
    texture = _ground_texture(int((north_max - north_min) / gsd_m), int((east_max - east_min) / gsd_m), seed=7)
    ground = Ground(texture, north_max, east_min, gsd_m)
    frames = [ground.render(_ned_from_cam(i), CALIBRATION.K, (W_PX, H_PX)) for i in range(N_FRAMES)]
    assert all((f > 0).all() for f in frames)  # the texture covers every view
    return frames


def _frame(i: int, image: np.ndarray) -> Frame:
    return Frame(index=i, t_s=i / FPS, image=image, key=f"{i:06d}.png")


def _run(frames: list[tuple[int, np.ndarray]], baro_alt_m: float = HEIGHT_M) -> list[Estimate]:
    """Feed (frame index, (H, W) image) pairs to a fresh ReferenceVO at a constant barometric
    altitude (m) and the level attitude; returns its estimates."""
    vo = ReferenceVO()
    vo.reset(CALIBRATION)
    sensors = Sensors(baro_alt_m=baro_alt_m, attitude_ned_from_body=NED_FROM_BODY)
    try:
        return [vo.process(_frame(i, image), sensors) for i, image in frames]
    finally:
        vo.close()


@pytest.fixture(scope="module")
def flight(images) -> list[Estimate]:
    """The VO's estimates over the whole flight."""
    return _run(list(enumerate(images)))


def _first_ok(estimates: list[Estimate], start: int = 0) -> int:
    """Index of the first OK estimate from ``start`` on (fails the test when there is none)."""
    ok = [k for k in range(start, len(estimates)) if estimates[k].state is TrackingState.OK]
    assert ok, f"never OK from frame {start}: {Counter(e.state.name for e in estimates[start:])}"
    return ok[0]


def _assert_metric_translation(estimated: np.ndarray, true: np.ndarray, rel_tol: float) -> None:
    """(3,) translations agree in direction (within 1 deg) and length (within rel_tol)."""
    cos = estimated @ true / (np.linalg.norm(estimated) * np.linalg.norm(true))
    assert np.degrees(np.arccos(min(cos, 1.0))) < 1.0, (estimated, true)
    assert np.linalg.norm(estimated) == pytest.approx(np.linalg.norm(true), rel=rel_tol), (estimated, true)


def test_process_before_reset_raises():
    with pytest.raises(RuntimeError, match="before reset"):
        ReferenceVO().process(_frame(0, np.full((H_PX, W_PX), 128, np.uint8)), Sensors(HEIGHT_M, NED_FROM_BODY))


def test_initialises_after_enough_parallax_with_metric_baseline(flight):
    # Frame 0 is the reference; frame 1 moved 15 px (below the 19 px parallax threshold at 640 px).
    for e in flight[:2]:
        assert e.state is TrackingState.NOT_INITIALIZED and e.odom_from_cam is None
    k = _first_ok(flight)
    assert k == 2
    init = flight[k]
    assert init.info.get("initialised") is True
    assert init.num_tracked > 500 and init.reset_counter == 0
    true = _true_ref_from_cam(0, k)
    # Barometric scale: the 5 m baseline in metres, within a few percent.
    _assert_metric_translation(init.odom_from_cam[:3, 3], true[:3, 3], rel_tol=0.03)
    assert np.degrees(rotation_angle_rad(init.odom_from_cam[:3, :3].T @ true[:3, :3])) < 0.5


def test_tracking_follows_the_true_trajectory(flight):
    k = _first_ok(flight)
    assert all(e.state is TrackingState.OK for e in flight[k:])
    for i in range(k + 1, N_FRAMES):
        e = flight[i]
        true = _true_ref_from_cam(0, i)
        travelled_m = np.linalg.norm(true[:3, 3])
        error_m = np.linalg.norm(e.odom_from_cam[:3, 3] - true[:3, 3])
        assert error_m < 0.03 * travelled_m + 0.1, (i, e.odom_from_cam[:3, 3], true[:3, 3])
        assert np.degrees(rotation_angle_rad(e.odom_from_cam[:3, :3].T @ true[:3, :3])) < 0.5, i
        assert e.t_s == pytest.approx(i / FPS) and e.num_tracked >= 40
        cov = e.position_cov_m2
        assert cov.shape == (3, 3) and np.allclose(cov, cov.T) and np.all(np.linalg.eigvalsh(cov) > 0)
    # The end of the flight, 100 m on: direction and length.
    last = flight[-1].odom_from_cam[:3, 3]
    _assert_metric_translation(last, _true_ref_from_cam(0, N_FRAMES - 1)[:3, 3], rel_tol=0.03)


def test_keyframes_triangulate_new_map_points(flight):
    k = _first_ok(flight)
    tracked = flight[k + 1:]
    keyframes = [e.info["keyframe"] for e in tracked]
    map_points = [e.info["map_points"] for e in tracked]
    assert keyframes[0] == k  # the initialisation frame is the first keyframe
    assert map_points[0] == flight[k].num_tracked  # the initial map: the two-view points
    assert len(set(keyframes)) >= 3  # the view moved on by most of a footprint: new keyframes
    assert all(b >= a for a, b in pairwise(keyframes))
    assert map_points[-1] > 1.5 * map_points[0]  # the new keyframes triangulated new points
    # Each new keyframe brings new points.
    grew = [b > a for (a, b), (ka, kb) in zip(pairwise(map_points), pairwise(keyframes)) if kb != ka]
    assert grew and all(grew)


def test_the_recording_learns_inliers_outliers_and_new_points(flight):
    # Estimate.info["features"]: the pose's inliers are exactly the keypoints it reports, outliers are other
    # matched features; new points appear at keyframes (where map_points grows) and only there.
    k = _first_ok(flight)
    assert flight[k].info["features"]["new_px"].shape == flight[k].keypoints_px.shape  # the initial map
    saw_new = saw_outliers = 0
    for prev, e in pairwise(flight[k + 1:]):  # tracked frames (the initialisation reports no keyframe)
        f = e.info["features"]
        assert np.allclose(f["inliers_px"], e.keypoints_px, atol=0.05) and len(f["inliers_px"]) == e.num_tracked
        assert f["outliers_px"].shape[1:] == (2,) and len(f["outliers_px"]) < len(f["inliers_px"])
        if e.info["keyframe"] != prev.info["keyframe"]:
            assert len(f["new_px"]) > 0
            saw_new += 1
        else:
            assert len(f["new_px"]) == 0
        saw_outliers += len(f["outliers_px"]) > 0
    assert saw_new >= 2 and saw_outliers > 0


def test_barometric_altitude_sets_the_scale(images):
    scale = 1.6
    subset = list(enumerate(images[:10]))
    base = _run(subset, HEIGHT_M)
    scaled = _run(subset, scale * HEIGHT_M)
    assert [e.state for e in base] == [e.state for e in scaled]
    ok = [i for i, e in enumerate(base) if e.state is TrackingState.OK]
    assert len(ok) >= 6
    for i in ok:
        t_base, t_scaled = base[i].odom_from_cam[:3, 3], scaled[i].odom_from_cam[:3, 3]
        np.testing.assert_allclose(t_scaled, scale * t_base, rtol=0.01, atol=0.02)
        # ... and the base run's metres are the truth's.
        true = _true_ref_from_cam(0, i)[:3, 3]
        assert np.linalg.norm(t_base - true) < 0.03 * np.linalg.norm(true) + 0.1


def test_restarts_after_losing_track(images):
    max_lost = ReferenceVO().params.max_lost_frames
    grey = np.full((H_PX, W_PX), 128, np.uint8)
    n_textured, n_grey = 5, max_lost + 2
    back = n_textured + n_grey  # textured again from this frame on, at its true pose
    sequence = [(i, images[i]) for i in range(n_textured)] + [(i, grey) for i in range(n_textured, back)] + \
        [(i, images[i]) for i in range(back, back + 8)]
    est = _run(sequence)
    states = [e.state for e in est]
    assert states[n_textured - 1] is TrackingState.OK and est[n_textured - 1].reset_counter == 0
    # The first max_lost featureless frames: recently lost, then lost with a new odometry frame.
    lost_at = n_textured + max_lost
    assert states[n_textured:lost_at] == [TrackingState.RECENTLY_LOST] * max_lost
    assert all(e.odom_from_cam is None and e.reset_counter == 0 for e in est[n_textured:lost_at])
    assert states[lost_at] is TrackingState.LOST and est[lost_at].reset_counter == 1
    assert states[lost_at + 1] is TrackingState.NOT_INITIALIZED
    # Texture again: a new reference, then initialisation in the new odometry frame (reset 1).
    assert states[back] is TrackingState.NOT_INITIALIZED
    k = _first_ok(est, back)
    assert k <= back + 3
    assert all(s is TrackingState.OK for s in states[k:])
    assert all(e.reset_counter == 1 for e in est[lost_at:])
    # The new odometry frame is the new reference camera's, in metres again.
    for j in range(k, len(est)):
        true = _true_ref_from_cam(back, j)[:3, 3]
        assert np.linalg.norm(est[j].odom_from_cam[:3, 3] - true) < 0.03 * np.linalg.norm(true) + 0.1, j


def test_on_rendered_forest_the_first_tracked_frame_follows_the_initialised_one_without_a_jump():
    """The initial pose is solved as every later frame is (the autopilot's tilt, position and yaw fitted to
    the new map): on the demo's rendered boreal frames, the step from it to the next frame is the true
    step within 15 % (a homography pose, 0.3 deg off the autopilot's tilt, stood 0.6 m from the next
    PnP's at 120 m: a step of 1.8 times the true one, which ArduPilot's gate rejects), and the map's
    scale is then kept on the barometer."""
    from harness.run.conformance import load_sequence

    calibration, sims = load_sequence()
    vo = ReferenceVO()
    vo.reset(calibration)
    posed = []
    for s in sims:
        e = vo.process(s.frame, s.sensors)
        if e.odom_from_cam is not None:
            posed.append((e, s))
    vo.close()
    (e0, s0), (e1, s1) = posed[0], posed[1]
    assert e0.info.get("initialised") and s1.frame.index == s0.frame.index + 1
    step_est = np.linalg.norm(e1.odom_from_cam[:3, 3] - e0.odom_from_cam[:3, 3])
    step_true = np.linalg.norm(s1.world_from_cam[:3, 3] - s0.world_from_cam[:3, 3])
    assert step_est == pytest.approx(step_true, rel=0.15)
    assert all("scale" in e.info for e, _ in posed) and len({e.info["scale"] for e, _ in posed}) > 1


def _run_with_imu(frames: list[tuple[int, np.ndarray]], ahrs_roll_error_deg: float) -> list[Estimate]:
    """As _run, with an IMU at 100 Hz (no noise: gyro zero, the accelerometer reading minus gravity of
    the level flight) and an autopilot whose roll is off by ahrs_roll_error_deg (its tilt error at the
    start, before the VO levels on the accelerometer)."""
    from scipy.spatial.transform import Rotation

    vo = ReferenceVO()
    vo.reset(CALIBRATION)
    ahrs = Rotation.from_euler("x", ahrs_roll_error_deg, degrees=True).as_matrix()
    try:
        out = []
        for i, image in frames:
            t = np.arange(i * 10 - 9, i * 10 + 1) / (10 * FPS)  # the samples since the previous frame
            imu = np.column_stack([t, np.zeros((len(t), 3)), np.tile([0.0, 0.0, -9.80665], (len(t), 1))])
            out.append(vo.process(_frame(i, image), Sensors(baro_alt_m=HEIGHT_M, attitude_ned_from_body=ahrs, imu=imu)))
        return out
    finally:
        vo.close()


def test_the_first_levelling_corrects_the_maps_gravity_instead_of_stepping_the_camera_sideways(images, monkeypatch):
    """The VO starts from the autopilot's tilt (here 0.5 deg of roll error) and replaces it by its own
    levelling on the accelerometer after a second of steady flight. That says where gravity is, not that
    the camera moved against its map: the map's gravity takes the correction, and the track has no step.
    Left to the next PnP instead (_regravitate disabled, as the VO was before), the camera is tilted
    against the map by 0.5 deg and the position steps sideways by about the height times it
    (100 m x 0.0087 = 0.87 m) at the levelling frame."""
    frames = list(enumerate(images[:25]))

    def steps_m(estimates: list[Estimate]) -> np.ndarray:
        """(N-1,) how far each tracked frame's relative motion is from the true one, m."""
        ok = [k for k, e in enumerate(estimates) if e.state is TrackingState.OK]
        ref = ok[0]
        est = np.array([se3_inverse(estimates[ref].odom_from_cam) @ estimates[k].odom_from_cam for k in ok])
        true = np.array([_true_ref_from_cam(ref, k) for k in ok])
        err = est[:, :3, 3] - true[:, :3, 3]
        return np.linalg.norm(np.diff(err, axis=0), axis=1)

    corrected = steps_m(_run_with_imu(frames, 0.5))
    monkeypatch.setattr(ReferenceVO, "_regravitate", lambda self: None)
    stepped = steps_m(_run_with_imu(frames, 0.5))
    assert stepped.max() > 0.5, stepped.round(3)       # the step the correction removes is there without it
    assert corrected.max() < 0.25, corrected.round(3)
