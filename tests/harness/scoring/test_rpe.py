"""evo-compatible RPE windows and errors, against hand-built cases and evo's own loops."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from harness.scoring.rpe import accumulated_distances, pairs_by_frames, pairs_by_path, relative_errors, rpe_pairs


def evo_all_pairs(xyz, delta, tol):
    """evo 1.38.1 filter_pairs_by_path(all_pairs=True), transcribed (O(N^2), tests only)."""
    d = accumulated_distances(xyz)
    out = []
    for i in range(d.size - 1):
        here = d[i + 1:] - d[i]
        c = int(np.argmin(np.abs(here - delta)))
        if np.abs(here[c] - delta) > tol:
            continue
        out.append((i, c + i + 1))
    return out


def evo_consecutive(xyz, delta):
    """evo 1.38.1 filter_pairs_by_path(all_pairs=False), transcribed."""
    ids, current = [0], 0.0
    for i in range(1, len(xyz)):
        current += float(np.linalg.norm(xyz[i] - xyz[i - 1]))
        if current >= delta:
            ids.append(i)
            current = 0.0
    return list(zip(ids, ids[1:]))


def test_pairs_by_frames():
    i, j = pairs_by_frames(10, 3)
    assert list(zip(i.tolist(), j.tolist())) == [(0, 3), (3, 6), (6, 9)]
    i, j = pairs_by_frames(10, 3, all_pairs=True)
    assert list(zip(i.tolist(), j.tolist())) == [(k, k + 3) for k in range(7)]
    with pytest.raises(ValueError, match="integer >= 1"):
        pairs_by_frames(10, 0)


def test_window_end_rule_on_1p2m_steps():
    # research pitfall 2: consecutive cuts at the first index >= 10 m (0, 9) = 10.8 m;
    # all pairs take the nearest, (0, 8) = 9.6 m
    xyz = np.c_[np.arange(40) * 1.2, np.zeros(40), np.zeros(40)]
    i, j = pairs_by_path(xyz, 10.0)
    assert (int(i[0]), int(j[0])) == (0, 9) and (int(i[1]), int(j[1])) == (9, 18)
    i, j = pairs_by_path(xyz, 10.0, all_pairs=True)
    assert (int(i[0]), int(j[0])) == (0, 8)


def test_all_pairs_match_evo_including_stationary_ties():
    rng = np.random.default_rng(11)
    steps = rng.uniform(0.0, 1.5, size=(400, 3))
    steps[rng.random(400) < 0.2] = 0.0  # hover: repeated distances, argmin ties
    xyz = np.cumsum(steps, axis=0)
    for delta in (3.0, 10.0, 25.0):
        i, j = pairs_by_path(xyz, delta, rel_tol=0.1, all_pairs=True)
        assert list(zip(i.tolist(), j.tolist())) == evo_all_pairs(xyz, delta, 0.1 * delta)


def test_all_pairs_exact_ties_take_the_first_index_like_argmin():
    # steps of 0, 0.25, 0.5, 0.75 m: distances land exactly 0.25 m either side of delta
    steps = np.random.default_rng(13).integers(0, 4, size=300) * 0.25
    xyz = np.c_[np.cumsum(steps), np.zeros(300), np.zeros(300)]
    for delta, tol in ((1.0, 0.3), (2.125, 0.2), (5.0, 0.0)):
        i, j = pairs_by_path(xyz, delta, rel_tol=tol / delta, all_pairs=True)
        assert list(zip(i.tolist(), j.tolist())) == evo_all_pairs(xyz, delta, tol)


def test_consecutive_pairs_match_evo():
    xyz = np.cumsum(np.random.default_rng(12).uniform(0, 2, size=(500, 3)), axis=0)
    for delta in (1.0, 7.5, 40.0):
        i, j = pairs_by_path(xyz, delta)
        assert list(zip(i.tolist(), j.tolist())) == evo_consecutive(xyz, delta)


def test_pairs_from_reference_measure_the_gt_path():
    gt = np.c_[np.arange(30.0), np.zeros(30), np.zeros(30)]
    est = gt * 2.0  # the estimate travels twice as far
    i_e, j_e = rpe_pairs(gt, est, 10.0, "m", "estimate")
    i_r, j_r = rpe_pairs(gt, est, 10.0, "m", "reference")
    assert int(j_e[0]) == 5 and int(j_r[0]) == 10


def test_relative_errors_hand_built():
    n = 6
    gt = np.c_[np.arange(n) * 1.0, np.zeros(n), np.zeros(n)]
    est = np.c_[np.arange(n) * 1.1, np.zeros(n), np.zeros(n)]
    eye = np.tile(np.eye(3), (n, 1, 1))
    i, j = pairs_by_frames(n, 1)
    t, r = relative_errors(gt, eye, est, eye, i, j)
    assert np.allclose(t, 0.1) and np.allclose(r, 0.0)
    # yaw drifting 1 deg per step, positions exact: rotation error 1 deg per pair
    yaw = Rotation.from_euler("z", np.arange(n)[:, None], degrees=True).as_matrix()
    t, r = relative_errors(gt, eye, gt, yaw, i, j)
    assert np.allclose(r, 1.0)
    # the translation of E: |R_i^T d| - with est heading k deg, the 1 m step is seen rotated by -k deg
    want = [2 * np.sin(np.radians(k) / 2) for k in range(n - 1)]
    assert np.allclose(t, want)


def test_rpe_is_invariant_to_a_rigid_transform_of_the_estimate():
    rng = np.random.default_rng(3)
    gt = np.cumsum(rng.normal(size=(50, 3)), axis=0)
    rot = Rotation.random(50, random_state=5).as_matrix()
    est = gt + rng.normal(0, 0.1, (50, 3))
    est_rot = np.matmul(Rotation.random(50, random_state=6).as_matrix(), rot)
    i, j = pairs_by_frames(50, 2, all_pairs=True)
    t1, r1 = relative_errors(gt, rot, est, est_rot, i, j)
    big = Rotation.from_euler("zyx", [50, 20, 10], degrees=True).as_matrix()
    t2, r2 = relative_errors(gt, rot, est @ big.T + 100.0, np.matmul(big, est_rot), i, j)
    assert np.allclose(t1, t2, atol=1e-9) and np.allclose(r1, r2, atol=1e-9)


def test_bad_rpe_options():
    xyz = np.zeros((3, 3))
    with pytest.raises(ValueError, match="unknown RPE unit 'deg'"):
        rpe_pairs(xyz, xyz, 1, "deg")
    with pytest.raises(ValueError, match="must be > 0"):
        pairs_by_path(xyz, 0.0)
