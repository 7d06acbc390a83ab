"""ORB feature statistics of a flight over a terrain, by the seed's rules (slam_navigation.txt, Step 1).

Per frame: ORB features (2000, scale 1.15, 8 levels, FAST threshold 15 with a fallback to 7 in
cells where 15 finds nothing, as ORB-SLAM does); matched against the previous frame's features by
Hamming distance, accepted when the best distance is < 50 bits and the second best is > 1.5 x the
best (ratio test); the accepted matches then go through an essential-matrix RANSAC (2 px). The
match rate is accepted matches / features of the previous frame.

Used by benchmarks/terrain_features.py and the terrain tests. Images are (H, W, 3) uint8 RGB.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np

N_FEATURES = 2000
SCALE_FACTOR = 1.15
N_LEVELS = 8
FAST_INI = 15
FAST_MIN = 7
CELL_PX = 64
MAX_HAMMING = 50
RATIO = 1.5
RANSAC_PX = 2.0

#: nadir camera, image top towards the vehicle's heading (east here): cam x = south, y = west, z = down.
CAM_AXES_HEADING_EAST = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


class OrbExtractor:
    """ORB with ORB-SLAM's two FAST thresholds: cells with no corner at 15 take those found at 7."""

    def __init__(self, n_features: int = N_FEATURES) -> None:
        self.n = n_features
        self.ini = cv2.ORB_create(n_features, SCALE_FACTOR, N_LEVELS, fastThreshold=FAST_INI)
        self.low = cv2.ORB_create(n_features, SCALE_FACTOR, N_LEVELS, fastThreshold=FAST_MIN)

    def __call__(self, rgb: np.ndarray) -> tuple[list, np.ndarray | None]:
        """-> (keypoints, (K, 32) uint8 descriptors or None)."""
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        kps = list(self.ini.detect(gray, None))
        h, w = gray.shape
        ncx, ncy = (w + CELL_PX - 1) // CELL_PX, (h + CELL_PX - 1) // CELL_PX
        covered = np.zeros((ncy, ncx), dtype=bool)
        for kp in kps:
            covered[min(int(kp.pt[1]) // CELL_PX, ncy - 1), min(int(kp.pt[0]) // CELL_PX, ncx - 1)] = True
        if not covered.all():
            for kp in self.low.detect(gray, None):
                if not covered[min(int(kp.pt[1]) // CELL_PX, ncy - 1), min(int(kp.pt[0]) // CELL_PX, ncx - 1)]:
                    kps.append(kp)
        if len(kps) > self.n:
            kps = sorted(kps, key=lambda k: -k.response)[: self.n]
        kps, desc = self.ini.compute(gray, kps)
        return list(kps), desc


def match_ratio_test(desc_a: np.ndarray | None, desc_b: np.ndarray | None) -> list:
    """Matches a -> b accepted by the seed's rule (best < 50 bits and second best > 1.5 x best)."""
    if desc_a is None or desc_b is None or len(desc_a) == 0 or len(desc_b) < 2:
        return []
    matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
    good = []
    for pair in matcher.knnMatch(desc_a, desc_b, k=2):
        if len(pair) < 2:
            continue
        best, second = pair
        if best.distance < MAX_HAMMING and second.distance > RATIO * best.distance:
            good.append(best)
    return good


def ransac_inliers(kps_a, kps_b, matches, K: np.ndarray) -> int:
    """Inliers of an essential-matrix RANSAC (threshold 2 px) over the matches."""
    if len(matches) < 8:
        return 0
    pa = np.float64([kps_a[m.queryIdx].pt for m in matches])
    pb = np.float64([kps_b[m.trainIdx].pt for m in matches])
    try:
        _, mask = cv2.findEssentialMat(pa, pb, K, method=cv2.RANSAC, prob=0.999, threshold=RANSAC_PX)
    except cv2.error:  # degenerate sample (e.g. all matches on one repeated pattern): planar model
        _, mask = cv2.findHomography(pa, pb, cv2.RANSAC, RANSAC_PX)
    return 0 if mask is None else int(mask.sum())


@dataclass
class FlightStats:
    """Medians/means over a flight: features per frame, match rate, RANSAC inliers."""

    frames: int
    features_per_frame: float
    features_min: int
    match_rate: float
    match_rate_p10: float
    match_rate_p90: float
    matches_per_frame: float
    ransac_inliers_per_frame: float

    def as_dict(self) -> dict:
        return {k: (round(v, 4) if isinstance(v, float) else v) for k, v in asdict(self).items()}


class FlightFeatureCounter:
    """Feed frames in flight order; ``result()`` summarises them."""

    def __init__(self, K: np.ndarray, n_features: int = N_FEATURES) -> None:
        self.K = np.asarray(K, dtype=np.float64)
        self.orb = OrbExtractor(n_features)
        self._prev = None
        self.features: list[int] = []
        self.rates: list[float] = []
        self.matches: list[int] = []
        self.inliers: list[int] = []

    def add(self, rgb: np.ndarray) -> None:
        kps, desc = self.orb(rgb)
        self.features.append(len(kps))
        if self._prev is not None:
            pk, pd = self._prev
            good = match_ratio_test(pd, desc)
            self.matches.append(len(good))
            self.rates.append(len(good) / len(pk) if len(pk) else 0.0)
            self.inliers.append(ransac_inliers(pk, kps, good, self.K))
        self._prev = (kps, desc)

    def result(self) -> FlightStats:
        rates = np.array(self.rates) if self.rates else np.zeros(1)
        return FlightStats(len(self.features), float(np.mean(self.features)), int(np.min(self.features)),
                           float(np.mean(rates)), float(np.percentile(rates, 10)), float(np.percentile(rates, 90)),
                           float(np.mean(self.matches)) if self.matches else 0.0,
                           float(np.mean(self.inliers)) if self.inliers else 0.0)


def straight_flight(terrain, n_frames: int, altitude_agl_m: float, speed_mps: float, fps: float,
                    start_xy_m: tuple[float, float] = (0.0, 0.0)) -> list[tuple[float, np.ndarray]]:
    """Nadir camera flying east at constant height above the terrain -> [(t_s, world_from_cam (4, 4))]."""
    out = []
    for i in range(n_frames):
        t = i / fps
        x, y = start_xy_m[0] + speed_mps * t, start_xy_m[1]
        pose = np.eye(4)
        pose[:3, :3] = CAM_AXES_HEADING_EAST
        pose[:3, 3] = [x, y, float(terrain.height_m(np.array(x), np.array(y))) + altitude_agl_m]
        out.append((t, pose))
    return out
