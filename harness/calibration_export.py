"""The camera's calibration in the files other VO/SLAM tools read, written from one CameraCalibration
(the one the navigator receives, so every tool sees the same camera):

- ORB-SLAM3 settings YAML, format v1.0 (keys as src/Settings.cc reads them; "PinHole" with Brown-Conrady
  k1 k2 p1 p2 [k3], or "KannalaBrandt8"), with the paper's ORB settings and, given an IMU, its noise and
  IMU.T_b_c1 for the inertial examples;
- Kalibr camchain YAML (pinhole-radtan or pinhole-equidistant, T_cam_imu) and Kalibr imu YAML;
- OpenCV YAML (cv::FileStorage: camera_matrix, distortion_coefficients, image size, mount).

The IMU is the body: at the body origin, axes body FRD; so IMU.T_b_c1 = body_from_cam and Kalibr's
T_cam_imu = cam_from_body.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import yaml

from harness.geometry import se3_inverse
from harness.sensors import ImuSection
from nav_under_test.interface import CameraCalibration
from nav_under_test.orb_features import OrbSettings  # the paper's 2000 / 1.15 / 8 / FAST 15,7, shared with the VO


def _num(value: float) -> str:
    """A float as ORB-SLAM3 / OpenCV read it back exactly (repr keeps 17 significant digits)."""
    text = repr(float(value))
    return text if ("." in text or "e" in text or "n" in text) else text + ".0"


def _opencv_matrix(name: str, matrix: np.ndarray, dt: str = "f") -> list[str]:
    rows, cols = matrix.shape
    data = ", ".join(_num(v) for v in matrix.ravel())
    return [f"{name}: !!opencv-matrix", f"   rows: {rows}", f"   cols: {cols}", f"   dt: {dt}", f"   data: [{data}]"]


def orbslam3_settings(calibration: CameraCalibration, *, imu: ImuSection | None = None, rgb: bool = False,
                      orb: OrbSettings = OrbSettings()) -> str:
    """ORB-SLAM3 v1.0 settings text for a monocular (imu None) or monocular-inertial camera.
    rgb: Camera.RGB, the channel order of colour images as the examples load them (cv::imread gives BGR: 0)."""
    c = calibration
    model = c.distortion_model
    lines = ["%YAML:1.0", "", "# Written by vo-harness (harness/calibration_export.py) from the scenario's camera model.",
             "File.version: \"1.0\"", ""]
    if model == "kannala_brandt":
        lines.append('Camera.type: "KannalaBrandt8"')
    elif model in ("none", "brown_conrady"):
        lines.append('Camera.type: "PinHole"')
    else:
        raise ValueError(f"ORB-SLAM3 has no camera model for distortion {model!r}")
    lines += [f"Camera1.fx: {_num(c.fx_px)}", f"Camera1.fy: {_num(c.fy_px)}",
              f"Camera1.cx: {_num(c.cx_px)}", f"Camera1.cy: {_num(c.cy_px)}"]
    if model == "brown_conrady":
        k1, k2, p1, p2, k3 = c.distortion
        lines += [f"Camera1.k1: {_num(k1)}", f"Camera1.k2: {_num(k2)}", f"Camera1.p1: {_num(p1)}",
                  f"Camera1.p2: {_num(p2)}"]
        if k3 != 0.0:
            lines.append(f"Camera1.k3: {_num(k3)}")
    elif model == "kannala_brandt":
        lines += [f"Camera1.k{i + 1}: {_num(v)}" for i, v in enumerate(c.distortion)]
    lines += ["", f"Camera.width: {int(c.width_px)}", f"Camera.height: {int(c.height_px)}",
              f"Camera.fps: {int(round(c.fps))}", f"Camera.RGB: {1 if rgb else 0}", ""]
    if imu is not None:
        lines += ["# IMU = body frame (FRD); T_b_c1 = body_from_cam"]
        lines += _opencv_matrix("IMU.T_b_c1", np.asarray(c.body_from_cam, dtype=float))
        lines += [f"IMU.NoiseGyro: {_num(imu.gyroscope_noise_density)}",
                  f"IMU.NoiseAcc: {_num(imu.accelerometer_noise_density)}",
                  f"IMU.GyroWalk: {_num(imu.gyroscope_random_walk)}",
                  f"IMU.AccWalk: {_num(imu.accelerometer_random_walk)}",
                  f"IMU.Frequency: {_num(imu.rate_hz)}", "IMU.InsertKFsWhenLost: 0", ""]
    lines += [f"ORBextractor.nFeatures: {int(orb.n_features)}", f"ORBextractor.scaleFactor: {_num(orb.scale_factor)}",
              f"ORBextractor.nLevels: {int(orb.n_levels)}", f"ORBextractor.iniThFAST: {int(orb.ini_th_fast)}",
              f"ORBextractor.minThFAST: {int(orb.min_th_fast)}", ""]
    # Viewer keys: required when the examples run with the viewer on (mono_euroc does); EuRoC values.
    viewer = {"KeyFrameSize": 0.05, "KeyFrameLineWidth": 1.0, "GraphLineWidth": 0.9, "PointSize": 2.0,
              "CameraSize": 0.08, "CameraLineWidth": 3.0, "ViewpointX": 0.0, "ViewpointY": -0.7,
              "ViewpointZ": -1.8, "ViewpointF": 500.0}
    lines += [f"Viewer.{k}: {_num(v)}" for k, v in viewer.items()]
    return "\n".join(lines) + "\n"


def kalibr_camchain(calibration: CameraCalibration, *, rostopic: str = "/cam0/image_raw") -> str:
    """Kalibr camchain YAML of the one camera (cam0), T_cam_imu = cam_from_body."""
    c = calibration
    if c.distortion_model == "kannala_brandt":
        model, coefficients = "equidistant", list(c.distortion)
    elif c.distortion_model == "brown_conrady":
        k1, k2, p1, p2, k3 = c.distortion
        if k3 != 0.0:
            raise ValueError(f"Kalibr's radtan model has no k3; this camera has k3 = {k3}")
        model, coefficients = "radtan", [k1, k2, p1, p2]
    else:
        model, coefficients = "radtan", [0.0, 0.0, 0.0, 0.0]
    cam_from_imu = se3_inverse(np.asarray(c.body_from_cam, dtype=float))
    cam0 = {
        "camera_model": "pinhole",
        "intrinsics": [float(c.fx_px), float(c.fy_px), float(c.cx_px), float(c.cy_px)],
        "distortion_model": model,
        "distortion_coeffs": [float(v) for v in coefficients],
        "resolution": [int(c.width_px), int(c.height_px)],
        "T_cam_imu": [[float(v) + 0.0 for v in row] for row in cam_from_imu],  # + 0.0: no "-0.0"
        "timeshift_cam_imu": 0.0,
        "cam_overlaps": [],
        "rostopic": rostopic,
    }
    header = "# Written by vo-harness from the scenario's camera model. IMU = body frame (FRD).\n"
    return header + yaml.safe_dump({"cam0": cam0}, sort_keys=False, default_flow_style=None)


def kalibr_imu(imu: ImuSection, *, rostopic: str = "/imu0") -> str:
    """Kalibr IMU YAML (continuous-time noise densities and random walks, update rate)."""
    data = {
        "accelerometer_noise_density": float(imu.accelerometer_noise_density),
        "accelerometer_random_walk": float(imu.accelerometer_random_walk),
        "gyroscope_noise_density": float(imu.gyroscope_noise_density),
        "gyroscope_random_walk": float(imu.gyroscope_random_walk),
        "rostopic": rostopic,
        "update_rate": float(imu.rate_hz),
    }
    return "# Written by vo-harness from the scenario's sensors.\n" + yaml.safe_dump(data, sort_keys=False)


def opencv_calibration(calibration: CameraCalibration) -> str:
    """OpenCV FileStorage YAML, written by cv2.FileStorage itself: image_width, image_height,
    camera_matrix (3x3), distortion_model, distortion_coefficients (1xN, OpenCV order), fps,
    line_time_s, body_from_cam (4x4)."""
    c = calibration
    fs = cv2.FileStorage("calibration.yaml", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY)
    fs.write("image_width", int(c.width_px))
    fs.write("image_height", int(c.height_px))
    fs.write("camera_matrix", np.asarray(c.K, dtype=np.float64))
    fs.write("distortion_model", str(c.distortion_model))
    coefficients = np.asarray(c.distortion if c.distortion else (), dtype=np.float64).reshape(1, -1)
    fs.write("distortion_coefficients", coefficients if coefficients.size else np.zeros((1, 0)))
    fs.write("fps", float(c.fps))
    fs.write("line_time_s", float(c.line_time_s))
    fs.write("body_from_cam", np.asarray(c.body_from_cam, dtype=np.float64))
    return fs.releaseAndGetString()


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


@dataclass(frozen=True)
class CalibrationFiles:
    """What write_calibration_files wrote: name -> path, and name -> why a format was left out."""

    paths: dict[str, Path]
    skipped: dict[str, str]


def write_calibration_files(out_dir: str | Path, calibration: CameraCalibration,
                            imu: ImuSection | None = None) -> CalibrationFiles:
    """Write every format into ``out_dir`` (created): orbslam3_mono.yaml, orbslam3_mono_inertial.yaml and
    kalibr_imu.yaml (with an enabled IMU), kalibr_camchain.yaml (unless the lens has a k3 Kalibr cannot
    express), opencv_calibration.yaml. Each file is written to a temporary name, then renamed."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    texts = {"orbslam3_mono.yaml": orbslam3_settings(calibration),
             "opencv_calibration.yaml": opencv_calibration(calibration)}
    skipped = {}
    try:
        texts["kalibr_camchain.yaml"] = kalibr_camchain(calibration)
    except ValueError as exc:
        skipped["kalibr_camchain.yaml"] = str(exc)
    if imu is not None and imu.enabled:
        texts["orbslam3_mono_inertial.yaml"] = orbslam3_settings(calibration, imu=imu)
        texts["kalibr_imu.yaml"] = kalibr_imu(imu)
    paths = {}
    for name, text in texts.items():
        paths[name] = out / name
        _write_atomic(paths[name], text)
    return CalibrationFiles(paths, skipped)
