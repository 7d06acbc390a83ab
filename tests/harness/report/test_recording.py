"""recording.rrd is a real rerun file: written by harness.report.recording and read back with rerun's own API
(rerun.chunk.RrdReader, through harness.report.rrd_contents) as the viewer would see it."""

import cv2
import numpy as np
import pytest
from rerun.chunk import RrdReader

from harness.report.bookmarks import Bookmark
from harness.report.recording import FEATURE_STYLE, Recording, error_colours, features_from_estimate, ground_landmarks
from harness.report.rrd_contents import column, read_contents, text_rows, video_samples
from harness.report.video import EncodedSample, H264Encoder, decode_samples
from nav_under_test.contract.conventions import BODY_FROM_CAM_NADIR
from nav_under_test.contract.geometry import se3
from nav_under_test.contract.navigator import CameraCalibration, Estimate, TrackingState

CAL = CameraCalibration(160, 120, 150.0, 150.0, 79.5, 59.5, 30.0, BODY_FROM_CAM_NADIR)
N = 40


def _scene(i: int) -> np.ndarray:
    """A smooth (120, 160, 3) frame with a square moving right: compressible, and each frame different."""
    y, x = np.mgrid[0:120, 0:160]
    img = np.stack([(x * 1.5) % 256, (y * 2.0) % 256, np.full_like(x, 90)], axis=2).astype(np.uint8)
    img[40:80, 10 + 2 * i:50 + 2 * i] = (250, 250, 40)
    return img


def _states(i: int) -> str:
    return "NOT_INITIALIZED" if i < 3 else "LOST" if 20 <= i < 23 else "OK"


def _write(path, n=N, **kw):
    rec = Recording(path, CAL, recording_id="test-run", **kw)
    rec.log_gt_path(np.c_[np.arange(float(n)), np.zeros(n), np.full(n, 120.0)])
    rng = np.random.default_rng(0)
    for i in range(n):
        feats = {"inliers": rng.uniform(0, 120, (30, 2)), "outliers": rng.uniform(0, 120, (10, 2)),
                 "new": rng.uniform(0, 120, (5, 2))}
        rec.log_frame(i, i / 30.0, se3(np.eye(3), [i, 0.0, 120.0]), _scene(i), state=_states(i), features=feats,
                      timings_ms={"navigator": 12.0, "render": 5.0}, navigator_scalars={"scale_m_per_unit": 1.0},
                      reset_counter=0 if i < 23 else 1)
    rec.log_ahrs_errors(np.arange(n), np.arange(n) / 30.0, np.tile([0.1, 0.2, 0.5], (n, 1)))
    err = np.linspace(0.0, 4.0, n)
    rec.log_aligned(np.arange(n), np.arange(n) / 30.0, np.c_[np.arange(float(n)), err, np.full(n, 120.0)], err,
                    np.linspace(0.0, 1.0, n))
    rec.log_ekf_track(np.arange(n), np.arange(n) / 30.0, np.c_[np.arange(float(n)), np.ones(n), np.full(n, 120.0)],
                      np.full(n, 1.0))
    sink = {"checks": {"latency": {"status": "fail", "summary": "fused 60 ms late", "count": n,
                                   "spans": [[0.0, (n - 1) / 30.0, n]]},
                       "covariance": {"status": "warn", "summary": "covariance too small", "count": 3,
                                      "first": {"t_msg_s": 10 / 30.0, "t_s": 10.5 / 30.0}},
                       "gps_origin": {"status": "warn", "summary": "no SET_GPS_GLOBAL_ORIGIN", "count": 0, "first": None},
                       "rate_gaps": {"status": "pass", "summary": "fine"}}}
    rec.log_link_checks(sink, np.arange(n) / 30.0)
    rec.log_gate({"passed": False, "n_pass": 1, "n_fail": 1, "criteria": [
        {"name": "mavlink.latency", "verdict": "fail", "reason": "fail: fused 60 ms late"},
        {"name": "coverage >= 0.95", "verdict": "pass", "reason": "ok"}]}, n - 1, (n - 1) / 30.0)
    rec.log_bookmarks([Bookmark("worst_error", n - 1, (n - 1) / 30.0, "largest position error 4.00 m", "ERROR"),
                       Bookmark("tracking_lost", 20, 20 / 30.0, "tracking LOST (was OK)")])
    rec.close()
    return rec


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / "recording.rrd"
    rec = _write(path, image_scale=1.0, lossless_frames=2)
    return path, rec, read_contents(path)


