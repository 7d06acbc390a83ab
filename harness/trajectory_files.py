"""Trajectory files on disk: TUM (``t x y z qx qy qz qw``), EuRoC (ASL csv), KITTI (3x4 rows).

Writers go through a temporary file and a rename, so a crash never leaves half a file.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from harness.poses import StampedPoses


def _atomic_write_text(path: Path, text: str) -> None:
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_tum(path: str | Path, poses: StampedPoses) -> None:
    """Write ``poses`` as TUM text: one line ``t x y z qx qy qz qw`` per pose (s, m, unit quaternion)."""
    rows = np.column_stack([poses.t_s, poses.xyz_m, poses.quat_xyzw])
    lines = ["# t_s x_m y_m z_m qx qy qz qw  frame=" + poses.frame]
    lines += [" ".join(f"{v:.9f}" if i == 0 else f"{v:.9g}" for i, v in enumerate(row)) for row in rows]
    _atomic_write_text(Path(path), "\n".join(lines) + "\n")
