"""The seed's random-walk drift model: sigma_inc estimated from a run, sigma * sqrt(N) vs measured."""

import numpy as np
import pytest

from harness.scoring.drift_model import drift_model, incremental_errors


def random_walk_run(n, sigma, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 30.0
    gt = np.c_[np.arange(n) * 0.5, np.zeros(n), 100.0 + np.zeros(n)]
    steps = rng.normal(0.0, sigma / np.sqrt(3.0), size=(n - 1, 3))  # E|e|^2 = sigma^2
    est = gt + np.vstack([np.zeros((1, 3)), np.cumsum(steps, axis=0)])
    return t, gt, est


def test_incremental_errors_hand_computed():
    gt = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]])
    est = np.array([[0.0, 0, 0], [1.1, 0, 0], [2.0, 0.2, 0]])
    assert np.allclose(incremental_errors(gt, est), [[0.1, 0, 0], [-0.1, 0.2, 0]])


def test_sigma_and_sqrt_n_prediction_of_a_random_walk():
    t, gt, est = random_walk_run(20000, sigma=0.016)  # the seed's degraded-terrain 2x baseline
    dm = drift_model(t, gt, est, horizons=(1, 100, 1000))
    assert dm["sigma_inc_m"] == pytest.approx(0.016, rel=0.02)
    assert dm["degradation_factor"] == pytest.approx(2.0, rel=0.02)
    assert dm["frame_rate_hz"] == pytest.approx(30.0)
    assert dm["sigma_inc_m_per_s"] == pytest.approx(0.48, rel=0.02)
    for h in dm["horizons"]:
        assert h["predicted_m"] == pytest.approx(dm["sigma_inc_m"] * np.sqrt(h["steps"]))
        assert h["ratio"] == pytest.approx(1.0, abs=0.15)
    mission = dm["segments"][0]
    assert mission["name"] == "mission" and mission["steps"] == 19999
    assert mission["predicted_baseline_m"] == pytest.approx(0.008 * np.sqrt(19999))


def test_segments_use_their_own_steps_and_sigma():
    t, gt, est = random_walk_run(3000, sigma=0.01)
    est[2000:] = gt[2000:] + (est[2000:] - gt[2000:]) * 1.0 + np.cumsum(
        np.full((1000, 3), 0.02 / np.sqrt(3)), axis=0)  # the last third also drifts steadily
    masks = {"first": np.arange(3000) < 1000, "last": np.arange(3000) >= 2000}
    dm = drift_model(t, gt, est, masks, horizons=())
    rows = {r["name"]: r for r in dm["segments"]}
    assert rows["first"]["steps"] == 999 and rows["last"]["steps"] == 999
    assert rows["last"]["sigma_inc_m"] > rows["first"]["sigma_inc_m"]
    assert rows["last"]["ratio"] > 3 * rows["first"]["ratio"]  # bias shows as measured >> sqrt(N)


def test_white_noise_does_not_accumulate():
    rng = np.random.default_rng(1)
    t = np.arange(5000) / 30.0
    gt = np.c_[np.arange(5000) * 0.5, np.zeros(5000), np.zeros(5000)]
    est = gt + rng.normal(0, 0.05, gt.shape)
    dm = drift_model(t, gt, est, horizons=(1000,))
    assert dm["horizons"][0]["ratio"] < 0.1
    assert dm["horizons"][0]["windows"] == 4000


def test_horizon_longer_than_the_run_is_null():
    t, gt, est = random_walk_run(50, 0.01)
    h = drift_model(t, gt, est, horizons=(100,))["horizons"][0]
    assert h["windows"] == 0 and h["measured_rms_m"] is None and h["ratio"] is None