def test_the_blueprint_has_one_time_series_view_per_unit_and_the_diagnosis_views(recorded):
    _, _, c = recorded
    assert c.n_recordings == 1 and c.n_blueprints == 1
    assert c.view_origins("TimeSeries") == {"/metrics/position_m", "/metrics/rotation_deg", "/metrics/time_ms",
                                            "/metrics/features", "/metrics/ratio", "/metrics/navigator"}
    assert c.view_origins("3D") == {"/world"}
    assert {"/world/drone/camera", "/legend", "/lossless"} <= c.view_origins("2D")
    assert c.view_origins("StateTimeline") == {"/checks"}
    assert c.view_origins("TextLog") == {"/log", "/bookmarks"}
    names = {name for _, name, _ in c.views}
    assert {"position error (m)", "rotation error (deg)", "timings (ms)", "features (count)"} <= names


def test_every_scalar_lives_under_its_units_view(recorded):
    _, _, c = recorded
    by_unit = {"/metrics/position_m": {"estimate", "ekf", "worst"},
               "/metrics/rotation_deg": {"estimate", "ahrs_roll", "ahrs_pitch", "ahrs_yaw"},
               "/metrics/time_ms": {"navigator", "render"},
               "/metrics/features": {"inliers", "outliers", "new"}, "/metrics/ratio": {"inliers"},
               "/metrics/navigator": {"scale_m_per_unit"}}
    for origin, names in by_unit.items():
        temporal = {e.rsplit("/", 1)[1] for e, static in c.rows if e.startswith(origin + "/") and not static}
        assert temporal == names, origin
    assert c.rows[("/metrics/position_m/estimate", False)] == N
    assert c.archetypes["/metrics/position_m/estimate"] == {"Scalars", "SeriesLines"}
    ratio = [v for _, v in column(recorded[0], "/metrics/ratio/inliers", "Scalars:scalars")]
    assert np.allclose(np.ravel(ratio), 30 / 40)


def test_the_camera_view_holds_the_video_and_features_sized_in_ui_points_and_coloured_per_set(recorded):
    path, _, c = recorded
    assert c.archetypes["/world/drone/camera/image"] == {"VideoStream"}
    assert c.rows[("/world/drone/camera/image", False)] == N
    assert c.rows[("/world/drone/camera", False)] == N and ("/world/drone/camera", True) in c.rows  # pose, Pinhole
    colours = {}
    for name in ("inliers", "outliers", "new"):
        entity = f"/world/drone/camera/image/features/{name}"
        assert c.rows[(entity, False)] == N, name
        radii = [r for r in _static(path, entity, "Points2D:radii")]
        assert radii and all(r < 0 for r in radii), f"{name}: radii must be UI points (negative), got {radii}"
        assert -min(radii) >= 2.5, "a one-pixel dot is invisible; features are at least 2.5 UI points"
        colours[name] = tuple(_static(path, entity, "Points2D:colors"))
    assert len(set(colours.values())) == 3, "inliers, outliers and new points must differ in colour"


def _static(path, entity, name):
    from rerun.chunk import RrdReader

    for chunk in RrdReader(path).stream():
        if chunk.entity_path == entity and chunk.is_static:
            batch = chunk.to_record_batch()
            if name in batch.schema.names:
                return list(np.ravel(batch.column(name).to_pylist()))
    return []


def test_the_video_decodes_to_the_frames_the_navigator_saw(recorded):
    path, rec, _ = recorded
    samples = video_samples(path)
    assert [f for f, _, _ in samples] == list(range(N))
    assert samples[0][2] and [f for f, _, key in samples if key] == [0, 30]  # a keyframe every 30 frames
    decoded = decode_samples([data for _, data, _ in samples])
    assert len(decoded) == N
    for i in (0, 17, N - 1):
        mse = np.mean((decoded[i].astype(float) - _scene(i)) ** 2)
        assert 10 * np.log10(255**2 / mse) > 30.0, f"frame {i}: PSNR too low"
    assert rec.video_bytes == sum(len(d) for _, d, _ in samples)


