"""ORB features configured as the evaluation paper runs ORB-SLAM3, and the seed's matching rule.

Extraction: 2000 features, 8 pyramid levels, scale factor 1.15, FAST threshold 15 with a fallback
to 7 where the image has too few corners (ORB-SLAM's iniThFAST / minThFAST), spread over a grid
so that one textured patch cannot take every feature (ORB-SLAM distributes per cell as well).
Matching (seed, Step 1): accept a match when its Hamming distance is < 50 bits and the second-best
candidate is more than 1.5 times farther.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class OrbSettings:
    """The paper's ORB-SLAM3 settings (2000 / 1.15 / 8 / FAST 15,7) and the grid used to spread them."""

    n_features: int = 2000
    scale_factor: float = 1.15
    n_levels: int = 8
    ini_th_fast: int = 15
    min_th_fast: int = 7
    grid_cols: int = 8
    grid_rows: int = 6
    edge_threshold_px: int = 19
    patch_size_px: int = 31


@dataclass(frozen=True)
class Features:
    """Keypoints of one image. xy_px: (N, 2) float32 pixel positions (x right, y down) at level 0;
    descriptors: (N, 32) uint8 (256-bit ORB); response: (N,) float32; octave: (N,) int pyramid level."""

    xy_px: np.ndarray
    descriptors: np.ndarray
    response: np.ndarray
    octave: np.ndarray

    def __len__(self) -> int:
        return len(self.xy_px)


class OrbExtractor:
    """Extracts grid-distributed ORB features with the FAST 15 -> 7 fallback."""

    def __init__(self, settings: OrbSettings = OrbSettings()):
        self.settings = settings
        s = settings
        common = dict(scaleFactor=s.scale_factor, nlevels=s.n_levels, edgeThreshold=s.edge_threshold_px,
                      patchSize=s.patch_size_px, scoreType=cv2.ORB_HARRIS_SCORE)
        # Detect more than needed, then keep the strongest per grid cell.
        self._ini = cv2.ORB_create(nfeatures=3 * s.n_features, fastThreshold=s.ini_th_fast, **common)
        self._min = cv2.ORB_create(nfeatures=3 * s.n_features, fastThreshold=s.min_th_fast, **common)

    def detect_and_compute(self, gray: np.ndarray) -> Features:
        """(H, W) uint8 image -> Features (at most n_features)."""
        if gray.ndim != 2 or gray.dtype != np.uint8:
            raise ValueError(f"OrbExtractor: expected a (H, W) uint8 image, got {gray.shape} {gray.dtype}")
        s = self.settings
        keypoints = list(self._ini.detect(gray, None))
        if len(keypoints) < s.n_features:
            # FAST 15 found too few corners: add the weaker ones found with FAST 7, as ORB-SLAM does.
            weak = self._min.detect(gray, None)
            seen = {(round(k.pt[0]), round(k.pt[1]), k.octave) for k in keypoints}
            keypoints += [k for k in weak if (round(k.pt[0]), round(k.pt[1]), k.octave) not in seen]
        keypoints = self._distribute(keypoints, gray.shape)
        keypoints, descriptors = self._ini.compute(gray, keypoints)
        if descriptors is None or not keypoints:
            return Features(np.zeros((0, 2), np.float32), np.zeros((0, 32), np.uint8),
                            np.zeros(0, np.float32), np.zeros(0, np.int32))
        return Features(
            np.array([k.pt for k in keypoints], np.float32),
            descriptors,
            np.array([k.response for k in keypoints], np.float32),
            np.array([k.octave for k in keypoints], np.int32),
        )

    def _distribute(self, keypoints: list, shape: tuple[int, int]) -> list:
        """Keep at most n_features keypoints, the strongest of each grid cell first (round robin)."""
        s = self.settings
        if len(keypoints) <= s.n_features:
            return keypoints
        h, w = shape
        xy = np.array([k.pt for k in keypoints])
        response = np.array([k.response for k in keypoints])
        cell = (np.minimum((xy[:, 1] * s.grid_rows / h).astype(int), s.grid_rows - 1) * s.grid_cols
                + np.minimum((xy[:, 0] * s.grid_cols / w).astype(int), s.grid_cols - 1))
        order = np.lexsort((-response, cell))  # by cell, strongest first within a cell
        sorted_cells = cell[order]
        first_of_cell = np.searchsorted(sorted_cells, sorted_cells, side="left")
        rank_in_cell = np.arange(len(order)) - first_of_cell
        # Round robin: every cell's best, then every cell's second best, ... until n_features.
        pick = order[np.lexsort((-response[order], rank_in_cell))][: s.n_features]
        return [keypoints[i] for i in pick]


