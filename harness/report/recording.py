"""The rerun recording of a run (recording.rrd), written as the run goes (rerun's file sink streams), with
the diagnosis layout (harness.report.blueprint) inside. docs/recording.md shows each view.

Entities (world ENU, z up; the camera RDF as rerun expects; every scalar's unit in its path):

- ``/world``: view coordinates RIGHT_HAND_Z_UP (static); ``/world/terrain``: textured mesh (static, optional);
- ``/world/gt/trajectory``: the true camera path, green (static);
- ``/world/landmarks``: ground-truth landmarks on the terrain (static, optional);
- ``/world/drone/camera``: Transform3D of the true camera pose per frame, and its Pinhole (static);
- ``/world/drone/camera/image``: the frames as an H.264 VideoStream (harness.report.video), at
  ``image_scale`` of the camera's resolution (the Pinhole is scaled to match);
- ``/world/drone/camera/image/features/{inliers,outliers,new,tracked}``: the navigator's features per frame
  (Points2D, radii in UI points so they stay visible at any zoom), ``.../landmarks_gt``: the landmarks
  reprojected with the true pose and the lens model;
- ``/world/estimate/trajectory``: the aligned estimate after scoring, one segment per frame pair coloured by
  the position error (static); ``/world/estimate/position``: the aligned position per frame;
  ``/world/estimate/worst``: the frame of the largest error (static, labelled);
- ``/world/ekf/trajectory``, ``/world/ekf/position``: the autopilot EKF's track, when there is one;
- ``/legend/error_scale``: the colour scale of the estimate's error, metres (static image);
- ``/lossless/image``: lossless PNG frames (full resolution) around bookmarks, when asked for;
- ``/metrics/position_m/{estimate,ekf}``, ``/metrics/rotation_deg/{estimate,ahrs_roll,ahrs_pitch,ahrs_yaw}``,
  ``/metrics/time_ms/{navigator,render}``, ``/metrics/features/{tracked,inliers,outliers,new}``,
  ``/metrics/ratio/inliers``, ``/metrics/navigator/<name>``: time series, one view per unit;
- ``/checks/tracking`` and ``/checks/link/<check>``: state lanes (StateChange) per sample;
- ``/log/navigator``, ``/log/link``, ``/log/gate``: TextLogs (tracking changes, resets, the navigator's
  events and failure; each link check's failure or warning as it starts; the gate's outcome);
- ``/bookmarks``: one TextLog row per bookmark (harness.report.bookmarks).

Timelines: ``frame`` (sequence) and ``sim_time`` (mission seconds, the frame's exposure middle).
"""

from __future__ import annotations

from collections import deque
from pathlib import Path

import cv2
import numpy as np
import rerun as rr

from harness.report.blueprint import diagnosis_blueprint
from harness.report.video import DEFAULT_CRF, DEFAULT_GOP_FRAMES, EncodedSample, H264Encoder, even_size
from nav_under_test.contract.distortion import model as distortion_model
from nav_under_test.contract.navigator import CameraCalibration

#: feature sets a navigator may report (Estimate.info["features"]) -> (colour RGB, radius in UI points)
FEATURE_STYLE = {"inliers": ((40, 220, 60), 3.0), "outliers": ((240, 40, 40), 3.0),
                 "new": ((40, 220, 240), 3.5), "tracked": ((255, 200, 0), 3.0)}
LANDMARK_STYLE = ((230, 60, 230), 2.5)
#: tracking state -> lane colour
STATE_COLOURS = {"OK": (40, 170, 60), "NOT_INITIALIZED": (120, 120, 120), "RECENTLY_LOST": (240, 160, 0),
                 "LOST": (220, 30, 30), "NO_OUTPUT": (150, 60, 200), "DROPPED": (60, 60, 60)}
CHECK_COLOURS = {"pass": (40, 170, 60), "warn": (240, 160, 0), "fail": (220, 30, 30), "skip": (120, 120, 120)}
GT_COLOUR, EKF_COLOUR = (40, 200, 40), (60, 120, 255)
#: the error colour map (matplotlib's name) and how many link-check rows per check the log gets at most
ERROR_COLORMAP = "turbo"
MAX_LINK_ROWS_PER_CHECK = 50


