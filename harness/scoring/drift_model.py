"""The seed's random-walk drift model, estimated from a run and compared with measured drift.

The incremental error of step k (associated pose k -> k + 1, aligned estimate) is
``e_k = (p_est,k+1 - p_est,k) - (p_gt,k+1 - p_gt,k)`` (m). With independent increments the
error after N steps has RMS ``sigma_inc * sqrt(N)``, where ``sigma_inc = sqrt(mean |e_k|^2)``
(seed: 0.008 m/frame baseline at 30 FPS, about 2x on degraded terrain; slam_navigation.txt,
"Step 4").

Reported beside it, per segment and per horizon:
- measured endpoint drift |sum_k e_k| over the segment's own steps (steps whose two poses are
  both in the segment), and the random-walk predictions with the segment's own sigma, the whole
  run's sigma and the seed's baseline;
- per horizon N (steps), the RMS over every window of N steps of
  |(p_est,k+N - p_est,k) - (p_gt,k+N - p_gt,k)|, against sigma_inc * sqrt(N).

A ratio measured / predicted well above 1 means systematic drift (bias, scale drift) that the
random walk does not capture (the seed's own caveat); well below 1 means the errors do not
accumulate (white noise on positions, or loop closures).
"""

from __future__ import annotations

import numpy as np

BASELINE_SIGMA_M = 0.008
DEFAULT_HORIZONS = (1, 10, 30, 100, 300, 1000, 3000, 9000, 18000)


def incremental_errors(gt_xyz: np.ndarray, est_xyz: np.ndarray) -> np.ndarray:
    """(M, 3) associated positions (m) -> (M - 1, 3) incremental errors e_k (m)."""
    return np.diff(np.asarray(est_xyz, float), axis=0) - np.diff(np.asarray(gt_xyz, float), axis=0)


def _sigma(inc: np.ndarray) -> float | None:
    return float(np.sqrt(np.mean(np.sum(inc * inc, axis=1)))) if len(inc) else None


def _ratio(a, b):
    return float(a / b) if a is not None and b else None


def drift_model(gt_t: np.ndarray, gt_xyz: np.ndarray, est_xyz: np.ndarray, segments: dict | None = None,
                horizons=DEFAULT_HORIZONS, baseline_sigma_m: float = BASELINE_SIGMA_M) -> dict:
    """The "drift_model" block: gt_t (M,) s, gt_xyz/est_xyz (M, 3) m, segments name -> (M,) bool."""
    inc = incremental_errors(gt_xyz, est_xyz)
    sigma = _sigma(inc)
    dt = np.diff(np.asarray(gt_t, float))
    rate = float(1.0 / np.median(dt)) if len(dt) and np.median(dt) > 0 else None

    def segment_row(name: str, step_mask: np.ndarray) -> dict:
        steps = inc[step_mask]
        n = int(len(steps))
        own = _sigma(steps)
        measured = float(np.linalg.norm(steps.sum(axis=0))) if n else None
        root = float(np.sqrt(n))
        predicted = own * root if own is not None else None
        return {
            "name": name, "steps": n, "sigma_inc_m": own,
            "measured_endpoint_m": measured,
            "predicted_m": predicted,
            "predicted_run_sigma_m": sigma * root if sigma is not None and n else None,
            "predicted_baseline_m": baseline_sigma_m * root if n else None,
            "ratio": _ratio(measured, predicted),
        }

    rows = [segment_row("mission", np.ones(len(inc), dtype=bool))]
    for name, mask in (segments or {}).items():
        mask = np.asarray(mask, dtype=bool)
        rows.append(segment_row(name, mask[:-1] & mask[1:]))

    hz = []
    for n in horizons:
        n = int(n)
        if n < 1 or n >= len(gt_xyz):
            hz.append({"steps": n, "windows": 0, "measured_rms_m": None,
                       "predicted_m": sigma * np.sqrt(n) if sigma is not None and n >= 1 else None, "ratio": None})
            continue
        # sum of e_k over k..k+n-1, computed from positions directly (no cumulative round-off)
        w = (est_xyz[n:] - est_xyz[:-n]) - (gt_xyz[n:] - gt_xyz[:-n])
        rms = float(np.sqrt(np.mean(np.sum(w * w, axis=1))))
        pred = sigma * np.sqrt(n) if sigma is not None else None
        hz.append({"steps": n, "windows": int(len(w)), "measured_rms_m": rms, "predicted_m": pred,
                   "ratio": _ratio(rms, pred)})
    return {
        "sigma_inc_m": sigma,
        "baseline_sigma_inc_m": float(baseline_sigma_m),
        "degradation_factor": _ratio(sigma, baseline_sigma_m),
        "frame_rate_hz": rate,
        "sigma_inc_m_per_s": sigma * rate if sigma is not None and rate else None,
        "segments": rows,
        "horizons": hz,
    }
