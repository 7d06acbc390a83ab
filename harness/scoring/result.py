"""Plain, JSON-serialisable results: the score dict is built from these helpers only.

Every value that leaves the scoring package is a Python ``float``/``int``/``bool``/``str``/``None``,
a list or a dict of those; NaN and infinities become ``None`` (JSON ``null``), so
``json.dumps(score, allow_nan=False)`` always succeeds.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

#: The keys of every statistics block, in order (docs/scoring.md, "stats").
STAT_KEYS = ("rmse", "mean", "median", "std", "min", "max", "p95", "n")


def plain(obj: Any) -> Any:
    """Convert numpy scalars/arrays, tuples and nested containers into plain JSON types.

    NaN and +-inf become None. Dict keys become strings.
    """
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        value = float(obj)
        return value if math.isfinite(value) else None
    if isinstance(obj, np.ndarray):
        return plain(obj.tolist())
    if isinstance(obj, dict):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [plain(v) for v in obj]
    raise TypeError(f"plain(): cannot serialise {type(obj).__name__}")


def stats(values: np.ndarray) -> dict:
    """(N,) errors -> {"rmse","mean","median","std","min","max","p95","n"} as plain floats.

    rmse = sqrt(mean(e^2)); std is the population std (ddof=0), as evo, rpg and numpy's default;
    p95 is numpy's linear-interpolation 95th percentile. Non-finite entries are ignored and
    counted out of n. An empty input gives n = 0 and None everywhere else.
    """
    e = np.asarray(values, dtype=float).reshape(-1)
    e = e[np.isfinite(e)]
    if e.size == 0:
        return {k: (0 if k == "n" else None) for k in STAT_KEYS}
    return {
        "rmse": math.sqrt(float(np.mean(np.power(e, 2)))),
        "mean": float(np.mean(e)),
        "median": float(np.median(e)),
        "std": float(np.std(e)),
        "min": float(np.min(e)),
        "max": float(np.max(e)),
        "p95": float(np.percentile(e, 95)),
        "n": int(e.size),
    }


def matrix(m: np.ndarray) -> list[list[float]]:
    """(R, C) array -> nested list of plain floats (row-major)."""
    return [[float(v) for v in row] for row in np.asarray(m, dtype=float)]
