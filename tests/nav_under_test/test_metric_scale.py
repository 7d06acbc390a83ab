"""Barometric metric scale for monocular SLAM (nav_under_test/metric_scale.py): pure numerics."""

from __future__ import annotations

import numpy as np
import pytest

from nav_under_test.metric_scale import BaroScale, MetricOdometry

#: a nadir camera in a level body: cam x = body y, cam y = -body x, cam z = body z (down)
BODY_FROM_CAM = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def _slam_world(scale_m_per_unit: float, rotation: np.ndarray):
    """A SLAM frame: slam = rotation @ world_ned / scale (its own axes and units)."""
    return lambda p_ned: rotation @ np.asarray(p_ned, float) / scale_m_per_unit


def _run(true_scale: float, alt_m: np.ndarray, ground_m: np.ndarray, baro_bias_m: float = 0.0, noise: float = 0.0):
    """Fly north at 20 m/s at heights alt_m (above the take-off ground, m) over ground heights ground_m
    (relative to the take-off ground); returns the last estimate."""
    rng = np.random.default_rng(1)
    a = np.radians(30.0)
    rot = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    to_slam = _slam_world(true_scale, rot)
    est = BaroScale(window_s=30.0, sigma_baro_m=0.3, agl_sigma_m=15.0)
    ned_from_cam = BODY_FROM_CAM  # level body, heading north: ned_from_body = I
    out = None
    for i, (alt, ground) in enumerate(zip(alt_m, ground_m)):
        t = i / 30.0
        centre_ned = np.array([20.0 * t, 0.0, -alt])
        pose = np.eye(4)
        pose[:3, :3] = rot @ ned_from_cam
        pose[:3, 3] = to_slam(centre_ned)
        pts_ned = np.column_stack([centre_ned[0] + rng.uniform(-50, 50, 200), rng.uniform(-40, 40, 200),
                                   np.full(200, -ground)])
        points = np.array([to_slam(p) for p in pts_ned])
        out = est.update(t, pose, ned_from_cam, alt + baro_bias_m + noise * rng.standard_normal(), points)
    return out


def test_level_flight_takes_the_scale_from_the_height_above_the_points():
    n = 300
    out = _run(120.0, np.full(n, 120.0), np.zeros(n))
    assert out.scale_m_per_unit == pytest.approx(120.0, rel=1e-6)
    assert out.vertical_range_m == 0.0


def test_a_descent_fixes_the_scale_even_when_the_ground_is_not_the_take_off_height():
    n = 600
    alt = np.linspace(200.0, 150.0, n)  # a 50 m descent over 20 s
    ground = np.full(n, 30.0)           # the ground below lies 30 m above the take-off point
    level = _run(2.0, np.full(n, 200.0), ground)  # level: "baro = AGL" is 30 m wrong -> ~18 % error
    descent = _run(2.0, alt, ground, noise=0.3)
    assert abs(level.scale_m_per_unit / 2.0 - 1.0) > 0.1
    assert descent.scale_m_per_unit == pytest.approx(2.0, rel=0.01)
    assert descent.sigma < level.sigma


def test_metric_odometry_integrates_scaled_increments():
    odo = MetricOdometry()
    pose = np.eye(4)
    out = []
    for i, s in enumerate([10.0, 10.0, 12.0]):
        pose = pose.copy()
        pose[0, 3] = float(i)
        out.append(odo.update(pose, s)[0, 3])
    # the scale change at the third step scales only that step's increment
    assert out == pytest.approx([0.0, 10.0, 22.0])
    odo.reset()
    assert odo.update(pose, 5.0)[0, 3] == pytest.approx(10.0)
