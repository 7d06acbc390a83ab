"""A DBoW2 vocabulary of ORB words for ORB-SLAM3, trained from frames rendered over the terrains.

ORB-SLAM3 needs a bag-of-words vocabulary (its ``ORBvoc.txt`` is a 139 MB download that cannot be
fetched offline or in CI). This module trains one in numpy, seeded and deterministic, and writes it in
the text format ``Thirdparty/DBoW2/DBoW2/TemplatedVocabulary.h`` (``loadFromTextFile``) reads:

- line 1: ``k L scoring weighting`` (ScoringType L1_NORM=0 .. DOT_PRODUCT=5 comes *before*
  WeightingType TF_IDF=0 .. BINARY=3; the loader accepts 0<=k<=20, 1<=L<=10);
- then one line per node 1..n-1 in id order (the root, node 0, is implicit):
  ``parent_id is_leaf d0 ... d31 weight``: 32 descriptor bytes in decimal (bit order MSB first, as
  np.packbits and DBoW2's FORB::meanValue), weight ln(N_images / N_images_with_word) for a leaf, 0 for
  an inner node. Parents come before children; leaves get word ids in file order. No trailing newline
  (the loader's ``while(!f.eof())`` would read an empty node).

Training is DBoW2's hierarchical k-means (TemplatedVocabulary::HKmeansStep), vectorised across all the
nodes of one level: k-means++ seeding weighted by the Hamming distance D(x), Lloyd iterations with
Hamming distance and bitwise-majority centres (a bit is set when at least ceil(n/2) members have it,
FORB::meanValue), a node with at most k descriptors gets one child per descriptor, and a child is split
further only while it has more than one descriptor and the depth is below L. Weights are set as
``setNodeWeights`` does: each training image's descriptors are sent down the tree greedily
(``transform``) and the IDF is counted per word.

Training data: ``TrainingSet`` flies one waypoint mission per terrain kind (seeds distinct from the
shipped scenarios') through harness.frame_source.FrameSource, so the frames are exactly what a run
delivers (renderer and camera effects), and extracts ORB-SLAM-style features
(nav_under_test.orb_features: 2000 / 1.15 / 8 levels / FAST 15,7).

Cache: ``cached_vocabulary()`` keys the file by a SHA-256 of (training set, parameters, code version
VOCAB_CODE_VERSION) under ``$VO_HARNESS_CACHE/vocab`` (default
``~/.cache/vo-harness/vocab``), trained once under a file lock and renamed into place, so CI trains
it once per version. The terrain code is deliberately not part of the key (a vocabulary is generic;
``harness vocab train --force`` retrains). ``resolve_vocabulary()`` picks the file a run uses: an
explicit path, else ``$PYORBSLAM3_VOCAB``, else the cached trained one. pyorbslam3's own downloader is
never called.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from harness.cache_files import cache_root, file_lock, write_text_atomic
from harness.errors import HarnessError
from nav_under_test.orb_features import hamming

#: part of the cache key: bump whenever a change of this module changes the trained output
VOCAB_CODE_VERSION = 1
SCORING_TYPES = ("L1_NORM", "L2_NORM", "CHI_SQUARE", "KL", "BHATTACHARYYA", "DOT_PRODUCT")
WEIGHTING_TYPES = ("TF_IDF", "TF", "IDF", "BINARY")
DESCRIPTOR_BYTES = 32
_CHUNK = 1 << 16  # descriptors per block when distances are computed (bounds the temporary memory)
_BIG = np.iinfo(np.int32).max


# ----------------------------------------------------------------------------------- the vocabulary


@dataclass(frozen=True)
class Vocabulary:
    """A DBoW2 vocabulary tree of n nodes (node 0 = the root).

    k: branching factor; depth: L, the deepest level; scoring / weighting: indices into SCORING_TYPES /
    WEIGHTING_TYPES. parent: (n,) int64 parent node id (-1 for the root); is_leaf: (n,) bool;
    descriptors: (n, 32) uint8 node centres (the root's row is zeros); weights: (n,) float64 IDF of
    each leaf (0 for inner nodes). Node ids are in file order, parents before children.
    """

    k: int
    depth: int
    scoring: int
    weighting: int
    parent: np.ndarray
    is_leaf: np.ndarray
    descriptors: np.ndarray
    weights: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.parent)
        if not (0 <= self.k <= 20 and 1 <= self.depth <= 10 and 0 <= self.scoring <= 5 and 0 <= self.weighting <= 3):
            raise ValueError(f"vocabulary header out of DBoW2's range: k={self.k} L={self.depth} "
                             f"scoring={self.scoring} weighting={self.weighting}")
        if self.is_leaf.shape != (n,) or self.descriptors.shape != (n, DESCRIPTOR_BYTES) or self.weights.shape != (n,):
            raise ValueError(f"vocabulary arrays disagree: {n} parents, is_leaf {self.is_leaf.shape}, "
                             f"descriptors {self.descriptors.shape}, weights {self.weights.shape}")
        if n and (self.parent[0] != -1 or np.any(self.parent[1:] < 0) or np.any(self.parent[1:] >= np.arange(1, n))):
            raise ValueError("vocabulary: every node's parent must come before it (root first)")

    @property
    def n_nodes(self) -> int:
        """Nodes including the root."""
        return int(len(self.parent))

    @property
    def n_words(self) -> int:
        return int(self.is_leaf[1:].sum())

    @property
    def word_of_node(self) -> np.ndarray:
        """(n,) int64 word id of each leaf (file order), -1 for inner nodes."""
        out = np.full(self.n_nodes, -1, dtype=np.int64)
        leaves = np.flatnonzero(self.is_leaf)
        out[leaves] = np.arange(len(leaves))
        return out

    def children_table(self) -> np.ndarray:
        """(n, k_max) int64 child ids of each node in id order, -1 padded."""
        n = self.n_nodes
        parents = self.parent[1:]
        counts = np.bincount(parents, minlength=n)
        width = max(int(counts.max()) if n > 1 else 0, 1)
        order = np.argsort(parents, kind="stable")
        kids = np.arange(1, n)[order]
        sorted_parents = parents[order]
        first = np.searchsorted(sorted_parents, sorted_parents, side="left")
        table = np.full((n, width), -1, dtype=np.int64)
        table[sorted_parents, np.arange(len(kids)) - first] = kids
        return table

    def words(self, descriptors: np.ndarray) -> np.ndarray:
        """(N, 32) uint8 descriptors -> (N,) int64 word ids, each descriptor sent down the tree to the
        nearest child at every level (DBoW2's transform; ties go to the lower node id)."""
        desc = _as_u64(descriptors)
        table = self.children_table()
        node_desc = _as_u64(self.descriptors)
        current = np.zeros(len(desc), dtype=np.int64)
        for _ in range(self.depth + 1):
            inner = ~self.is_leaf[current]
            if not inner.any():
                break
            idx = np.flatnonzero(inner)
            for lo in range(0, len(idx), _CHUNK):
                sel = idx[lo:lo + _CHUNK]
                cand = table[current[sel]]                                  # (m, width)
                dist = _hamming(desc[sel], node_desc[np.maximum(cand, 0)])  # (m, width)
                dist[cand < 0] = _BIG
                current[sel] = cand[np.arange(len(sel)), np.argmin(dist, axis=1)]
        return self.word_of_node[current]

    # ---- text format ---------------------------------------------------------------------------
    def to_text(self) -> str:
        """The DBoW2 text file (module docstring), without a trailing newline."""
        header = f"{self.k} {self.depth} {self.scoring} {self.weighting}"
        body = np.column_stack([self.parent[1:], self.is_leaf[1:].astype(np.int64),
                                self.descriptors[1:].astype(np.int64)])
        lines = [header]
        lines += [" ".join(map(str, row)) + " " + _weight_text(w) for row, w in zip(body.tolist(), self.weights[1:])]
        return "\n".join(lines)

    def write(self, path: str | Path) -> Path:
        """Write the text file atomically (temporary name, then rename)."""
        return write_text_atomic(Path(path), self.to_text())

    @classmethod
    def read(cls, path: str | Path) -> "Vocabulary":
        """Parse a DBoW2 text vocabulary, checking what ORB-SLAM3's loader assumes; HarnessError
        naming the file and line on anything it would misread."""
        path = Path(path)
        try:
            text = path.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise HarnessError(f"{path}: cannot read the vocabulary: {exc}") from None
        lines = text.split("\n")
        header = lines[0].split()
        try:
            k, depth, scoring, weighting = (int(v) for v in header)
        except ValueError:
            raise HarnessError(f"{path}:1: expected 'k L scoring weighting' (4 integers), got {lines[0][:60]!r}") from None
        if not (0 <= k <= 20 and 1 <= depth <= 10 and 0 <= scoring <= 5 and 0 <= weighting <= 3):
            raise HarnessError(f"{path}:1: k={k} L={depth} scoring={scoring} weighting={weighting} is outside "
                               "DBoW2's range (0<=k<=20, 1<=L<=10, 0<=scoring<=5, 0<=weighting<=3)")
        body = [ln for ln in lines[1:] if ln.strip()]
        rows = [ln.split() for ln in body]
        width = 2 + DESCRIPTOR_BYTES + 1
        for i, row in enumerate(rows):
            if len(row) != width:
                raise HarnessError(f"{path}:{i + 2}: expected {width} fields (parent is_leaf 32 bytes weight), "
                                   f"got {len(row)}")
        try:
            arr = np.array([r[:-1] for r in rows], dtype=np.int64).reshape(-1, width - 1)
            weights = np.array([r[-1] for r in rows], dtype=np.float64)
        except ValueError:
            raise HarnessError(f"{path}: a node line holds a field that is not a number") from None
        n = len(rows) + 1
        parent = np.concatenate([[-1], arr[:, 0]])
        bad = np.flatnonzero((parent[1:] < 0) | (parent[1:] >= np.arange(1, n)))
        if bad.size:
            raise HarnessError(f"{path}:{bad[0] + 2}: parent {parent[bad[0] + 1]} does not come before node {bad[0] + 1}")
        if np.any((arr[:, 2:] < 0) | (arr[:, 2:] > 255)):
            raise HarnessError(f"{path}: descriptor bytes must be 0..255")
        return cls(k, depth, scoring, weighting, parent, np.concatenate([[False], arr[:, 1] > 0]),
                   np.vstack([np.zeros((1, DESCRIPTOR_BYTES), np.uint8), arr[:, 2:].astype(np.uint8)]),
                   np.concatenate([[0.0], weights]))


def _weight_text(w: float) -> str:
    return "0" if w == 0.0 else f"{w:.6g}"


def read_header(path: str | Path) -> tuple[int, int, int, int]:
    """(k, L, scoring, weighting) of a vocabulary file's first line, checked against DBoW2's ranges;
    HarnessError naming the file otherwise (cheap: reads one line of a 139 MB ORBvoc.txt)."""
    path = Path(path)
    try:
        with open(path, "r", errors="replace") as f:
            first = f.readline()
    except OSError as exc:
        raise HarnessError(f"{path}: cannot read the vocabulary: {exc.strerror or exc}") from None
    try:
        k, depth, scoring, weighting = (int(v) for v in first.split())
    except ValueError:
        raise HarnessError(f"{path}:1: not a DBoW2 text vocabulary (expected 'k L scoring weighting', "
                           f"got {first.strip()[:60]!r})") from None
    if not (0 <= k <= 20 and 1 <= depth <= 10 and 0 <= scoring <= 5 and 0 <= weighting <= 3):
        raise HarnessError(f"{path}:1: k={k} L={depth} scoring={scoring} weighting={weighting} is outside DBoW2's range")
    return k, depth, scoring, weighting


# ----------------------------------------------------------------------------------- k-means


def _as_u64(descriptors: np.ndarray) -> np.ndarray:
    """(N, 32) uint8 -> (N, 4) uint64 view (for popcounts)."""
    d = np.ascontiguousarray(descriptors, dtype=np.uint8)
    if d.ndim != 2 or d.shape[1] != DESCRIPTOR_BYTES:
        raise ValueError(f"expected (N, {DESCRIPTOR_BYTES}) uint8 ORB descriptors, got {d.shape}")
    return d.view(np.uint64)


def _hamming(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamming distances, bits: a (M, 4) uint64 with b (M, C, 4) -> (M, C) int32; or b (M, 4) -> (M,)."""
    return hamming(a[:, None, :], b) if b.ndim == 3 else hamming(a, b)


def _hamming_chunked(pts: np.ndarray, centres: np.ndarray) -> np.ndarray:
    out = np.empty(centres.shape[:2], dtype=np.int32)
    for lo in range(0, len(pts), _CHUNK):
        out[lo:lo + _CHUNK] = _hamming(pts[lo:lo + _CHUNK], centres[lo:lo + _CHUNK])
    return out


def _majority(bits: np.ndarray, keys: np.ndarray, n_keys: int) -> tuple[np.ndarray, np.ndarray]:
    """Bitwise majority per key. bits: (M, 256) uint8 unpacked descriptors; keys: (M,) int64 in
    [0, n_keys) -> ((n_keys, 32) uint8 centres, (n_keys,) member counts). A bit is set when at least
    ceil(count / 2) members have it (FORB::meanValue); an empty key gets zeros."""
    import scipy.sparse

    counts = np.bincount(keys, minlength=n_keys)
    member = scipy.sparse.csr_matrix((np.ones(len(keys), np.float32), (keys, np.arange(len(keys)))),
                                     shape=(n_keys, len(keys)))
    sums = np.zeros((n_keys, 256), np.float32)  # exact: counts stay far below 2**24
    for lo in range(0, len(keys), _CHUNK):
        sums += member[:, lo:lo + _CHUNK] @ bits[lo:lo + _CHUNK].astype(np.float32)
    need = (counts + 1) // 2
    centres = np.packbits(sums >= np.maximum(need, 1)[:, None], axis=1)
    return centres, counts


def _kmeans_groups(pts: np.ndarray, bits: np.ndarray, gid: np.ndarray, n_groups: int, k: int,
                   rng: np.random.Generator, max_iter: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """k-means in each of n_groups groups at once (DBoW2's kmeans++ seeding, then Lloyd).

    pts: (M, 4) uint64 descriptors sorted by group; bits: (M, 256) their unpacked bits; gid: (M,)
    non-decreasing group index, every group with more than k members. Returns (labels (M,) int64 in
    [0, k), centres (n_groups, k, 32) uint8, valid (n_groups, k) bool: centres seeding could place).
    """
    m = len(pts)
    starts = np.searchsorted(gid, np.arange(n_groups), side="left")
    sizes = np.diff(np.append(starts, m))
    centres64 = np.zeros((n_groups, k, 4), dtype=np.uint64)
    valid = np.zeros((n_groups, k), dtype=bool)
    # k-means++: the first centre uniformly, each next one with probability proportional to D(x).
    first = starts + np.minimum((rng.random(n_groups) * sizes).astype(np.int64), sizes - 1)
    centres64[:, 0] = pts[first]
    valid[:, 0] = True
    min_d = _hamming(pts, centres64[gid, 0]).astype(np.float64)
    for c in range(1, k):
        csum = np.cumsum(min_d)
        total = np.add.reduceat(min_d, starts)
        offset = np.where(starts > 0, csum[np.maximum(starts - 1, 0)], 0.0)
        live = total > 0
        target = offset + rng.random(n_groups) * total
        pick = np.searchsorted(csum, target, side="right")
        pick = np.clip(pick, starts, starts + sizes - 1)
        centres64[live, c] = pts[pick[live]]
        valid[live, c] = True
        min_d = np.minimum(min_d, np.where(live[gid], _hamming(pts, centres64[gid, c]), min_d))
    labels = np.full(m, -1, dtype=np.int64)
    active = np.ones(n_groups, dtype=bool)
    invalid_penalty = np.where(valid, 0, _BIG).astype(np.int64)
    for _ in range(max_iter):
        sel = np.flatnonzero(active[gid])
        if not len(sel):
            break
        g = gid[sel]
        dist = _hamming_chunked(pts[sel], centres64[g]).astype(np.int64) + invalid_penalty[g]
        new = np.argmin(dist, axis=1)
        changed = new != labels[sel]
        labels[sel] = new
        group_changed = np.zeros(n_groups, dtype=bool)
        group_changed[g[changed]] = True
        active &= group_changed
        if not active.any():
            break
        upd = np.flatnonzero(active[gid])
        keys = gid[upd] * k + labels[upd]
        cent, counts = _majority(bits[upd], keys, n_groups * k)
        cent = cent.reshape(n_groups, k, DESCRIPTOR_BYTES)
        counts = counts.reshape(n_groups, k)
        refresh = active[:, None] & (counts > 0)
        centres64[refresh] = np.ascontiguousarray(cent[refresh]).view(np.uint64)
    return labels, np.ascontiguousarray(centres64).view(np.uint8).reshape(n_groups, k, DESCRIPTOR_BYTES), valid


def train_vocabulary(descriptors: np.ndarray, image_ids: np.ndarray, *, k: int = 10, depth: int = 5,
                     seed: int = 0, max_iter: int = 30, scoring: str = "L1_NORM",
                     weighting: str = "TF_IDF") -> Vocabulary:
    """DBoW2 hierarchical k-means over N ORB descriptors (module docstring).

    descriptors: (N, 32) uint8; image_ids: (N,) int, the training image each descriptor came from (for
    the IDF weights); k: branching factor; depth: L; seed: the one source of randomness; max_iter: Lloyd
    iterations per level at most (DBoW2 iterates to convergence; groups stop as soon as they converge).
    """
    desc = np.ascontiguousarray(descriptors, dtype=np.uint8)
    pts_all = _as_u64(desc)
    image_ids = np.asarray(image_ids).reshape(-1)
    if len(image_ids) != len(desc):
        raise ValueError(f"{len(desc)} descriptors but {len(image_ids)} image ids")
    if len(desc) < k:
        raise ValueError(f"need at least k={k} descriptors to train, got {len(desc)}")
    if not (2 <= k <= 20 and 1 <= depth <= 10):
        raise ValueError(f"k must be 2..20 and depth (L) 1..10, got k={k}, L={depth}")
    rng = np.random.default_rng(seed)
    bits_all = np.unpackbits(desc, axis=1)
    parent: list[np.ndarray] = [np.array([-1], dtype=np.int64)]
    node_desc: list[np.ndarray] = [np.zeros((1, DESCRIPTOR_BYTES), np.uint8)]
    n_nodes = 1
    node_of = np.zeros(len(desc), dtype=np.int64)   # each descriptor's node on the current level
    open_ = np.ones(len(desc), dtype=bool)          # descriptors whose node is still to be split
    for level in range(1, depth + 1):
        idx = np.flatnonzero(open_)
        if not len(idx):
            break
        idx = idx[np.argsort(node_of[idx], kind="stable")]
        groups, gid, sizes = np.unique(node_of[idx], return_inverse=True, return_counts=True)
        starts = np.searchsorted(gid, np.arange(len(groups)), side="left")
        slot = np.arange(len(idx)) - starts[gid]     # small groups: one child per descriptor, in order
        big = sizes > k
        centres = None
        if big.any():
            big_index = np.full(len(groups), -1, dtype=np.int64)
            big_index[big] = np.arange(int(big.sum()))
            sel = np.flatnonzero(big[gid])
            labels, centres, _ = _kmeans_groups(pts_all[idx[sel]], bits_all[idx[sel]], big_index[gid[sel]],
                                                int(big.sum()), k, rng, max_iter)
            slot[sel] = labels
        # New nodes numbered by parent id, then slot: parents always precede their children.
        pair = groups[gid] * k + slot
        uniq, first, inverse, counts = np.unique(pair, return_index=True, return_inverse=True, return_counts=True)
        up, uslot = uniq // k, uniq % k
        cdesc = desc[idx[first]].copy()
        if centres is not None:
            ug = np.searchsorted(groups, up)
            from_kmeans = big[ug]
            cdesc[from_kmeans] = centres[big_index[ug[from_kmeans]], uslot[from_kmeans]]
        node_of[idx] = n_nodes + inverse
        parent.append(up)
        node_desc.append(cdesc)
        n_nodes += len(uniq)
        open_ = np.zeros(len(desc), dtype=bool)
        if level < depth:
            open_[idx] = counts[inverse] > 1
    parent_arr = np.concatenate(parent).astype(np.int64)
    has_child = np.zeros(n_nodes, dtype=bool)
    has_child[parent_arr[1:]] = True
    is_leaf = ~has_child
    is_leaf[0] = False
    vocab = Vocabulary(k, depth, SCORING_TYPES.index(scoring), WEIGHTING_TYPES.index(weighting), parent_arr, is_leaf,
                       np.vstack(node_desc), np.zeros(n_nodes))
    return _with_idf(vocab, desc, image_ids)


def _with_idf(vocab: Vocabulary, descriptors: np.ndarray, image_ids: np.ndarray) -> Vocabulary:
    """Leaf weights ln(N_images / N_images_with_word), the words found by transform (setNodeWeights)."""
    words = vocab.words(descriptors)
    _, image_index = np.unique(image_ids, return_inverse=True)
    n_images = int(image_index.max()) + 1 if len(image_index) else 0
    pairs = np.unique(words * max(n_images, 1) + image_index)
    per_word = np.bincount(pairs // max(n_images, 1), minlength=vocab.n_words)
    idf = np.where(per_word > 0, np.log(n_images / np.maximum(per_word, 1)), 0.0)
    weights = np.zeros(vocab.n_nodes)
    weights[np.flatnonzero(vocab.is_leaf)] = idf
    return Vocabulary(vocab.k, vocab.depth, vocab.scoring, vocab.weighting, vocab.parent, vocab.is_leaf,
                      vocab.descriptors, weights)


# ----------------------------------------------------------------------------------- training data


class TrainingTerrain(BaseModel):
    """One terrain of the training set: a kind, its seed and parameters (terrains/)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    kind: str
    seed: int
    params: dict = Field(default_factory=dict)


def _default_terrains() -> tuple[TrainingTerrain, ...]:
    # Seeds differ from every shipped scenario's, so no test flies over its training images.
    return (TrainingTerrain(kind="boreal", seed=9101, params={"relief_m": 30.0}),
            TrainingTerrain(kind="forest_canopy", seed=9102),
            TrainingTerrain(kind="snow", seed=9103),
            TrainingTerrain(kind="water", seed=9104))


class TrainingSet(BaseModel):
    """What the vocabulary is trained on: per terrain, a waypoint mission at altitudes in
    altitudes_m (AGL) sampled at frames_per_terrain evenly spaced frames; images at render_scale of
    the camera mode, with the camera's default effects; at most max_descriptors (a seeded random
    subset) go into k-means."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    terrains: tuple[TrainingTerrain, ...] = Field(default_factory=_default_terrains)
    frames_per_terrain: int = Field(30, ge=1)
    altitudes_m: tuple[float, float] = (90.0, 260.0)
    camera_mode: str = "2028x1520"
    lens_mm: float = 6.0
    render_scale: float = Field(0.5, gt=0, le=1)
    n_features: int = Field(2000, ge=100)
    max_descriptors: int = Field(200_000, ge=1000)
    area_m: float = Field(800.0, gt=0, description="side of the square the waypoints lie in, metres")
    seed: int = 0


class VocabularyParams(BaseModel):
    """The tree: branching k, depth L (ORB-SLAM3 needs L >= 5: it groups features at level L - 4),
    k-means iteration cap and seed."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    k: int = Field(10, ge=2, le=20)
    depth: int = Field(5, ge=1, le=10)
    max_iter: int = Field(30, ge=1)
    seed: int = 0


def _training_scenario(terrain: TrainingTerrain, ts: TrainingSet, rng: np.random.Generator) -> dict:
    lo, hi = ts.altitudes_m
    n_wp, area = 6, ts.area_m / 2
    xy = rng.uniform(-area, area, size=(n_wp, 2))
    alts = rng.uniform(lo, hi, size=n_wp)
    points = [{"position_m": [float(x), float(y)], "altitude_m": float(a)} for (x, y), a in zip(xy, alts)]
    return {
        "name": f"vocab-train-{terrain.kind}-{terrain.seed}",
        "seed": int(rng.integers(0, 2**31 - 1)),
        "terrain": terrain.model_dump(),
        "trajectory": {"vehicle": "fixed_wing", "altitude_reference": "agl", "vertical_speed_mps": 10.0,
                       "start": {"position_m": [0.0, 0.0], "altitude_m": float(alts[-1]),
                                 "heading_deg": float(rng.uniform(0, 360)), "speed_mps": 30.0},
                       "segments": [{"kind": "waypoints", "name": "tour", "points": points, "bank_deg": 30.0}]},
        # One frame a second (30 m apart): consecutive frames see new ground, and frames are delivered
        # in order, as the camera's auto-exposure requires.
        "camera": {"mode": ts.camera_mode, "lens_mm": ts.lens_mm, "fps": 1.0, "render_scale": ts.render_scale,
                   "output": "grey"},
        "recording": {"enabled": False},
    }


def training_descriptors(ts: TrainingSet, progress: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Render the training frames and extract their ORB descriptors -> ((N, 32) uint8 descriptors,
    (N,) int64 image index). Deterministic for a given TrainingSet (same software stack)."""
    from harness.frame_source import FrameSource
    from harness.scenario import parse_scenario
    from nav_under_test.orb_features import OrbExtractor, OrbSettings

    rng = np.random.default_rng(ts.seed)
    extractor = OrbExtractor(OrbSettings(n_features=ts.n_features))
    all_desc, all_img = [], []
    image = 0
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(ts.terrains) * ts.frames_per_terrain, unit="frame", desc="vocab frames")
    for terrain in ts.terrains:
        scenario = parse_scenario(_training_scenario(terrain, ts, rng), f"<vocabulary training {terrain.kind}>")
        source = FrameSource(scenario)
        try:
            for sim in source.frames(0, ts.frames_per_terrain):
                img = sim.frame.image
                if img.ndim == 3:
                    import cv2

                    img = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
                feats = extractor.detect_and_compute(np.ascontiguousarray(img))
                all_desc.append(feats.descriptors)
                all_img.append(np.full(len(feats), image, dtype=np.int64))
                image += 1
                if bar is not None:
                    bar.update(1)
        finally:
            source.close()
    if bar is not None:
        bar.close()
    desc = np.concatenate(all_desc) if all_desc else np.zeros((0, DESCRIPTOR_BYTES), np.uint8)
    img = np.concatenate(all_img) if all_img else np.zeros(0, np.int64)
    if len(desc) > ts.max_descriptors:
        keep = np.sort(np.random.default_rng(ts.seed + 1).choice(len(desc), ts.max_descriptors, replace=False))
        desc, img = desc[keep], img[keep]
    return desc, img


# ----------------------------------------------------------------------------------- cache


def cache_dir() -> Path:
    """Where harness-trained vocabularies live: harness.cache_files.cache_root() / "vocab"
    (~/.cache/vo-harness/vocab unless $VO_HARNESS_CACHE or $XDG_CACHE_HOME say otherwise)."""
    return cache_root() / "vocab"


def cache_key(ts: TrainingSet, params: VocabularyParams) -> str:
    """SHA-256 (first 16 hex digits) of the training set, the parameters and the code version
    (VOCAB_CODE_VERSION: bumped whenever the trained output changes for the same inputs)."""
    blob = json.dumps({"training": ts.model_dump(mode="json"), "params": params.model_dump(mode="json"),
                       "code_version": VOCAB_CODE_VERSION}, sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


@dataclass(frozen=True)
class TrainedVocabulary:
    """A vocabulary file and how it came to be. meta: the sidecar JSON (training set, parameters,
    nodes, words, descriptors, images, seconds per stage); trained: False when it came from the cache."""

    path: Path
    meta: dict
    trained: bool


def train_to_file(path: str | Path, ts: TrainingSet = TrainingSet(), params: VocabularyParams = VocabularyParams(),
                  progress: bool = False) -> dict:
    """Render, extract, cluster and write ``path`` (atomically) plus ``path``.json; returns the meta."""
    path = Path(path)
    t0 = time.perf_counter()
    desc, img = training_descriptors(ts, progress=progress)
    t1 = time.perf_counter()
    if len(desc) < params.k:
        raise HarnessError(f"vocabulary training: only {len(desc)} ORB descriptors in the training frames")
    vocab = train_vocabulary(desc, img, k=params.k, depth=params.depth, seed=params.seed, max_iter=params.max_iter)
    t2 = time.perf_counter()
    vocab.write(path)
    t3 = time.perf_counter()
    meta = {"schema": "vo-harness.vocabulary/1", "file": path.name, "k": vocab.k, "L": vocab.depth,
            "scoring": SCORING_TYPES[vocab.scoring], "weighting": WEIGHTING_TYPES[vocab.weighting],
            "nodes": vocab.n_nodes, "words": vocab.n_words, "descriptors": int(len(desc)),
            "images": int(len(np.unique(img))), "bytes": path.stat().st_size,
            "seconds": {"frames_and_orb": t1 - t0, "kmeans": t2 - t1, "write": t3 - t2},
            "training": ts.model_dump(mode="json"), "params": params.model_dump(mode="json"),
            "code_version": VOCAB_CODE_VERSION}
    write_text_atomic(path.with_name(path.name + ".json"), json.dumps(meta, indent=2) + "\n")
    return meta


def cached_vocabulary(ts: TrainingSet = TrainingSet(), params: VocabularyParams = VocabularyParams(), *,
                      force: bool = False, progress: bool = False) -> TrainedVocabulary:
    """The harness-trained vocabulary for (ts, params): from the cache, or trained into it once (other
    processes wait on a lock file instead of training too)."""
    key = cache_key(ts, params)
    folder = cache_dir()
    path = folder / f"orbvoc-k{params.k}L{params.depth}-{key}.txt"
    side = path.with_name(path.name + ".json")
    with file_lock(folder / f".{key}.lock"):
        if not force and path.is_file() and side.is_file():
            return TrainedVocabulary(path, json.loads(side.read_text()), False)
        meta = train_to_file(path, ts, params, progress=progress)
    return TrainedVocabulary(path, meta, True)


def resolve_vocabulary(explicit: str | os.PathLike | None = None, *, train: bool = True) -> Path:
    """The vocabulary file a run uses: ``explicit`` (a scenario's or ``--vocabulary`` path), else
    $PYORBSLAM3_VOCAB, else the cached harness-trained one (trained now if missing and ``train``).
    HarnessError when a named file does not exist or is not a DBoW2 text vocabulary (its header)."""
    for origin, value in (("vocabulary", explicit), ("PYORBSLAM3_VOCAB", os.environ.get("PYORBSLAM3_VOCAB"))):
        if value:
            path = Path(value).expanduser()
            if not path.is_file():
                raise HarnessError(f"{origin}: {path}: no such vocabulary file")
            read_header(path)
            return path
    if not train:
        ts, params = TrainingSet(), VocabularyParams()
        path = cache_dir() / f"orbvoc-k{params.k}L{params.depth}-{cache_key(ts, params)}.txt"
        if not path.is_file():
            raise HarnessError(f"no vocabulary: {path} is not trained yet (run `harness vocab train`)")
        return path
    return cached_vocabulary().path


def vocabulary_stats(v: Vocabulary) -> dict:
    """Nodes, words and the leaves' depth histogram of a vocabulary."""
    depth = np.zeros(v.n_nodes, dtype=np.int64)
    for i in range(1, v.n_nodes):  # parents precede children
        depth[i] = depth[v.parent[i]] + 1
    leaf_depth = depth[v.is_leaf]
    return {"k": v.k, "L": v.depth, "nodes": v.n_nodes, "words": v.n_words,
            "leaf_depths": {int(d): int(c) for d, c in zip(*np.unique(leaf_depth, return_counts=True))},
            "max_fill": float(v.n_words / max(1, v.k ** v.depth)), "log10_capacity": math.log10(max(v.k, 2)) * v.depth}