def features_from_estimate(est) -> dict[str, np.ndarray]:
    """The feature sets of a navigator's Estimate, full-resolution pixels (K, 2) each: its
    ``info["features"]`` ({"inliers_px", "outliers_px", "new_px"}) when it tells them apart, else its
    keypoints_px as "tracked". Empty for no estimate."""
    if est is None:
        return {}
    given = (est.info or {}).get("features") if isinstance(est.info, dict) else None
    out = {}
    if isinstance(given, dict):
        for name in ("inliers", "outliers", "new"):
            xy = given.get(f"{name}_px")
            if xy is not None:
                out[name] = np.asarray(xy, dtype=float).reshape(-1, 2)
    if not out and est.keypoints_px is not None:
        out["tracked"] = np.asarray(est.keypoints_px, dtype=float).reshape(-1, 2)
    return out


def error_colours(error_m: np.ndarray, max_m: float) -> np.ndarray:
    """(N,) errors, m -> (N, 3) uint8 RGB on ERROR_COLORMAP over [0, max_m]."""
    from matplotlib import colormaps

    scale = max(float(max_m), 1e-9)
    rgba = colormaps[ERROR_COLORMAP](np.clip(np.asarray(error_m, dtype=float) / scale, 0.0, 1.0))
    return (rgba[:, :3] * 255).round().astype(np.uint8)


