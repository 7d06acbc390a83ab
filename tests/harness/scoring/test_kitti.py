"""KITTI-style drift (eq. 11-12), position-only drift and windowed endpoint drift (eq. 13)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from harness.scoring.kitti import kitti_drift, windowed_drift, windows
from harness.scoring.rpe import accumulated_distances


def straight(n=301):
    xyz = np.c_[np.arange(n) * 1.0, np.zeros(n), np.zeros(n)]
    return xyz, np.tile(np.eye(3), (n, 1, 1))


def test_window_ends_at_the_first_pose_past_the_length():
    xyz, _ = straight()
    i, j = windows(accumulated_distances(xyz), 50.0, step=10)
    assert i[0] == 0 and j[0] == 51  # strictly more than 50 m: the devkit's rule
    assert i.tolist() == list(range(0, 250, 10))  # the last start whose window fits: 240


def test_kitti_translation_of_a_1pct_scale_error():
    gt, rot = straight()
    est = gt * 1.01
    rows, pooled = kitti_drift(gt, rot, est, rot, lengths_m=(50.0, 100.0), step=10)
    r50 = rows[0]
    assert r50["n"] == 25
    # each window spans 51 m, the error 0.51 m, divided by the nominal 50 m (pitfall 2)
    assert r50["trans_pct"] == pytest.approx(0.51 / 50 * 100)
    assert r50["pos_only_pct"] == pytest.approx(0.51 / 50 * 100)
    assert r50["rot_deg_per_100m"] == pytest.approx(0.0, abs=1e-9)
    assert rows[1]["trans_pct"] == pytest.approx(1.01 / 100 * 100)
    assert pooled["n"] == rows[0]["n"] + rows[1]["n"]


def test_kitti_rotation_drift_hand_built():
    gt, rot = straight()
    a = np.radians(0.01)  # the estimate's heading drifts 0.01 deg per metre, positions exact
    est_rot = Rotation.from_euler("z", (np.arange(len(gt)) * a)[:, None]).as_matrix()
    rows, _ = kitti_drift(gt, rot, gt, est_rot, lengths_m=(50.0,), step=10)
    r = rows[0]
    assert r["rot_deg_per_100m"] == pytest.approx(np.degrees(51 * a) / 50 * 100, rel=1e-9)
    # translation: the 51 m displacement seen in the estimate's start frame, rotated by -i*a
    starts = np.arange(0, 250, 10)
    want = np.mean(51 * 2 * np.sin(starts * a / 2) / 50 * 100)
    assert r["trans_pct"] == pytest.approx(want, rel=1e-9)
    assert r["pos_only_pct"] == pytest.approx(0.0, abs=1e-12)  # world-frame displacements agree


def test_lengths_longer_than_the_path_are_null():
    gt, rot = straight(20)
    rows, pooled = kitti_drift(gt, rot, gt, rot, lengths_m=(1000.0,))
    assert rows[0] == {"length_m": 1000.0, "n": 0, "trans_pct": None, "rot_deg_per_100m": None, "pos_only_pct": None}
    assert pooled["n"] == 0 and pooled["trans_pct"] is None


def test_windowed_drift_eq13_components():
    gt, _ = straight()
    est = gt.copy()
    est[:, 0] *= 1.01       # 1 % along-track
    est[:, 2] += 0.002 * gt[:, 0]  # 0.2 % climb error
    rows = windowed_drift(gt, est, lengths_m=(50.0,), stride=1)
    r = rows[0]
    assert r["n"] == 250
    assert r["mean_xy_m"] == pytest.approx(0.51)
    assert r["mean_z_m"] == pytest.approx(0.102)
    assert r["mean_3d_m"] == pytest.approx(np.hypot(0.51, 0.102))
    assert r["max_3d_m"] == pytest.approx(r["mean_3d_m"]) and r["rmse_3d_m"] == pytest.approx(r["mean_3d_m"])


def test_bad_window_arguments():
    with pytest.raises(ValueError, match="step must be >= 1"):
        windows(np.arange(5.0), 1.0, step=0)
    with pytest.raises(ValueError, match="length must be > 0"):
        windows(np.arange(5.0), 0.0)
