"""Bookmarks: the frames of a run worth jumping to first (pure; no rerun, no files).

Kinds, in the order a person asks "what went wrong":

- ``worst_error``: the frame of the largest position error (the score's headline alignment);
- ``navigator_failed``: the frame in flight when the navigator crashed, hung or exited;
- ``tracking_lost``: each frame where tracking went from OK to RECENTLY_LOST / LOST / NO_OUTPUT (frames a
  real-time navigator dropped, a newer frame replacing them before it started on them, are passed over:
  OK, DROPPED, OK is no loss);
- ``reset``: each frame where the navigator's reset_counter changed (its odometry frame jumped);
- ``link_check``: for each MAVLink check that failed or warned, the first offending sample.

A bookmark names a frame on the recording's ``frame`` timeline; report.md, report.html and the
recording's ``/bookmarks`` log list them, and ``harness open RUN_DIR --bookmark N`` opens the recording
there (docs/recording.md).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

KINDS = ("worst_error", "navigator_failed", "tracking_lost", "reset", "link_check")
#: tracking states that count as lost (harness.run.runner's per-frame states; DROPPED, a real-time frame the
#: navigator never started on, is no state of its tracking and is passed over)
LOST_STATES = frozenset({"RECENTLY_LOST", "LOST", "NO_OUTPUT"})
#: at most this many bookmarks of one kind (a navigator that loses track every other frame)
MAX_PER_KIND = 50


@dataclass(frozen=True)
class Bookmark:
    """kind: one of KINDS; frame: index on the ``frame`` timeline; t_s: mission s (exposure middle);
    label: one line saying what happened there; level: "ERROR" / "WARN" / "INFO" (the TextLog level)."""

    kind: str
    frame: int
    t_s: float
    label: str
    level: str = "WARN"

    def to_dict(self) -> dict:
        return asdict(self)


def _nearest_frame(frame_t_s: np.ndarray, t_s: float) -> int:
    """Index of the frame whose time is nearest ``t_s`` ((N,) increasing frame times, s)."""
    i = int(np.clip(np.searchsorted(frame_t_s, t_s), 1, len(frame_t_s) - 1)) if len(frame_t_s) > 1 else 0
    if i > 0 and abs(frame_t_s[i - 1] - t_s) <= abs(frame_t_s[i] - t_s):
        i -= 1
    return i


def find_bookmarks(frames: list[dict], *, error_frame: np.ndarray | None = None, error_m: np.ndarray | None = None,
                   sink_report: dict | None = None, failure: dict | None = None,
                   frame_t_s: np.ndarray | None = None) -> list[Bookmark]:
    """The run's bookmarks, sorted by frame (worst error first on a tie).

    frames: the runner's per-frame rows in order ({"index", "t_s", "state", "reset_counter"}).
    error_frame, error_m: (M,) frame indices and position errors (m) of the scored pairs.
    sink_report: the MAVLink sink's report (its checks' status and first offender).
    failure: the navigator failure ({"kind", "message"}), at the frame after the last one flown.
    frame_t_s: (N,) every scheduled frame's time, s (to place the link's samples and a failure).
    """
    out: list[Bookmark] = []
    t_of = {int(r["index"]): float(r["t_s"]) for r in frames}
    times = np.asarray(frame_t_s if frame_t_s is not None else [r["t_s"] for r in frames], dtype=float)

    def time_of(index: int) -> float:
        if index in t_of:
            return t_of[index]
        return float(times[index]) if 0 <= index < len(times) else float("nan")

    if error_m is not None and len(error_m):
        k = int(np.argmax(error_m))
        f = int(error_frame[k])
        out.append(Bookmark("worst_error", f, time_of(f), f"largest position error {float(error_m[k]):.2f} m",
                            "ERROR"))
    if failure:
        f = int(frames[-1]["index"]) + 1 if frames else 0
        f = min(f, len(times) - 1) if len(times) else f
        first_line = str(failure.get("message", "")).splitlines()[0] if failure.get("message") else ""
        out.append(Bookmark("navigator_failed", f, time_of(f), f"navigator {failure.get('kind', 'failed')}: {first_line}",
                            "ERROR"))
    lost, resets = [], []
    prev_state, prev_reset = None, None
    for r in frames:
        state, reset = r.get("state"), r.get("reset_counter")
        if state == "DROPPED":
            continue
        if state in LOST_STATES and prev_state == "OK":
            lost.append(Bookmark("tracking_lost", int(r["index"]), float(r["t_s"]), f"tracking {state} (was OK)"))
        if reset is not None and prev_reset is not None and reset != prev_reset:
            resets.append(Bookmark("reset", int(r["index"]), float(r["t_s"]),
                                   f"navigator reset: reset_counter {prev_reset} -> {reset}"))
        prev_state = state
        prev_reset = reset if reset is not None else prev_reset
    out += lost[:MAX_PER_KIND] + resets[:MAX_PER_KIND]
    for name, check in ((sink_report or {}).get("checks") or {}).items():
        status = check.get("status")
        if status not in ("fail", "warn"):
            continue
        first = check.get("first") or {}
        t = first.get("t_msg_s")
        if not isinstance(t, (int, float)) or not math.isfinite(t):
            t = first.get("t_s")
        if not isinstance(t, (int, float)) or not math.isfinite(t) or not len(times):
            continue
        f = _nearest_frame(times, float(t))
        out.append(Bookmark("link_check", f, float(times[f]),
                            f"mavlink.{name} {status.upper()} from here: {check.get('summary', '')}",
                            "ERROR" if status == "fail" else "WARN"))
    order = {k: i for i, k in enumerate(KINDS)}
    return sorted(out, key=lambda b: (b.frame, order[b.kind]))


def bookmark_fragment(b: Bookmark) -> str:
    """rerun's URL fragment for this bookmark's time (``#when=frame@N``; see docs/recording.md for where the
    viewer honours it)."""
    return f"#when=frame@{b.frame}"


def open_command(run_dir: str | None, index: int) -> str:
    """The command that opens a run's recording at its bookmark ``index`` (1-based) in rerun's viewer."""
    return f"harness open {run_dir or '.'} --bookmark {index}"
