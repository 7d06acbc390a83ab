"""Barometric metric scale for monocular SLAM (nav_under_test/metric_scale.py): the filter on synthetic
observations (a SLAM frame with its own axes and units, a noisy barometer, an AHRS with a tilt error,
map points on the ground), and the metric odometry."""

from __future__ import annotations

import numpy as np
import pytest

from nav_under_test.metric_scale import BaroScale, MetricOdometry

#: a nadir camera in a level body: cam x = body y, cam y = -body x, cam z = body z (down)
BODY_FROM_CAM = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
#: the SLAM world's axes: NED turned 30 deg about down
_A = np.radians(30.0)
SLAM_FROM_NED = np.array([[np.cos(_A), -np.sin(_A), 0.0], [np.sin(_A), np.cos(_A), 0.0], [0.0, 0.0, 1.0]])


def _rot_x(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot_z(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def fly(filt: BaroScale, true_scale: float, alt_m, ground_m=0.0, *, seed: int = 1, baro_noise_m: float = 0.15,
        pitch_error_deg: float = 0.0, roll_error_deg: float = 0.0, turn_dps: float = 0.0, speed_mps: float = 20.0, points: bool = True,
        fps: float = 30.0, t0_s: float = 0.0):
    """Fly at heights alt_m (m above the take-off ground, one per frame) over a ground ground_m above
    the take-off ground, at speed_mps, heading north and turning at turn_dps, camera straight down; feed
    each frame to ``filt``. SLAM world = SLAM_FROM_NED @ ned / true_scale. The AHRS reports the
    attitude with pitch and roll errors (pitch_error_deg: constant or one per frame; roll_error_deg); the barometer has white noise
    baro_noise_m. Returns the (N,) scales and (N,) sigmas (nan before the filter starts)."""
    rng = np.random.default_rng(seed)
    alt_m = np.asarray(alt_m, dtype=float)
    ground_m = np.broadcast_to(np.asarray(ground_m, dtype=float), alt_m.shape)
    pitch_deg = np.broadcast_to(np.asarray(pitch_error_deg, dtype=float), alt_m.shape)
    scales, sigmas = np.full(len(alt_m), np.nan), np.full(len(alt_m), np.nan)
    north = east = 0.0
    for i, (alt, ground) in enumerate(zip(alt_m, ground_m)):
        t = t0_s + i / fps
        heading = np.radians(turn_dps) * (t - t0_s)
        ned_from_body = _rot_z(heading)
        ned_from_cam = ned_from_body @ BODY_FROM_CAM
        centre_ned = np.array([north, east, -alt])
        pose = np.eye(4)
        pose[:3, :3] = SLAM_FROM_NED @ ned_from_cam
        pose[:3, 3] = SLAM_FROM_NED @ centre_ned / true_scale
        pts = None
        if points:
            pts_ned = np.column_stack([north + rng.uniform(-60, 60, 200), east + rng.uniform(-45, 45, 200),
                                       np.full(200, -ground)])
            pts = pts_ned @ SLAM_FROM_NED.T / true_scale
        # the AHRS: roll and pitch errors about the body's forward and right axes
        ahrs_ned_from_body = ned_from_body @ _rot_y(np.radians(pitch_deg[i])) @ _rot_x(np.radians(roll_error_deg))
        ahrs_ned_from_cam = ahrs_ned_from_body @ BODY_FROM_CAM
        est = filt.update(t, pose, ahrs_ned_from_cam, alt + baro_noise_m * rng.standard_normal(), pts)
        if est.scale_m_per_unit is not None:
            scales[i], sigmas[i] = est.scale_m_per_unit, est.sigma
        north += speed_mps / fps * np.cos(heading)
        east += speed_mps / fps * np.sin(heading)
    return scales, sigmas


def _rot_y(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def test_a_descent_converges_on_the_scale_though_the_ground_seen_is_not_at_take_off_height():
    """20 s down from 200 to 150 m in a 6 deg/s turn over ground 30 m above the take-off point
    (observation B alone would be ~18 % off): the filter converges on the scale, within its own sigma,
    and the sigma shrinks."""
    n = 600
    scales, sigmas = fly(BaroScale(), 2.0, np.linspace(200.0, 150.0, n), 30.0, turn_dps=6.0)
    assert abs(scales[0] / 2.0 - 1.0) > 0.1                  # the start: height above the points only
    assert scales[-1] == pytest.approx(2.0, rel=0.01)
    assert abs(scales[-1] - 2.0) < 2.0 * sigmas[-1]
    assert sigmas[-1] < 0.3 * sigmas[0]


def test_the_sigma_is_the_error_it_makes_over_noise_realisations():
    """40 realisations of a 5 s straight descent, each with its own barometer noise and AHRS tilt drawn
    from the sigmas the filter is told (0.15 m, 0.3 deg): the errors are centred on the truth and
    their spread agrees with the sigma the filter reports (normalised errors of unit spread), at 1 s
    and at 5 s."""
    z = {30: [], 149: []}
    tilts = np.random.default_rng(0).normal(0.0, 0.3, (40, 2))
    for seed, (pitch, roll) in enumerate(tilts):
        scales, sigmas = fly(BaroScale(ahrs_tilt_sigma_deg=0.3), 120.0, np.linspace(130.0, 117.5, 150), 0.0, seed=seed,
                             pitch_error_deg=pitch, roll_error_deg=roll)
        for k, values in z.items():
            values.append((scales[k] - 120.0) / sigmas[k])
    for k, values in z.items():
        values = np.asarray(values)
        assert abs(values.mean()) < 0.6, (k, values.mean())
        assert 0.5 < values.std() < 1.5, (k, values.std())


def test_an_ahrs_tilt_widens_the_sigma_of_a_straight_descent_to_cover_the_error_it_makes():
    """A 0.3 deg pitch error in a straight descent at 20 m/s, 2.5 m/s down leaks the horizontal motion
    into the height along "up" (~ 8 x 0.3 deg = 4 % of scale). The filter with the AHRS's noise keeps that
    error inside its sigma; a filter told the AHRS is perfect is confidently wrong."""
    alt = np.linspace(130.0, 120.0, 120)
    honest, honest_sigma = fly(BaroScale(ahrs_tilt_sigma_deg=0.3), 120.0, alt, 8.0, pitch_error_deg=0.3, baro_noise_m=0.0)
    blind, blind_sigma = fly(BaroScale(ahrs_tilt_sigma_deg=1e-4), 120.0, alt, 8.0, pitch_error_deg=0.3, baro_noise_m=0.0)
    assert abs(blind[-1] / 120.0 - 1.0) > 0.02
    assert abs(blind[-1] - 120.0) > 3.0 * blind_sigma[-1]      # overconfident without the AHRS's noise
    assert abs(honest[-1] - 120.0) < 2.0 * honest_sigma[-1]
    assert honest_sigma[-1] > 3.0 * blind_sigma[-1]


def test_a_turn_separates_the_ahrs_tilt_from_the_scale():
    """The same tilt in a descending 6 deg/s turn: the horizontal motion turns under the tilt, which
    becomes observable, and the scale comes out better than in the straight descent."""
    alt = np.linspace(200.0, 150.0, 600)
    straight, _ = fly(BaroScale(ahrs_tilt_sigma_deg=0.3), 2.0, alt, 0.0, pitch_error_deg=0.3)
    turning, _ = fly(BaroScale(ahrs_tilt_sigma_deg=0.3), 2.0, alt, 0.0, pitch_error_deg=0.3, turn_dps=18.0)
    assert abs(turning[-1] / 2.0 - 1.0) < 0.5 * abs(straight[-1] / 2.0 - 1.0)
    assert turning[-1] == pytest.approx(2.0, rel=0.005)


def test_the_ahrs_readings_of_a_long_flight_average_its_tilt_down():
    """100 s of a straight descent with an AHRS whose tilt error is drawn afresh every 20 s (two
    correlation times of the default AHRS): the filter's one AHRS observation per 20 s averages the
    tilt down, so its sigma ends well below that of a filter that never looks (an AHRS correlated
    for ever), and the error stays inside it."""
    n = 3000
    alt = np.linspace(300.0, 50.0, n)
    blocks = np.random.default_rng(5).normal(0.0, 0.3, n // 600 + 1)
    pitch = blocks[np.arange(n) // 600]
    looks, looks_sigma = fly(BaroScale(), 2.0, alt, 0.0, pitch_error_deg=pitch, points=False)
    _, never_sigma = fly(BaroScale(ahrs_correlation_time_s=1e6), 2.0, alt, 0.0, pitch_error_deg=pitch,
                         points=False)
    assert looks_sigma[-1] < 0.7 * never_sigma[-1]
    assert abs(looks[-1] - 2.0) < 2.0 * looks_sigma[-1]


def test_level_flight_takes_the_scale_from_the_height_above_the_points_alone():
    """Level at 120 m: (A) has no vertical motion to read; (B) gives the scale, with the sigma of
    "AGL = baro altitude" (agl_sigma_m / altitude ~ 12 %), biased by the ground seen."""
    n = 300
    flat, flat_sigma = fly(BaroScale(), 120.0, np.full(n, 120.0), 0.0)
    assert flat[-1] == pytest.approx(120.0, rel=0.01)
    assert flat_sigma[-1] / 120.0 == pytest.approx(15.0 / 120.0, rel=0.3)
    raised, _ = fly(BaroScale(), 120.0, np.full(n, 120.0), 12.0)  # the ground seen 12 m above take-off
    assert raised[-1] == pytest.approx(120.0 * 120.0 / 108.0, rel=0.02)


def test_without_map_points_it_waits_for_the_barometer_to_see_a_climb_or_descent():
    """An external pipeline's trajectory (no points): level flight never gives a scale; a descent gives
    one once the altitude has changed by min_vertical_range_m, and it converges."""
    level, _ = fly(BaroScale(), 2.0, np.full(300, 120.0), points=False)
    assert np.isnan(level).all()
    alt = np.linspace(200.0, 150.0, 600)     # 2.5 m/s down: 3 m after 1.2 s
    scales, _ = fly(BaroScale(), 2.0, alt, points=False)
    first = int(np.argmax(np.isfinite(scales)))
    assert 200.0 - alt[first] == pytest.approx(3.0, abs=1.0)
    assert scales[-1] == pytest.approx(2.0, rel=0.01)


def test_a_reset_starts_afresh_for_a_new_map():
    """A map with one scale, reset, a new map with another: after the reset the estimate is exactly a
    fresh filter's, nothing of the old map carried over."""
    alt = np.linspace(200.0, 150.0, 300)
    used = BaroScale()
    fly(used, 2.0, alt, 0.0, seed=3)
    used.reset()
    assert used.estimate.scale_m_per_unit is None and used.up_slam is None
    after, after_sigma = fly(used, 5.0, alt, 0.0, seed=4, t0_s=10.0)
    fresh, fresh_sigma = fly(BaroScale(), 5.0, alt, 0.0, seed=4, t0_s=10.0)
    np.testing.assert_allclose(after, fresh, rtol=1e-12)
    np.testing.assert_allclose(after_sigma, fresh_sigma, rtol=1e-12)
    assert after[-1] == pytest.approx(5.0, rel=0.01)


def test_a_slowly_drifting_slam_scale_is_followed():
    """The SLAM's own scale drifts from 2.0 to 2.2 m per unit over 60 s of a steady descent (its units
    shrink: the increments of the SLAM path are the metric ones over the local scale): the filter, with
    its random walk, follows, and a frozen filter (no process noise) does not."""
    n, fps = 1800, 30.0
    t = np.arange(n) / fps
    alt = 300.0 - 2.5 * t
    local = 2.0 + 0.2 * t / t[-1]
    filters = {"walk": BaroScale(scale_drift_per_sqrt_s=0.005), "frozen": BaroScale(scale_drift_per_sqrt_s=0.0)}
    out = {}
    for name, filt in filters.items():
        rng = np.random.default_rng(7)
        c = np.zeros(3)
        prev = np.array([0.0, 0.0, -alt[0]])
        for i in range(n):
            ned = np.array([20.0 * t[i], 0.0, -alt[i]])
            c = c + SLAM_FROM_NED @ (ned - prev) / local[i]
            prev = ned
            pose = np.eye(4)
            pose[:3, :3] = SLAM_FROM_NED @ BODY_FROM_CAM
            pose[:3, 3] = c
            est = filt.update(t[i], pose, BODY_FROM_CAM, alt[i] + 0.15 * rng.standard_normal(), None)
        out[name] = est.scale_m_per_unit
    assert out["walk"] == pytest.approx(2.2, rel=0.02)
    assert abs(out["frozen"] - 2.2) > 2.0 * abs(out["walk"] - 2.2)


def test_bad_noise_figures_are_refused():
    with pytest.raises(ValueError, match="sigma_baro_m must be > 0"):
        BaroScale(sigma_baro_m=0.0)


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


def test_the_ground_height_scale_follows_a_map_that_drifts_and_says_how_sure_it_is():
    """A map metric at initialisation whose scale then drifts 8 % (the reference VO over boreal forest):
    each keyframe's fitted ground (map metres, with a seeded 3 m error of the ground seen) against the
    barometric height brings s to the truth within its own 2 sigma, and a reset starts at 1 again."""
    from nav_under_test.metric_scale import GroundHeightScale

    rng = np.random.default_rng(4)
    est = GroundHeightScale(ground_sigma_m=3.0, scale_drift_per_sqrt_s=0.01)
    assert est.estimate == (1.0, pytest.approx(0.1))
    true_s = 1.0 / 1.08                       # map metres 8 % too long: true metres per map metre
    for k in range(60):                       # a keyframe every 0.15 s over 9 s
        baro = 120.0 + rng.normal(0.0, 0.15)
        ground_map = (120.0 + rng.normal(0.0, 3.0)) / true_s
        est.update(0.15 * k, baro, ground_map, roughness_map_m=1.0)
    s, sigma = est.estimate
    assert abs(s - true_s) < 2.0 * sigma and sigma < 0.02 and est.updates == 60
    # what the covariance is sent: never below the ground's own error over its height (a bias of the
    # ground seen is the same at every keyframe, which the filter's sigma takes as independent)
    assert est.sigma_with_bias == pytest.approx(3.0 / ground_map) and est.sigma_with_bias > sigma
    est.predict(100.0)                        # no keyframe for 91 s: the random walk widens it
    assert est.estimate[1] > sigma
    est.update(101.0, 0.5, 100.0, 1.0)        # on the ground: no height to compare, no update
    assert est.updates == 60
    est.reset()
    assert est.estimate == (1.0, pytest.approx(0.1)) and est.updates == 0
    with pytest.raises(ValueError):
        GroundHeightScale(ground_sigma_m=0.0)
