"""Scoring: associate, align, and measure an estimated trajectory against ground truth.

Pure numerics on arrays (files live in harness/trajectory_files.py, the gate in harness/gate.py).
``evaluate(gt, est, options)`` returns the documented, stable JSON object of docs/scoring.md;
every choice that decides a number is stored in its "options" block.

Modules, one concept each: association, alignment, metrics, rpe, kitti, protocols, drift_model,
result.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from harness.geometry import matrix_from_quat_xyzw
from harness.poses import StampedPoses
from harness.scoring.alignment import (ALIGN_METHODS, ATTITUDE_METHODS, FRAME_STRATEGIES, Alignment, PoseSet,
                                       as_matrix3, fit_alignment, umeyama)
from harness.scoring.association import ASSOC_METHODS, ASSOC_MODES, Association, CoverageError, associate
from harness.scoring.drift_model import BASELINE_SIGMA_M, DEFAULT_HORIZONS, drift_model
from harness.scoring.kitti import DEFAULT_LENGTHS_M, kitti_drift, windowed_drift
from harness.scoring.metrics import ape_summary, rotation_errors_deg
from harness.scoring.protocols import SegmentSpec, protocol_markdown, protocol_table, segment_metrics
from harness.scoring.result import plain, stats
from harness.scoring.rpe import RPE_PAIRS_FROM, RPE_UNITS, relative_errors, rpe_pairs

__all__ = [
    "ScoreOptions", "evaluate", "aligned_pairs", "AlignedPairs", "CoverageError", "SegmentSpec",
    "protocol_markdown", "umeyama", "associate", "SCHEMA",
]

#: The "schema" value of every score dict; bumped on any incompatible change of its layout.
SCHEMA = "vo-harness.score/1"


def _choice(name: str, value, choices) -> None:
    if value not in choices:
        raise ValueError(f"score option {name}: {value!r} is not one of {', '.join(map(str, choices))}")


@dataclass(frozen=True)
class ScoreOptions:
    """Every choice that decides a score (docs/scoring.md, "options"). Units: s, m, frames.

    assoc: "time" | "key" | "index"; assoc_mode: "one_to_one" | "nearest" (evo's many-to-one);
    t_max_diff, t_offset: s; min_coverage: matched / ground-truth poses below which evaluate
    refuses (CoverageError) unless force; align: see alignment.ALIGN_METHODS; align_frames +
    n_align + align_seed: which frames estimate it (n_align with "all" means the first n, as evo's
    --n_to_align); attitude: "position" | "procrustes"; m_fix / m_fix_body: fixed axis corrections
    (a name from alignment.M_FIX or a 3x3 matrix) left / right of the raw rotations;
    rpe_*: evo's RPE options; kitti_lengths (m) and kitti_step (poses); drift_lengths (m) and
    drift_stride (poses) for eq. 13; segments + segment_align for the protocols; drift_horizons
    (steps) and drift_baseline_sigma (m per step) for the drift model.
    """

    assoc: str = "time"
    assoc_mode: str = "one_to_one"
    t_max_diff: float = 0.01
    t_offset: float = 0.0
    min_coverage: float = 0.5
    force: bool = False
    align: str = "se3"
    align_frames: str = "all"
    n_align: int | None = None
    align_seed: int = 0
    attitude: str = "position"
    m_fix: object = None
    m_fix_body: object = None
    rpe_delta: float = 1.0
    rpe_unit: str = "frames"
    rpe_pairs_from: str = "estimate"
    rpe_all_pairs: bool = False
    rpe_rel_tol: float = 0.1
    kitti_lengths: tuple = DEFAULT_LENGTHS_M
    kitti_step: int = 10
    drift_lengths: tuple = DEFAULT_LENGTHS_M
    drift_stride: int = 1
    segments: tuple = ()
    segment_align: str = "sim3"
    drift_horizons: tuple = DEFAULT_HORIZONS
    drift_baseline_sigma: float = BASELINE_SIGMA_M

    def __post_init__(self) -> None:
        _choice("assoc", self.assoc, ASSOC_METHODS)
        _choice("assoc_mode", self.assoc_mode, ASSOC_MODES)
        _choice("align", self.align, ALIGN_METHODS)
        _choice("segment_align", self.segment_align, ALIGN_METHODS)
        _choice("align_frames", self.align_frames, FRAME_STRATEGIES)
        _choice("attitude", self.attitude, ATTITUDE_METHODS)
        _choice("rpe_unit", self.rpe_unit, RPE_UNITS)
        _choice("rpe_pairs_from", self.rpe_pairs_from, RPE_PAIRS_FROM)
        for name in ("t_max_diff", "min_coverage", "rpe_rel_tol", "drift_baseline_sigma"):
            value = getattr(self, name)
            number = isinstance(value, (int, float)) and not isinstance(value, bool)
            if not (number and value >= 0 and np.isfinite(value)):
                raise ValueError(f"score option {name}: expected a finite number >= 0, got {value!r}")
        if not (isinstance(self.t_offset, (int, float)) and np.isfinite(self.t_offset)):
            raise ValueError(f"score option t_offset: expected a finite number of seconds, got {self.t_offset!r}")
        if not (isinstance(self.rpe_delta, (int, float)) and self.rpe_delta > 0):
            raise ValueError(f"score option rpe_delta: expected a number > 0, got {self.rpe_delta!r}")
        if self.rpe_unit == "frames" and float(self.rpe_delta) != int(self.rpe_delta):
            raise ValueError(f"score option rpe_delta: must be a whole number of frames, got {self.rpe_delta!r}")
        for name in ("kitti_step", "drift_stride", "align_seed"):
            value = getattr(self, name)
            least = 0 if name == "align_seed" else 1
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < least:
                raise ValueError(f"score option {name}: expected an integer >= {least}, got {value!r}")
        if self.n_align is not None and (not isinstance(self.n_align, (int, np.integer)) or self.n_align < 1):
            raise ValueError(f"score option n_align: expected an integer >= 1 or null, got {self.n_align!r}")
        if self.align_frames not in ("all",) and self.n_align is None:
            raise ValueError(f"score option align_frames={self.align_frames!r} needs n_align")
        if self.align_frames == "all" and self.n_align is not None:
            object.__setattr__(self, "align_frames", "first")  # evo --n_to_align N: the first N
        for name in ("kitti_lengths", "drift_lengths"):
            values = tuple(float(v) for v in getattr(self, name))
            if any(not (v > 0 and np.isfinite(v)) for v in values):
                raise ValueError(f"score option {name}: lengths must be finite and > 0 m, got {list(values)}")
            object.__setattr__(self, name, values)
        horizons = tuple(int(v) for v in self.drift_horizons)
        if any(v < 1 for v in horizons):
            raise ValueError(f"score option drift_horizons: steps must be >= 1, got {list(horizons)}")
        object.__setattr__(self, "drift_horizons", horizons)
        segs = tuple(SegmentSpec.from_value(s) for s in self.segments)
        names = [s.name for s in segs]
        if len(set(names)) != len(names):
            raise ValueError(f"score option segments: names must be unique, got {names}")
        object.__setattr__(self, "segments", segs)
        for name in ("m_fix", "m_fix_body"):
            value = getattr(self, name)
            as_matrix3(value)  # validates
            if value is not None and not isinstance(value, str):
                object.__setattr__(self, name, tuple(tuple(float(x) for x in row) for row in np.asarray(value, float)))

    def to_dict(self) -> dict:
        """Plain JSON dict of every option (the score's "options" block)."""
        out = {}
        for f in fields(self):
            value = getattr(self, f.name)
            out[f.name] = [s.to_dict() for s in value] if f.name == "segments" else plain(value)
        return out

    @classmethod
    def from_dict(cls, data: dict | None) -> "ScoreOptions":
        """Build from a plain dict (a gate profile's ``score:`` block, a score's "options").

        Raises ValueError naming an unknown key."""
        data = dict(data or {})
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown score option(s): {', '.join(unknown)} (known: {', '.join(sorted(known))})")
        return cls(**data)

    def replace(self, **changes) -> "ScoreOptions":
        """A copy with some options changed (validated again)."""
        data = {f.name: getattr(self, f.name) for f in fields(self)}
        data.update(changes)
        return ScoreOptions(**data)


@dataclass(frozen=True)
class AlignedPairs:
    """The M associated poses after alignment: gt_t (M,) s; gt_xyz, est_xyz (M, 3) m (world);
    gt_rot, est_rot (M, 3, 3) world_from_body; est_xyz_raw/est_rot_raw before alignment."""

    gt_t: np.ndarray
    gt_xyz: np.ndarray
    gt_rot: np.ndarray
    est_xyz: np.ndarray
    est_rot: np.ndarray
    est_xyz_raw: np.ndarray
    est_rot_raw: np.ndarray
    association: Association
    alignment: Alignment
    warnings: tuple = field(default=())


def _rotations(quat_xyzw: np.ndarray) -> np.ndarray:
    return matrix_from_quat_xyzw(quat_xyzw) if len(quat_xyzw) else np.zeros((0, 3, 3))


def aligned_pairs(gt: StampedPoses, est: StampedPoses, options: ScoreOptions | None = None) -> AlignedPairs:
    """Associate and align ``est`` to ``gt`` as evaluate() does. Raises CoverageError (a
    ValueError) below min_coverage unless force, and ValueError for degenerate input."""
    opt = options or ScoreOptions()
    warnings: list[str] = []
    if len(gt) == 0:
        raise ValueError("the ground truth has no poses")
    if len(est) == 0:
        raise ValueError("the estimate has no poses")
    if gt.frame != est.frame and opt.align in ("none",):
        warnings.append(f"frames differ (ground truth {gt.frame!r}, estimate {est.frame!r}) and align is 'none'")
    assoc = associate(gt, est, opt.assoc, opt.assoc_mode, opt.t_max_diff, opt.t_offset)
    if len(assoc) == 0:
        raise CoverageError(f"no pose of the estimate could be associated with the ground truth "
                            f"(assoc={opt.assoc}, t_max_diff={opt.t_max_diff} s, t_offset={opt.t_offset} s)")
    if assoc.ratio < opt.min_coverage:
        msg = (f"coverage {assoc.ratio:.3f} ({len(assoc)} of {assoc.n_gt} ground-truth poses matched) is below "
               f"min_coverage {opt.min_coverage:g}")
        if not opt.force:
            raise CoverageError(msg + "; pass force (--force) to score anyway")
        warnings.append(msg + " (scored anyway: force)")
    gi, ei = assoc.gt_index, assoc.est_index
    g = PoseSet(gt.xyz_m[gi], _rotations(gt.quat_xyzw[gi]))
    e = PoseSet(est.xyz_m[ei], _rotations(est.quat_xyzw[ei]))
    al = fit_alignment(g, e, opt.align, opt.align_frames, opt.n_align, opt.align_seed, opt.attitude,
                       opt.m_fix, opt.m_fix_body)
    warnings.extend(al.warnings)
    xyz_a, rot_a = al.apply(e.xyz, e.rot)
    return AlignedPairs(gt.t_s[gi], g.xyz, g.rot, xyz_a, rot_a, e.xyz, e.rot, assoc, al, tuple(warnings))


def _segment_aligner(opt: ScoreOptions):
    def align(gt_xyz, gt_rot, est_xyz, est_rot):
        al = fit_alignment(PoseSet(gt_xyz, gt_rot), PoseSet(est_xyz, est_rot), opt.segment_align, "all", None,
                           opt.align_seed, opt.attitude, opt.m_fix, opt.m_fix_body)
        xyz, rot = al.apply(est_xyz, est_rot)
        return xyz, rot, al.scale
    return align


def _nl_metrics(gt: StampedPoses, nl_estimates: dict, opt: ScoreOptions) -> dict:
    specs = {s.name: s for s in opt.segments}
    out = {}
    for name, run in nl_estimates.items():
        if name not in specs:
            raise ValueError(f"NL run {name!r} names no segment (segments: {', '.join(specs) or 'none'})")
        spec = specs[name]
        gt_seg = gt.subset(spec.mask(gt.t_s, gt.xyz_m[:, 2]))
        try:
            seg_opt = opt.replace(align=opt.segment_align, align_frames="all", n_align=None, min_coverage=0.0)
            pairs = aligned_pairs(gt_seg, run, seg_opt)
            out[name] = {**segment_metrics(pairs.gt_xyz, pairs.gt_rot, pairs.est_xyz, pairs.est_rot),
                         "scale": pairs.alignment.scale, "coverage": pairs.association.ratio}
        except ValueError as exc:
            out[name] = {"frames": 0, "error": str(exc)}
    return out


def evaluate(gt: StampedPoses, est: StampedPoses, options: ScoreOptions | None = None, *,
             nl_estimates: dict | None = None) -> dict:
    """Score ``est`` against ``gt``; returns the plain JSON dict documented in docs/scoring.md.

    gt, est: StampedPoses world_from_body (m, s). nl_estimates: optional segment name ->
    StampedPoses of that segment flown as its own run (protocol NL).
    Raises CoverageError / ValueError for input that cannot be scored (the CLI turns these into
    one-line errors); problems that still allow a score are listed under "warnings".
    """
    opt = options or ScoreOptions()
    p = aligned_pairs(gt, est, opt)
    warnings = list(p.warnings)
    ape = ape_summary(p.gt_xyz, p.gt_rot, p.est_xyz, p.est_rot)

    i, j = rpe_pairs(p.gt_xyz, p.est_xyz, opt.rpe_delta, opt.rpe_unit, opt.rpe_pairs_from, opt.rpe_all_pairs,
                     opt.rpe_rel_tol)
    rpe_t, rpe_r = relative_errors(p.gt_xyz, p.gt_rot, p.est_xyz, p.est_rot, i, j)
    if len(i) == 0:
        warnings.append(f"RPE: delta {opt.rpe_delta:g} {opt.rpe_unit} produced no pose pairs")

    kitti_rows, kitti_pooled = kitti_drift(p.gt_xyz, p.gt_rot, p.est_xyz, p.est_rot, opt.kitti_lengths, opt.kitti_step)
    drift_rows = windowed_drift(p.gt_xyz, p.est_xyz, opt.drift_lengths, opt.drift_stride)

    masks = {s.name: s.mask(p.gt_t, p.gt_xyz[:, 2]) for s in opt.segments}
    protocols = None
    if opt.segments:
        nl = _nl_metrics(gt, nl_estimates, opt) if nl_estimates else None
        rows = protocol_table(p.gt_t, p.gt_xyz, p.gt_rot, p.est_xyz_raw, p.est_rot_raw, p.est_xyz, p.est_rot,
                              opt.segments, _segment_aligner(opt), nl)
        protocols = {"segment_align": opt.segment_align, "segments": rows}
        warnings.extend(f"segment {r['name']!r}: LR not scored: {r['LR']['error']}" for r in rows if "error" in r["LR"])
    elif nl_estimates:
        raise ValueError("NL runs were given but no segments are defined")

    final_err = float(np.linalg.norm(p.est_xyz[-1] - p.gt_xyz[-1]))
    final_rot = float(rotation_errors_deg(p.gt_rot[-1:], p.est_rot[-1:])[0])
    score = {
        "schema": SCHEMA,
        "coverage": p.association.coverage(),
        "alignment": p.alignment.to_dict(),
        **ape,
        "rpe": {"delta": float(opt.rpe_delta), "unit": opt.rpe_unit, "pairs_from": opt.rpe_pairs_from,
                "all_pairs": bool(opt.rpe_all_pairs), "rel_tol": float(opt.rpe_rel_tol), "pairs": int(len(i))},
        "rpe_trans": stats(rpe_t),
        "rpe_rot_deg": stats(rpe_r),
        "kitti": kitti_rows,
        "kitti_pooled": kitti_pooled,
        "drift": drift_rows,
        "drift_model": drift_model(p.gt_t, p.gt_xyz, p.est_xyz, masks, opt.drift_horizons, opt.drift_baseline_sigma),
        "protocols": protocols,
        "final": {"t_s": float(p.gt_t[-1]), "ape_trans_m": final_err, "ape_rot_deg": final_rot},
        "warnings": warnings,
        "options": opt.to_dict(),
    }
    return plain(score)