def match_descriptors(desc_query: np.ndarray, desc_train: np.ndarray, max_distance_bits: int = 50,
                      ratio: float = 1.5) -> np.ndarray:
    """Seed rule: (M, 2) index pairs (query, train) with best Hamming distance < max_distance_bits and
    second-best > ratio x best. Each train descriptor is used at most once (the closest query wins)."""
    if len(desc_query) < 1 or len(desc_train) < 2:
        return np.zeros((0, 2), np.int64)
    matcher = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=False)
    knn = matcher.knnMatch(desc_query, desc_train, k=2)
    rows = [(m[0].queryIdx, m[0].trainIdx, m[0].distance) for m in knn
            if len(m) == 2 and m[0].distance < max_distance_bits and m[1].distance > ratio * m[0].distance]
    if not rows:
        return np.zeros((0, 2), np.int64)
    arr = np.array(rows)
    return _closest_per_train(arr[:, :2].astype(np.int64), arr[:, 2])


def _closest_per_train(pairs: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """(K, 2) (query, train) pairs with (K,) distances -> the pairs where each train index keeps only
    its closest query (ties: the earlier pair), in their original order."""
    order = np.argsort(dist, kind="stable")
    _, first = np.unique(pairs[order, 1], return_index=True)
    return pairs[np.sort(order[first])]


def hamming(desc_a: np.ndarray, desc_b: np.ndarray) -> np.ndarray:
    """Row-wise Hamming distance of (K, 32) uint8 descriptors -> (K,) int bits."""
    return np.bitwise_count(np.bitwise_xor(desc_a, desc_b)).sum(axis=-1, dtype=np.int32)


def match_by_projection(point_desc: np.ndarray, point_uv_px: np.ndarray, feat_desc: np.ndarray,
                        feat_xy_px: np.ndarray, radius_px: float, max_distance_bits: int = 50,
                        ratio: float = 1.5) -> np.ndarray:
    """Guided matching (ORB-SLAM's search by projection) under the seed's rule.

    point_desc: (M, 32) descriptors of map points; point_uv_px: (M, 2) where the predicted pose
    projects them; feat_desc, feat_xy_px: (N, 32), (N, 2) the frame's features. A point matches the
    closest-descriptor feature within ``radius_px`` of its projection when that distance is
    < max_distance_bits and the second-closest candidate in the window is > ratio x farther.
    Each feature goes to at most one point (the closest). Returns (K, 2) (point, feature) indices.
    """
    from scipy.spatial import cKDTree

    if not len(point_uv_px) or not len(feat_xy_px):
        return np.zeros((0, 2), np.int64)
    near = cKDTree(point_uv_px).sparse_distance_matrix(cKDTree(feat_xy_px), radius_px, output_type="ndarray")
    if not len(near):
        return np.zeros((0, 2), np.int64)
    pi, fi = near["i"].astype(np.int64), near["j"].astype(np.int64)
    d = hamming(point_desc[pi], feat_desc[fi])
    # Best and second-best distance per point: sort by point, then by distance.
    order = np.lexsort((d, pi))
    pi, fi, d = pi[order], fi[order], d[order]
    first = np.flatnonzero(np.r_[True, pi[1:] != pi[:-1]])
    best_d = d[first]
    has_second = np.r_[first[1:], len(pi)] - first > 1
    second_d = np.where(has_second, d[np.minimum(first + 1, len(d) - 1)], np.iinfo(np.int32).max)
    ok = (best_d < max_distance_bits) & (second_d > ratio * best_d)
    pairs = np.column_stack([pi[first][ok], fi[first][ok]])
    return _closest_per_train(pairs, best_d[ok])  # one point per feature: the closest wins