def test_the_estimate_is_coloured_by_its_error_with_a_colour_scale(recorded):
    path, _, c = recorded
    assert c.archetypes["/world/estimate/trajectory"] == {"LineStrips3D"}
    strips = _static(path, "/world/estimate/trajectory", "LineStrips3D:colors")
    assert len(strips) == N - 1, "one segment per frame pair"
    ramp = error_colours(np.linspace(0, 4.0, N), 4.0)
    packed = [int.from_bytes(bytes([*rgb, 255]), "big") for rgb in ramp[1:]]
    assert [s & 0xFFFFFFFF for s in strips] == packed, "segment k has the colour of the error at its end"
    assert len(set(packed)) > 10
    assert ("/legend/error_scale", True) in c.rows and c.archetypes["/legend/error_scale"] == {"Image"}
    assert c.rows[("/world/estimate/position", False)] == N
    assert c.rows[("/world/gt/trajectory", True)] == 1 and c.rows[("/world/ekf/trajectory", True)] == 1
    worst = column(path, "/metrics/position_m/worst", "Scalars:scalars")
    assert [f for f, _ in worst] == [N - 1]


def test_tracking_and_failing_link_checks_are_lanes_and_log_rows_on_the_timeline(recorded):
    path, _, c = recorded
    lanes = {e for e, static in c.rows if e.startswith("/checks/") and not static}
    assert lanes == {"/checks/tracking", "/checks/link/latency", "/checks/link/covariance",
                     "/checks/link/gps_origin"}  # not the passing one
    latency = column(path, "/checks/link/latency", "StateChange:state")
    assert latency == [(0, ["fail"])]  # from the first sample to the last
    covariance = column(path, "/checks/link/covariance", "StateChange:state")
    assert covariance == [(0, ["pass"]), (10, ["warn"])], "a check without spans is marked from its first offender"
    assert column(path, "/checks/link/gps_origin", "StateChange:state") == [(0, ["warn"])], "a run-level verdict"
    tracking = [(f, s[0]) for f, s in column(path, "/checks/tracking", "StateChange:state")]
    assert tracking == [(0, "NOT_INITIALIZED"), (3, "OK"), (20, "LOST"), (23, "OK")]
    link = text_rows(path, "/log/link")
    assert any(lv == "ERROR" and "mavlink.latency FAIL" in t and f == 0 for f, lv, t in link)
    assert any(lv == "WARN" and "mavlink.covariance WARN" in t and f == 10 for f, lv, t in link)
    gate = text_rows(path, "/log/gate")
    assert gate[0][0] == N - 1 and "gate FAILED" in gate[0][2]
    assert [t for _, _, t in gate[1:]] == ["fail: mavlink.latency: fail: fused 60 ms late"]
    nav = [t for _, _, t in text_rows(path, "/log/navigator")]
    assert "navigator reset (reset_counter 1)" in nav and "tracking LOST" in nav


def test_bookmarks_are_rows_at_their_frames(recorded):
    rows = text_rows(recorded[0], "/bookmarks")
    assert [(f, lv) for f, lv, _ in rows] == [(20, "WARN"), (N - 1, "ERROR")]
    assert "[worst_error]" in rows[1][2]