def error_scale_image(max_m: float, width_px: int = 480, height_px: int = 96) -> np.ndarray:
    """(H, W, 3) uint8 RGB colour bar of ERROR_COLORMAP from 0 to max_m metres, labelled (matplotlib Agg)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure

    dpi = 96
    fig = Figure(figsize=(width_px / dpi, height_px / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes((0.04, 0.55, 0.92, 0.3))
    bar = fig.colorbar(ScalarMappable(Normalize(0.0, max(float(max_m), 1e-9)), ERROR_COLORMAP), cax=ax,
                       orientation="horizontal")
    bar.set_label("estimate position error (m)", fontsize=9)
    bar.ax.tick_params(labelsize=8)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[:, :, :3].copy()


def ground_landmarks(camera_path_m: np.ndarray, height_m, spacing_m: float, max_points: int = 4000) -> np.ndarray:
    """(K, 3) world ENU points on the terrain (``height_m(x, y)`` -> z) on a grid of ``spacing_m`` over the
    ground below the (N, 3) camera path, at most ``max_points`` (the grid is coarsened to fit)."""
    xy = np.asarray(camera_path_m, dtype=float)[:, :2]
    lo, hi = xy.min(0) - 2 * spacing_m, xy.max(0) + 2 * spacing_m
    spacing = float(spacing_m)
    while True:
        gx, gy = np.meshgrid(np.arange(lo[0], hi[0], spacing), np.arange(lo[1], hi[1], spacing))
        pts = np.c_[gx.ravel(), gy.ravel()]
        # keep the grid near the path only (within 2 spacings of some camera position, thinned path)
        path = xy[:: max(1, len(xy) // 200)]
        d = np.min(np.linalg.norm(pts[:, None, :] - path[None, :, :], axis=2), axis=1)
        pts = pts[d <= 2.0 * spacing_m]
        if len(pts) <= max_points:
            break
        spacing *= 1.4
    return np.c_[pts, np.asarray(height_m(pts[:, 0], pts[:, 1]), dtype=float)]


class _LosslessWindow:
    """The full-resolution frames to keep losslessly: ``frames`` before and after each bookmark seen during
    the run (a ring of the last ``frames``), and around the largest online error so far (written at close).
    The online error is the navigator's own camera pose anchored at its first pose (re-anchored after a
    reset) against the true camera: the run's scored error is only known after it, this one is close to it
    (docs/recording.md)."""

    def __init__(self, frames: int):
        self.n = int(frames)
        self.ring: deque = deque(maxlen=self.n)
        self.after = 0
        self.written: set[int] = set()
        self.worst = -1.0
        self.worst_window: list = []
        self.worst_after = 0
        self._world_from_odom = None
        self._reset = None

    def online_error(self, est, world_from_cam: np.ndarray) -> float | None:
        pose = getattr(est, "odom_from_cam", None) if est is not None else None
        if pose is None:
            return None
        if self._world_from_odom is None or est.reset_counter != self._reset:
            self._world_from_odom = world_from_cam @ np.linalg.inv(pose)
            self._reset = est.reset_counter
        return float(np.linalg.norm((self._world_from_odom @ pose)[:3, 3] - world_from_cam[:3, 3]))


class Recording:
    """Streams one run into ``path`` (module docstring). image_scale: the video is this fraction of the
    camera's resolution (even sizes; the Pinhole is scaled to match); crf, gop_frames: its H.264 quality
    and keyframe interval (harness.report.video); lossless_frames: keep this many lossless full-resolution
    frames before and after each bookmark (0: none); application_id: rerun's (one blueprint per id)."""

    def __init__(self, path: str | Path, calibration: CameraCalibration, *, recording_id: str,
                 image_scale: float = 0.5, crf: int = DEFAULT_CRF, gop_frames: int = DEFAULT_GOP_FRAMES,
                 lossless_frames: int = 0, application_id: str = "vo_harness"):
        self.path = Path(path)
        self.calibration = calibration
        c = calibration
        self._size = even_size(round(c.width_px * image_scale), round(c.height_px * image_scale))
        self._sx, self._sy = self._size[0] / c.width_px, self._size[1] / c.height_px
        self._rec = rr.RecordingStream(application_id, recording_id=recording_id)
        self._rec.save(str(self.path), default_blueprint=diagnosis_blueprint())
        self._encoder = None
        self._crf, self._gop = int(crf), int(gop_frames)
        self._frame_t: dict[int, float] = {}
        self._lossless = _LosslessWindow(lossless_frames) if lossless_frames > 0 else None
        self._last_state: str | None = None
        self._last_tracking: str | None = None  # the last state of a frame the navigator worked on (not DROPPED)
        self._last_reset: int | None = None
        self._landmarks_world: np.ndarray | None = None
        self.video_bytes = 0
        self.frames_logged = 0
        #: where the video's samples came from: "camera" (the camera codec's own stream), "recording" (the
        #: frames encoded here), "camera, then recording" (a frame came without its sample), None (no frame)
        self.video_source: str | None = None
        rec = self._rec
        rec.log("/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        k = np.array([[c.fx_px * self._sx, 0.0, c.cx_px * self._sx], [0.0, c.fy_px * self._sy, c.cy_px * self._sy],
                      [0.0, 0.0, 1.0]])
        rec.log("/world/drone/camera", rr.Pinhole(image_from_camera=k, resolution=list(self._size),
                                                  camera_xyz=rr.ViewCoordinates.RDF,
                                                  image_plane_distance=20.0), static=True)
        rec.log("/world/drone/camera/image", rr.VideoStream(codec=rr.VideoCodec.H264), static=True)
        for name, (colour, radius) in FEATURE_STYLE.items():
            rec.log(f"/world/drone/camera/image/features/{name}",
                    rr.Points2D.from_fields(colors=[colour], radii=rr.components.Radius.ui_points(radius)),
                    static=True)
        rec.log("/checks/tracking", rr.StateConfiguration(values=list(STATE_COLOURS),
                                                          colors=[list(v) for v in STATE_COLOURS.values()]),
                static=True)
        for name, colour in (("estimate", (230, 60, 60)), ("ekf", EKF_COLOUR)):
            rec.log(f"/metrics/position_m/{name}", rr.SeriesLines(colors=[colour], names=[name], widths=[2.0]),
                    static=True)
        rec.log("/metrics/position_m/worst", rr.SeriesPoints(colors=[(255, 0, 255)], markers=["diamond"],
                                                             marker_sizes=[8.0], names=["worst"]), static=True)
        for name, colour in (("estimate", (230, 60, 60)), ("ahrs_roll", (90, 160, 255)),
                             ("ahrs_pitch", (60, 200, 200)), ("ahrs_yaw", (200, 120, 255))):
            rec.log(f"/metrics/rotation_deg/{name}", rr.SeriesLines(colors=[colour], names=[name]), static=True)
        for name, (colour, _) in FEATURE_STYLE.items():
            rec.log(f"/metrics/features/{name}", rr.SeriesLines(colors=[colour], names=[name]), static=True)

    # ---- static content --------------------------------------------------------------------------
    def log_terrain(self, vertices_m: np.ndarray, faces: np.ndarray, uv: np.ndarray, texture_rgb: np.ndarray) -> None:
        """(V, 3) world ENU vertices, (F, 3) triangle indices, (V, 2) OpenGL UVs (origin bottom-left),
        (H, W, 3) uint8 texture whose row 0 is the top (v = 1)."""
        self._rec.log("/world/terrain", rr.Mesh3D(
            vertex_positions=vertices_m, triangle_indices=faces,
            vertex_texcoords=np.c_[uv[:, 0], 1.0 - uv[:, 1]],  # rerun's UV origin is top-left
            albedo_texture=texture_rgb), static=True)

    def log_gt_path(self, xyz_m: np.ndarray) -> None:
        """(N, 3) world ENU positions of the true camera path."""
        self._rec.log("/world/gt/trajectory", rr.LineStrips3D([xyz_m], colors=[GT_COLOUR], radii=0.5), static=True)

    def log_landmarks(self, xyz_m: np.ndarray) -> None:
        """(K, 3) world ENU ground-truth landmarks: shown in 3-D, and reprojected into every later frame
        with the true camera pose and the calibration's lens model (``.../features/landmarks_gt``)."""
        self._landmarks_world = np.asarray(xyz_m, dtype=float).reshape(-1, 3)
        self._rec.log("/world/landmarks", rr.Points3D(self._landmarks_world, colors=[LANDMARK_STYLE[0]], radii=0.4),
                      static=True)
        self._rec.log("/world/drone/camera/image/features/landmarks_gt",
                      rr.Points2D.from_fields(colors=[LANDMARK_STYLE[0]],
                                              radii=rr.components.Radius.ui_points(LANDMARK_STYLE[1])), static=True)

    @property
    def size_px(self) -> tuple[int, int]:
        """(width, height) of the recording's video frames."""
        return self._size

    # ---- per frame -----------------------------------------------------------------------------------
    def set_frame(self, index: int, t_s: float) -> None:
        self._rec.set_time("frame", sequence=int(index))
        self._rec.set_time("sim_time", duration=float(t_s))

    def log_frame(self, index: int, t_s: float, world_from_cam: np.ndarray, image: np.ndarray, *,
                  state: str, features: dict[str, np.ndarray] | None = None, timings_ms: dict | None = None,
                  navigator_scalars: dict | None = None, reset_counter: int | None = None, estimate=None,
                  encoded: EncodedSample | None = None) -> None:
        """One frame: (4, 4) world_from_cam (truth, camera RDF), the (H, W[, 3]) uint8 image the navigator
        got, its tracking state, its feature sets ({"inliers"|"outliers"|"new"|"tracked": (K, 2) pixels at
        full resolution}; features_from_estimate), timings (name -> ms: navigator, render), the navigator's
        own scalars, its reset_counter, its Estimate (for the lossless window's online error), and, when
        the camera model coded the frame itself, its H.264 ``encoded`` sample (logged as it is)."""
        rec = self._rec
        self.set_frame(index, t_s)
        self._frame_t[int(index)] = float(t_s)
        rec.log("/world/drone/camera", rr.Transform3D(translation=world_from_cam[:3, 3], mat3x3=world_from_cam[:3, :3]))
        self._log_video(index, image, encoded)
        self._log_features(features or {}, world_from_cam)
        for name, value in (timings_ms or {}).items():
            if value is not None and np.isfinite(value):
                rec.log(f"/metrics/time_ms/{name}", rr.Scalars(float(value)))
        for name, value in (navigator_scalars or {}).items():
            if value is not None and np.isfinite(value):
                rec.log(f"/metrics/navigator/{name}", rr.Scalars(float(value)))
        bookmark = None
        if state != self._last_state:
            rec.log("/checks/tracking", rr.StateChange(state=[state]))
            level = "INFO" if state in ("OK", "NOT_INITIALIZED") else "WARN"
            rec.log("/log/navigator", rr.TextLog(f"tracking {state}", level=level))
            self._last_state = state
        if state != "DROPPED":  # a frame the navigator never started on (real time) says nothing of its tracking
            if self._last_tracking == "OK" and state != "OK":
                bookmark = "tracking lost"
            self._last_tracking = state
        if reset_counter is not None:
            if self._last_reset is not None and reset_counter != self._last_reset:
                rec.log("/log/navigator", rr.TextLog(f"navigator reset (reset_counter {reset_counter})", level="WARN"))
                bookmark = "reset"
            self._last_reset = reset_counter
        if self._lossless is not None:
            self._keep_lossless(index, t_s, image, bookmark, self._lossless.online_error(estimate, world_from_cam))
        self.frames_logged += 1

    def _log_video(self, index: int, image: np.ndarray, encoded: EncodedSample | None) -> None:
        """The camera's own sample when it came with the frame, else the frame encoded here. One stream
        never mixes the two: once a frame came without its sample (a run from a frame cache entry that kept
        none), the camera's next samples predict from the camera's own pictures, which the viewer's decoder
        then holds only as this encoder coded them (drift until the camera's next keyframe, and a
        reference the two encoders may lay out differently), so every later frame is encoded here too."""
        use_own = encoded is not None and self._encoder is None
        samples = [encoded] if use_own else self._encode(index, image)
        self.video_source = ("camera" if use_own and self.video_source in (None, "camera")
                             else "recording" if self.video_source in (None, "recording") else "camera, then recording")
        for s in samples:
            t = self._frame_t.get(s.index)
            if t is None:
                continue
            self.set_frame(s.index, t)
            self._rec.log("/world/drone/camera/image", rr.VideoStream.from_fields(sample=s.data, is_keyframe=s.keyframe))
            self.video_bytes += len(s.data)
        self.set_frame(index, self._frame_t[int(index)])

    def _encode(self, index: int, image: np.ndarray) -> list[EncodedSample]:
        if self._encoder is None:
            self._encoder = H264Encoder(*self._size, fps=self.calibration.fps, crf=self._crf, gop_frames=self._gop)
        small = image if image.shape[1::-1] == self._size else cv2.resize(image, self._size,
                                                                             interpolation=cv2.INTER_AREA)
        return self._encoder.encode(index, small)

    def _log_features(self, features: dict[str, np.ndarray], world_from_cam: np.ndarray) -> None:
        rec = self._rec
        scale = np.array([self._sx, self._sy])
        for name in FEATURE_STYLE:
            xy = features.get(name)
            path = f"/world/drone/camera/image/features/{name}"
            if xy is not None and len(xy):
                rec.log(path, rr.Points2D(np.asarray(xy, dtype=float) * scale))
            else:
                rec.log(path, rr.Points2D(np.zeros((0, 2))))
            if name in features:
                rec.log(f"/metrics/features/{name}", rr.Scalars(float(len(xy))))
        if "inliers" in features and "outliers" in features:
            n_in, n_out = len(features["inliers"]), len(features["outliers"])
            if n_in + n_out:
                rec.log("/metrics/ratio/inliers", rr.Scalars(n_in / (n_in + n_out)))
        if self._landmarks_world is not None:
            rec.log("/world/drone/camera/image/features/landmarks_gt",
                    rr.Points2D(self._project(world_from_cam) * scale))

    def _project(self, world_from_cam: np.ndarray) -> np.ndarray:
        """(K, 2) full-resolution pixels of the landmarks in front of the camera and inside the image."""
        c = self.calibration
        cam_from_world = np.linalg.inv(world_from_cam)
        xyz = self._landmarks_world @ cam_from_world[:3, :3].T + cam_from_world[:3, 3]
        xyz = xyz[xyz[:, 2] > 0.1]
        xy_n = xyz[:, :2] / xyz[:, 2:3]
        if c.distortion_model != "none" and c.distortion:
            xy_n = distortion_model(c.distortion_model).distort(xy_n, tuple(c.distortion))
        px = xy_n * [c.fx_px, c.fy_px] + [c.cx_px, c.cy_px]
        inside = (px[:, 0] >= 0) & (px[:, 0] < c.width_px) & (px[:, 1] >= 0) & (px[:, 1] < c.height_px)
        return px[inside]

    def log_event(self, index: int, t_s: float, text: str, level: str = "INFO") -> None:
        """A navigator event (Estimate.info["events"], a failure) on /log/navigator at this frame."""
        self.set_frame(index, t_s)
        self._rec.log("/log/navigator", rr.TextLog(text, level=level))

    def log_navigator_failure(self, index: int, t_s: float, kind: str, message: str) -> None:
        """The navigator crashed, hung or exited at this frame (a bookmark; the lossless window keeps the
        frames before it)."""
        self.log_event(index, t_s, f"navigator {kind}: {message.splitlines()[0] if message else ''}", "ERROR")
        self._rec.log("/checks/tracking", rr.StateChange(state=["NO_OUTPUT"]))
        if self._lossless is not None:
            self._flush_ring()

    # ---- lossless frames around bookmarks ----------------------------------------------------------------
    def _keep_lossless(self, index, t_s, image, bookmark: str | None, online_error_m: float | None) -> None:
        w = self._lossless
        item = (int(index), float(t_s), image)
        if bookmark is not None:
            self._flush_ring()
            w.after = w.n
        if w.after > 0:
            self._write_lossless(*item)
            w.after -= 1
        if online_error_m is not None and online_error_m > w.worst:
            w.worst = online_error_m
            w.worst_window = list(w.ring) + [item]
            w.worst_after = w.n
        elif w.worst_after > 0:
            w.worst_window.append(item)
            w.worst_after -= 1
        w.ring.append(item)

    def _flush_ring(self) -> None:
        for item in list(self._lossless.ring):
            self._write_lossless(*item)

    def _write_lossless(self, index: int, t_s: float, image: np.ndarray) -> None:
        w = self._lossless
        if index in w.written:
            return
        w.written.add(index)
        bgr = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
        ok, png = cv2.imencode(".png", bgr, [cv2.IMWRITE_PNG_COMPRESSION, 1])
        if ok:
            self.set_frame(index, t_s)
            self._rec.log("/lossless/image", rr.EncodedImage(contents=png.tobytes(), media_type="image/png"))

    # ---- after the run ---------------------------------------------------------------------------------
    def log_aligned(self, frame_index: np.ndarray, t_s: np.ndarray, est_xyz_m: np.ndarray, error_m: np.ndarray,
                    rotation_error_deg: np.ndarray | None = None) -> None:
        """(N,) frame numbers and times of the scored estimates, their (N, 3) aligned world ENU positions,
        (N,) position errors (m) and rotation errors (deg): the error-coloured path and its colour scale
        (static), the position per frame, the error series and the worst frame marked."""
        rec = self._rec
        frame_index = np.asarray(frame_index, dtype=np.int64)
        t_s = np.asarray(t_s, dtype=np.float64)
        est_xyz_m = np.asarray(est_xyz_m, dtype=float)
        error_m = np.asarray(error_m, dtype=float)
        if not len(error_m):
            return
        worst = int(np.argmax(error_m))
        colours = error_colours(error_m, error_m[worst])
        if len(est_xyz_m) > 1:
            segments = np.stack([est_xyz_m[:-1], est_xyz_m[1:]], axis=1)
            rec.log("/world/estimate/trajectory", rr.LineStrips3D(segments, colors=colours[1:], radii=0.6),
                    static=True)
        rec.log("/world/estimate/worst", rr.Points3D([est_xyz_m[worst]], colors=[(255, 0, 255)], radii=3.0,
                                                      labels=[f"worst {error_m[worst]:.1f} m, frame {frame_index[worst]}"]),
                static=True)
        rec.log("/legend/error_scale", rr.Image(error_scale_image(error_m[worst])), static=True)
        times = [rr.TimeColumn("frame", sequence=frame_index), rr.TimeColumn("sim_time", duration=t_s)]
        rec.send_columns("/world/estimate/position", indexes=times,
                         columns=rr.Points3D.columns(positions=est_xyz_m, colors=colours,
                                                     radii=np.full(len(error_m), 1.5, np.float32)))
        rec.send_columns("/metrics/position_m/estimate", indexes=times, columns=rr.Scalars.columns(scalars=error_m))
        if rotation_error_deg is not None:
            rec.send_columns("/metrics/rotation_deg/estimate", indexes=times,
                             columns=rr.Scalars.columns(scalars=np.asarray(rotation_error_deg, dtype=float)))
        self.set_frame(int(frame_index[worst]), float(t_s[worst]))
        rec.log("/metrics/position_m/worst", rr.Scalars(float(error_m[worst])))

    def log_ekf_track(self, frame_index: np.ndarray, t_s: np.ndarray, xyz_m: np.ndarray, error_m: np.ndarray) -> None:
        """The autopilot EKF's fused track: (N,) frames and times, (N, 3) world ENU positions, (N,) position
        errors against the truth, m (the third trajectory of docs/DESIGN: autopilot in the loop)."""
        rec = self._rec
        xyz_m = np.asarray(xyz_m, dtype=float)
        if not len(xyz_m):
            return
        rec.log("/world/ekf/trajectory", rr.LineStrips3D([xyz_m], colors=[EKF_COLOUR], radii=0.5), static=True)
        times = [rr.TimeColumn("frame", sequence=np.asarray(frame_index, dtype=np.int64)),
                 rr.TimeColumn("sim_time", duration=np.asarray(t_s, dtype=np.float64))]
        rec.send_columns("/world/ekf/position", indexes=times, columns=rr.Points3D.columns(positions=xyz_m))
        rec.send_columns("/metrics/position_m/ekf", indexes=times,
                         columns=rr.Scalars.columns(scalars=np.asarray(error_m, dtype=float)))

    def log_link_checks(self, sink_report: dict | None, frame_t_s: np.ndarray) -> None:
        """Each MAVLink check that failed or warned as a lane of its state per sample (from the report's
        ``spans``, or from its first offender on when the check names no rows), and a log row where each
        offending span starts. frame_t_s: (N,) the scheduled frames' times, s (to place the samples)."""
        from harness.report.bookmarks import _nearest_frame

        times = np.asarray(frame_t_s, dtype=float)
        checks = (sink_report or {}).get("checks") or {}
        if not len(times):
            return
        passing = [n for n, c in checks.items() if c.get("status") in ("pass", "skip")]
        self.set_frame(0, float(times[0]))
        if passing:
            self._rec.log("/log/link", rr.TextLog(f"{len(passing)} link checks pass or skip: {', '.join(passing)}",
                                                  level="INFO"))
        for name, c in checks.items():
            status = c.get("status")
            if status not in ("fail", "warn"):
                continue
            path = f"/checks/link/{name}"
            self._rec.log(path, rr.StateConfiguration(values=list(CHECK_COLOURS),
                                                      colors=[list(v) for v in CHECK_COLOURS.values()]), static=True)
            level = "ERROR" if status == "fail" else "WARN"
            spans = c.get("spans")
            if not spans:  # no rows named: from the first offender on, or the whole run for a run-level verdict
                first = c.get("first") or {}
                t = first.get("t_msg_s") if isinstance(first.get("t_msg_s"), (int, float)) else first.get("t_s")
                t = float(t) if isinstance(t, (int, float)) and np.isfinite(t) else float(times[0])
                spans = [[t, float(times[-1]), c.get("count", 0)]]
            if _nearest_frame(times, float(spans[0][0])) > 0:
                self.set_frame(0, float(times[0]))
                self._rec.log(path, rr.StateChange(state=["pass"]))
            for k, (t0, t1, n) in enumerate(spans):
                f0, f1 = _nearest_frame(times, float(t0)), _nearest_frame(times, float(t1))
                self.set_frame(f0, float(times[f0]))
                self._rec.log(path, rr.StateChange(state=[status]))
                if k < MAX_LINK_ROWS_PER_CHECK:
                    self._rec.log("/log/link", rr.TextLog(f"mavlink.{name} {status.upper()} ({n} samples to frame "
                                                          f"{f1}): {c.get('summary', '')}", level=level))
                if f1 + 1 < len(times):
                    self.set_frame(f1 + 1, float(times[f1 + 1]))
                    self._rec.log(path, rr.StateChange(state=["pass"]))

    def log_gate(self, gate: dict, index: int, t_s: float) -> None:
        """The gate's outcome (GateResult.to_dict()) on /log/gate at the run's last frame: the verdict, then
        every criterion and check that did not pass."""
        self.set_frame(index, t_s)
        verdict = "PASSED" if gate.get("passed") else "FAILED"
        crit = gate.get("criteria") or []
        self._rec.log("/log/gate", rr.TextLog(f"gate {verdict}: {gate.get('n_pass', 0)} pass, {gate.get('n_fail', 0)} "
                                              f"fail, {gate.get('n_missing', 0)} missing, {gate.get('n_waived', 0)} "
                                              "waived", level="INFO" if gate.get("passed") else "ERROR"))
        for c in crit:
            if c.get("verdict") != "pass":
                level = "WARN" if c.get("verdict") == "waived" else "ERROR"
                self._rec.log("/log/gate", rr.TextLog(f"{c.get('verdict')}: {c.get('name')}: {c.get('reason')}",
                                                      level=level))

    def log_bookmarks(self, bookmarks) -> None:
        """One /bookmarks row per bookmark (harness.report.bookmarks.Bookmark), at its frame."""
        for b in bookmarks:
            self.set_frame(b.frame, b.t_s)
            self._rec.log("/bookmarks", rr.TextLog(f"[{b.kind}] frame {b.frame}: {b.label}", level=b.level))

    def log_ahrs_errors(self, frame_index: np.ndarray, t_s: np.ndarray, error_deg: np.ndarray) -> None:
        """(N,) frame numbers and exposure middles, (N, 3) the roll, pitch, yaw error of the AHRS attitude
        each frame was given, degrees: /metrics/rotation_deg/ahrs_{roll,pitch,yaw}, beside the estimate's
        rotation error."""
        if not len(frame_index):
            return
        indexes = [rr.TimeColumn("frame", sequence=np.asarray(frame_index, dtype=np.int64)),
                   rr.TimeColumn("sim_time", duration=np.asarray(t_s, dtype=np.float64))]
        for i, axis in enumerate(("roll", "pitch", "yaw")):
            self._rec.send_columns(f"/metrics/rotation_deg/ahrs_{axis}", indexes=indexes,
                                   columns=rr.Scalars.columns(scalars=np.asarray(error_deg, dtype=np.float64)[:, i]))

    def close(self) -> None:
        """Write what is still pending (the encoder's last samples, the lossless window around the worst
        online error) and close the file."""
        if self._encoder is not None:
            for s in self._encoder.flush():
                if s.index in self._frame_t:
                    self.set_frame(s.index, self._frame_t[s.index])
                    self._rec.log("/world/drone/camera/image",
                                  rr.VideoStream.from_fields(sample=s.data, is_keyframe=s.keyframe))
                    self.video_bytes += len(s.data)
        if self._lossless is not None:
            for item in self._lossless.worst_window:
                self._write_lossless(*item)
        self._rec.flush()
        self._rec.disconnect()
        optimize_rrd(self.path)


def optimize_rrd(path: Path) -> bool:
    """Compact the file's chunks with rerun's own ``rerun rrd optimize`` (the wheel's CLI), in place: streamed
    as the run went, the file holds one small chunk per entity and frame, each with its schema (18 MB for the
    demo's 557 frames); compacted, 6.3 MB, the same rows (docs/recording.md). True when done; on any failure
    the streamed file stays as it is (whole and readable, only larger)."""
    import os
    import subprocess

    from harness.report.viewer import rerun_executable

    tmp = path.with_name(path.name + ".optimized")
    try:
        proc = subprocess.run([rerun_executable(), "rrd", "optimize", str(path), "-o", str(tmp)],
                              capture_output=True, timeout=600)
        if proc.returncode != 0 or not tmp.is_file() or tmp.stat().st_size == 0:
            tmp.unlink(missing_ok=True)
            return False
        os.replace(tmp, path)
        return True
    except (OSError, subprocess.TimeoutExpired):
        tmp.unlink(missing_ok=True)
        return False
