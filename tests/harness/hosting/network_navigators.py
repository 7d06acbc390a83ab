"""Support for the frame transport tests: a scripted navigator, imported by name ("network_navigators:
ScriptedNavigator") in frame-client child processes (this folder is put on sys.path and the module
allowed as a plug-in by the tests; a NetworkHost hands both to the child: its sys.path and --plugin),
a small calibration and synthetic SimFrames.

It estimates nothing: its pose is the camera moving 1 m/s along its x axis, so the bridge has
something valid to send, and it can be told to be slow, to exit, to be killed, to hang or to raise
at a given frame.
"""

from __future__ import annotations

import hashlib
import os
import signal
import time

import numpy as np
from pydantic import BaseModel, ConfigDict

from harness.frames.source import SimFrame
from nav_under_test.contract.navigator import CameraCalibration, Estimate, Frame, Sensors, TrackingState

SCRIPTED = "network_navigators:ScriptedNavigator"
#: a 32x24 nadir camera at 30 fps
CAL = CameraCalibration(width_px=32, height_px=24, fx_px=30.0, fy_px=30.0, cx_px=16.0, cy_px=12.0, fps=30.0,
                        body_from_cam=np.array([[0.0, -1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0],
                                                [0.0, 0.0, 0.0, 1.0]]))


def sim_frames(n: int, fps: float = 30.0, h: int = 24, w: int = 32):
    """n SimFrames at ``fps`` from t = 0: (h, w, 3) uint8 noise images, level attitude, 40 m baro,
    two (zero) IMU samples per frame; truth poses identity."""
    rng = np.random.default_rng(0)
    for i in range(n):
        t = i / fps
        frame = Frame(index=i, t_s=t, image=rng.integers(0, 255, (h, w, 3), dtype=np.uint8), key=f"{i:06d}.png")
        sensors = Sensors(baro_alt_m=40.0, attitude_ned_from_body=np.eye(3),
                          imu=np.column_stack([np.full(2, t), np.zeros((2, 6))]))
        yield SimFrame(frame, t, np.eye(4), np.eye(4), sensors, 0.0)


def image_digest(image: np.ndarray) -> str:
    """SHA-256 of an image's bytes, row-major."""
    return hashlib.sha256(np.ascontiguousarray(image).tobytes()).hexdigest()


class ScriptedParams(BaseModel):
    """sleep_s: wall time per frame, s. exit_at / kill_at / hang_at / raise_at: the frame index at which
    it calls os._exit(exit_code), is killed by SIGKILL, sleeps for an hour, or raises RuntimeError.
    digest: put the SHA-256 of the image it was given (and its shape) in the estimate's info, after
    its sleep (a frame overwritten while it slept would show)."""

    model_config = ConfigDict(extra="forbid")

    sleep_s: float = 0.0
    exit_at: int | None = None
    exit_code: int = 3
    kill_at: int | None = None
    hang_at: int | None = None
    raise_at: int | None = None
    digest: bool = False


class ScriptedNavigator:
    Params = ScriptedParams

    def __init__(self, params: ScriptedParams) -> None:
        self.params = params
        self.calibration: CameraCalibration | None = None
        self.frames: list[int] = []

    def reset(self, calibration: CameraCalibration) -> None:
        self.calibration = calibration

    def process(self, frame: Frame, sensors: Sensors) -> Estimate:
        p, i = self.params, frame.index
        self.frames.append(i)
        if i == p.exit_at:
            os._exit(p.exit_code)
        if i == p.kill_at:
            os.kill(os.getpid(), signal.SIGKILL)
        if i == p.hang_at:
            time.sleep(3600.0)
        if i == p.raise_at:
            raise RuntimeError(f"scripted failure at frame {i}")
        if p.sleep_s > 0:
            time.sleep(p.sleep_s)
        odom_from_cam = np.eye(4)
        odom_from_cam[0, 3] = frame.t_s  # 1 m/s along the camera's x
        info = {"digest": image_digest(frame.image), "shape": list(frame.image.shape)} if p.digest else None
        return Estimate(t_s=frame.t_s, state=TrackingState.OK, odom_from_cam=odom_from_cam,
                        position_cov_m2=np.eye(3) * 0.01, num_tracked=3,
                        keypoints_px=np.array([[1.0, 2.0], [3.0, 4.0], [5.5, 6.5]]), info=info or {})

    def close(self) -> None:
        pass