def test_lossless_frames_around_a_tracking_loss_and_a_reset_are_bit_exact(recorded):
    path, _, c = recorded
    frames = column(path, "/lossless/image", "EncodedImage:blob")
    kept = sorted(f for f, _ in frames)
    # 2 before and 2 from the loss at 20, 2 before and 2 from the reset at 23 (21 and 22 once each)
    assert kept == [18, 19, 20, 21, 22, 23, 24]
    for f, blob in frames:
        png = np.asarray(np.ravel(blob), dtype=np.uint8)
        image = cv2.cvtColor(cv2.imdecode(png, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        assert np.array_equal(image, _scene(f)), f"frame {f} is not lossless"


def test_without_lossless_frames_none_are_kept_and_the_video_is_scaled(tmp_path):
    rec = _write(tmp_path / "r.rrd", n=5, image_scale=0.5)
    c = read_contents(tmp_path / "r.rrd")
    assert not c.entities("/lossless")
    decoded = decode_samples([d for _, d, _ in video_samples(tmp_path / "r.rrd")])
    assert decoded[0].shape == (60, 80, 3)
    assert rec.frames_logged == 5


def test_a_camera_codecs_own_samples_are_logged_unchanged(tmp_path):
    enc = H264Encoder(160, 120)
    rec = Recording(tmp_path / "r.rrd", CAL, recording_id="coded", image_scale=1.0)
    own = []
    for i in range(3):
        (sample,) = enc.encode(i, _scene(i))
        own.append(sample)
        rec.log_frame(i, i / 30.0, np.eye(4), _scene(i), state="OK", encoded=sample)
    rec.close()
    assert [d for _, d, _ in video_samples(tmp_path / "r.rrd")] == [s.data for s in own]
    with pytest.raises(ValueError, match="expected uint8 120x160"):
        enc.encode(3, np.zeros((60, 80, 3), np.uint8))
    assert isinstance(own[0], EncodedSample) and own[0].keyframe


def test_a_frame_without_its_camera_sample_switches_the_stream_to_the_recordings_own_encoder(tmp_path):
    # frames 0-2 come with the camera's samples, frame 3 without (a cache entry that kept none): from 3 on the
    # recording encodes every frame itself, since the camera's frame 4 predicts from the camera's frame 3, which
    # the viewer only has as the recording's encode of it
    enc = H264Encoder(160, 120)
    rec = Recording(tmp_path / "r.rrd", CAL, recording_id="mixed", image_scale=1.0)
    own = [enc.encode(i, _scene(i))[0] for i in range(5)]
    for i in range(5):
        rec.log_frame(i, i / 30.0, np.eye(4), _scene(i), state="OK", encoded=None if i == 3 else own[i])
    rec.close()
    logged = video_samples(tmp_path / "r.rrd")
    assert [f for f, _, _ in logged] == list(range(5))
    assert [d for _, d, _ in logged[:3]] == [s.data for s in own[:3]]
    assert logged[3][2] and logged[4][1] != own[4].data  # the recording's own stream, from a keyframe
    assert rec.video_source == "camera, then recording"
    decoded = decode_samples([d for _, d, _ in logged])
    assert len(decoded) == 5
    for i, image in enumerate(decoded):
        assert np.abs(image.astype(int) - _scene(i)).mean() < 6.0, f"frame {i} does not decode to what was seen"


def test_frames_a_realtime_navigator_dropped_keep_no_lossless_frames_as_a_tracking_loss(tmp_path):
    rec = Recording(tmp_path / "r.rrd", CAL, recording_id="dropped", image_scale=0.5, lossless_frames=1)
    for i, state in enumerate(["OK", "OK", "DROPPED", "OK", "OK", "DROPPED", "LOST", "OK"]):
        rec.log_frame(i, i / 30.0, np.eye(4), _scene(i), state=state)
    rec.close()
    assert rec.video_source == "recording"
    # only the loss at 6 (and the frame before it): the drops at 2 and 5 are no change of the tracking
    assert sorted(f for f, _ in column(tmp_path / "r.rrd", "/lossless/image", "EncodedImage:blob")) == [5, 6]
    lane = [s for _, s in column(tmp_path / "r.rrd", "/checks/tracking", "StateChange:state")]
    assert len(lane) == 6  # the lane still shows every drop: OK 0, DROPPED 2, OK 3, DROPPED 5, LOST 6, OK 7


def test_features_come_from_the_navigators_info_or_its_keypoints():
    pose = np.eye(4)
    split = Estimate(0.0, TrackingState.OK, pose, keypoints_px=np.zeros((4, 2)),
                     info={"features": {"inliers_px": [[1, 2], [3, 4]], "outliers_px": [[5, 6]], "new_px": []}})
    feats = features_from_estimate(split)
    assert set(feats) == {"inliers", "outliers", "new"} and feats["inliers"].shape == (2, 2) and len(feats["new"]) == 0
    plain = Estimate(0.0, TrackingState.OK, pose, keypoints_px=np.ones((4, 2)))
    assert set(features_from_estimate(plain)) == {"tracked"} and set(FEATURE_STYLE) >= {"tracked"}
    assert features_from_estimate(None) == {}


def test_ground_truth_landmarks_are_reprojected_with_the_true_pose(tmp_path):
    landmarks = ground_landmarks(np.array([[0.0, 0.0, 120.0], [10.0, 0.0, 120.0]]), lambda x, y: np.zeros_like(x), 20.0)
    assert len(landmarks) > 4 and np.all(landmarks[:, 2] == 0.0)
    rec = Recording(tmp_path / "r.rrd", CAL, recording_id="lm", image_scale=1.0)
    rec.log_landmarks(np.array([[0.0, 0.0, 0.0], [5000.0, 0.0, 0.0]]))  # below the camera; far outside the image
    down = se3(np.diag([1.0, -1.0, -1.0]), [0.0, 0.0, 120.0])  # camera RDF looking down (z forward = -world z)
    rec.log_frame(0, 0.0, down, _scene(0), state="OK")
    rec.close()
    ((_, xy),) = column(tmp_path / "r.rrd", "/world/drone/camera/image/features/landmarks_gt", "Points2D:positions")
    assert np.allclose(np.reshape(xy, (-1, 2)), [[CAL.cx_px, CAL.cy_px]])


def test_the_streamed_file_is_compacted_by_rerun_keeping_every_row(tmp_path):
    import rerun as rr
    from rerun.chunk import RrdReader

    from harness.report.recording import optimize_rrd

    path = tmp_path / "streamed.rrd"
    rec = rr.RecordingStream("vo_harness", recording_id="streamed")
    rec.save(str(path))
    for i in range(60):  # one flush per frame: one chunk per entity and frame, as a slow run streams it
        rec.set_time("frame", sequence=i)
        rec.log("/metrics/position_m/estimate", rr.Scalars(float(i)))
        rec.log("/world/drone/camera/image/features/inliers", rr.Points2D(np.full((50, 2), float(i))))
        rec.flush()
    rec.disconnect()
    before = read_contents(path)
    chunks_before = sum(1 for _ in RrdReader(path).stream())
    assert optimize_rrd(path)
    after = read_contents(path)
    assert after.rows == before.rows and after.n_recordings == 1
    assert sum(1 for _ in RrdReader(path).stream()) < chunks_before / 10
    assert not (tmp_path / "streamed.rrd.optimized").exists()


def test_the_ahrs_errors_are_three_time_series_on_both_timelines(tmp_path):
    path = tmp_path / "ahrs.rrd"
    rec = Recording(path, CAL, recording_id="ahrs")
    frames = np.arange(3, 8)
    errors = np.c_[np.linspace(0, 1, 5), np.linspace(0, -2, 5), np.linspace(0, 3, 5)]
    rec.log_ahrs_errors(frames, frames / 30.0, errors)
    rec.log_ahrs_errors(np.zeros(0, int), np.zeros(0), np.zeros((0, 3)))  # a run with no frame logs nothing
    rec.close()
    series = {}
    for chunk in RrdReader(path).stream():
        if chunk.entity_path.startswith("/metrics/rotation_deg/ahrs_") and not chunk.is_static:  # static: its style
            batch = chunk.to_record_batch()
            series[chunk.entity_path] = (batch.column("frame").to_pylist(),
                                         [v[0] for v in batch.column("Scalars:scalars").to_pylist()],
                                         batch.column("sim_time").cast("int64").to_pylist())
    assert set(series) == {f"/metrics/rotation_deg/ahrs_{a}" for a in ("roll", "pitch", "yaw")}
    for i, axis in enumerate(("roll", "pitch", "yaw")):
        frame, value, sim_ns = series[f"/metrics/rotation_deg/ahrs_{axis}"]
        assert frame == frames.tolist() and value == pytest.approx(errors[:, i].tolist())
        assert sim_ns == pytest.approx((frames / 30.0 * 1e9).tolist(), abs=1)
