"""Drift over path lengths on the ground-truth path: KITTI-style RPE and windowed endpoint drift.

Windows (both metrics): a window starts at associated pose i and ends at the *first* pose j whose
ground-truth path distance exceeds D_i + L (KITTI devkit ``lastFrameFromSegmentLength``, strict
``>``); windows that would run past the end are dropped. Distances are float64 (the devkit uses
float32; research pitfall 9). Errors are divided by the nominal L, not the window's actual length
(pitfall 2, 5).

KITTI-style (paper eq. 11-12), starts every ``step`` poses (devkit: 10):
- ``trans_pct``: mean over windows of |t_E| / L * 100, E = (P_i^-1 P_j)^-1 (Q_i^-1 Q_j);
- ``rot_deg_per_100m``: mean of angle(R_E) / L, in degrees per 100 m;
- ``pos_only_pct``: mean of |(p_j - p_i) - (q_j - q_i)| / L * 100 with world-frame positions, the
  paper's position-only drift (no start-pose attitude involved).
The devkit's own output is a fraction and rad/m; these are the % and deg/100 m papers quote.

Windowed cumulative endpoint drift (paper eq. 13), starts every ``stride`` poses (default 1):
D_3D(L) = mean_j |(p_end - p_start) - (q_end - q_start)|, with the horizontal (XY) and vertical
(|dz|) components and the RMSE and maximum of the 3-D drift.
"""

from __future__ import annotations

import numpy as np

from harness.scoring.rpe import accumulated_distances, relative_errors

DEFAULT_LENGTHS_M = (50.0, 100.0, 200.0, 400.0, 800.0, 1600.0, 3200.0, 6400.0, 12800.0, 25600.0)


def windows(dist: np.ndarray, length: float, step: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """(N,) ground-truth path distances (m) -> window (start (K,), end (K,)) indices of ``length`` m,
    a start every ``step`` poses, end = first index with dist > dist[start] + length."""
    if step < 1:
        raise ValueError(f"window step must be >= 1 pose, got {step!r}")
    if not length > 0:
        raise ValueError(f"window length must be > 0 m, got {length!r}")
    n = len(dist)
    starts = np.arange(0, n, int(step), dtype=np.int64)
    ends = np.searchsorted(dist, dist[starts] + length, side="right").astype(np.int64)
    keep = ends < n
    return starts[keep], ends[keep]


def kitti_drift(gt_xyz: np.ndarray, gt_rot: np.ndarray, est_xyz: np.ndarray, est_rot: np.ndarray,
                lengths_m=DEFAULT_LENGTHS_M, step: int = 10) -> tuple[list[dict], dict]:
    """KITTI-style drift of M associated, aligned poses (gt_xyz/est_xyz (M, 3) m, *_rot (M, 3, 3)).

    Returns (per-length list of {"length_m", "n", "trans_pct", "rot_deg_per_100m",
    "pos_only_pct"}, pooled {"n", "trans_pct", "rot_deg_per_100m", "pos_only_pct"}): the pooled
    figures average every window of every length, as the devkit's summary does (pitfall 15).
    """
    dist = accumulated_distances(gt_xyz)
    rows: list[dict] = []
    pooled_t, pooled_r, pooled_p = [], [], []
    for length in lengths_m:
        length = float(length)
        i, j = windows(dist, length, step) if len(dist) else (np.zeros(0, np.int64),) * 2
        t_err, r_err_deg = relative_errors(gt_xyz, gt_rot, est_xyz, est_rot, i, j)
        pos_err = np.linalg.norm((est_xyz[j] - est_xyz[i]) - (gt_xyz[j] - gt_xyz[i]), axis=1) if len(i) else np.zeros(0)
        t_rel, r_rel, p_rel = t_err / length * 100.0, r_err_deg / length * 100.0, pos_err / length * 100.0
        pooled_t.append(t_rel)
        pooled_r.append(r_rel)
        pooled_p.append(p_rel)
        rows.append({
            "length_m": length,
            "n": int(len(i)),
            "trans_pct": float(t_rel.mean()) if len(i) else None,
            "rot_deg_per_100m": float(r_rel.mean()) if len(i) else None,
            "pos_only_pct": float(p_rel.mean()) if len(i) else None,
        })
    all_t = np.concatenate(pooled_t) if pooled_t else np.zeros(0)
    all_r = np.concatenate(pooled_r) if pooled_r else np.zeros(0)
    all_p = np.concatenate(pooled_p) if pooled_p else np.zeros(0)
    pooled = {
        "n": int(all_t.size),
        "trans_pct": float(all_t.mean()) if all_t.size else None,
        "rot_deg_per_100m": float(all_r.mean()) if all_r.size else None,
        "pos_only_pct": float(all_p.mean()) if all_p.size else None,
    }
    return rows, pooled


def windowed_drift(gt_xyz: np.ndarray, est_xyz: np.ndarray, lengths_m=DEFAULT_LENGTHS_M,
                   stride: int = 1) -> list[dict]:
    """Paper eq. 13 for (M, 3) associated, aligned positions (m): per length {"length_m", "n",
    "mean_3d_m", "mean_xy_m", "mean_z_m", "rmse_3d_m", "max_3d_m"}."""
    dist = accumulated_distances(gt_xyz)
    rows = []
    for length in lengths_m:
        length = float(length)
        i, j = windows(dist, length, stride) if len(dist) else (np.zeros(0, np.int64),) * 2
        if len(i) == 0:
            rows.append({"length_m": length, "n": 0, "mean_3d_m": None, "mean_xy_m": None,
                         "mean_z_m": None, "rmse_3d_m": None, "max_3d_m": None})
            continue
        diff = (est_xyz[j] - est_xyz[i]) - (gt_xyz[j] - gt_xyz[i])
        d3 = np.linalg.norm(diff, axis=1)
        rows.append({
            "length_m": length,
            "n": int(len(i)),
            "mean_3d_m": float(d3.mean()),
            "mean_xy_m": float(np.hypot(diff[:, 0], diff[:, 1]).mean()),
            "mean_z_m": float(np.abs(diff[:, 2]).mean()),
            "rmse_3d_m": float(np.sqrt(np.mean(d3 * d3))),
            "max_3d_m": float(d3.max()),
        })
    return rows
