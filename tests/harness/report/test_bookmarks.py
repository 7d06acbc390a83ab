"""Bookmarks: the frames of a run to look at first, found from its per-frame rows, errors, link and failure."""

import numpy as np

from harness.report.bookmarks import Bookmark, bookmark_fragment, find_bookmarks, open_command


def _frames(states, resets=None):
    resets = resets or [0] * len(states)
    return [{"index": i, "t_s": i / 30.0, "state": s, "reset_counter": r} for i, (s, r) in enumerate(zip(states, resets))]


def test_worst_error_losses_resets_link_checks_and_a_failure_are_found_in_frame_order():
    states = ["NOT_INITIALIZED"] * 2 + ["OK"] * 5 + ["RECENTLY_LOST", "LOST"] + ["OK"] * 3 + ["NO_OUTPUT"]
    resets = [0] * 9 + [1] * 4
    err_frame = np.arange(2, 12)
    err = np.array([0.1, 0.2, 0.3, 0.2, 5.0, 0.4, 0.5, 0.6, 0.7, 0.8])
    sink = {"checks": {"latency": {"status": "fail", "summary": "late", "first": {"t_msg_s": 3.05 / 30, "t_s": 0.2}},
                       "covariance": {"status": "warn", "summary": "small", "first": {"t_msg_s": "NaN", "t_s": 4.0 / 30}},
                       "rate_gaps": {"status": "pass", "first": {"t_msg_s": 0.0}}}}
    marks = find_bookmarks(_frames(states, resets), error_frame=err_frame, error_m=err, sink_report=sink,
                           failure={"kind": "crash", "message": "segfault\ntrace"}, frame_t_s=np.arange(20) / 30.0)
    got = [(b.kind, b.frame) for b in marks]
    assert got == [("link_check", 3), ("link_check", 4), ("worst_error", 6), ("tracking_lost", 7), ("reset", 9),
                   ("tracking_lost", 12), ("navigator_failed", 13)]
    worst = marks[2]
    assert worst.label == "largest position error 5.00 m" and worst.level == "ERROR" and worst.t_s == 6 / 30.0
    assert marks[0].label.startswith("mavlink.latency FAIL") and marks[0].level == "ERROR"
    assert marks[1].level == "WARN"  # covariance warned: its NaN message time falls back to the arrival
    assert marks[-1].label == "navigator crash: segfault" and marks[-1].t_s == 13 / 30.0
    assert "reset_counter 0 -> 1" in marks[4].label


def test_a_clean_run_has_only_its_worst_error_and_links_name_the_frame():
    marks = find_bookmarks(_frames(["OK"] * 5), error_frame=np.arange(5), error_m=np.array([0, 1, 3, 2, 1.0]))
    assert marks == [Bookmark("worst_error", 2, 2 / 30.0, "largest position error 3.00 m", "ERROR")]
    assert bookmark_fragment(marks[0]) == "#when=frame@2"
    assert open_command("runs/demo", 1) == "harness open runs/demo --bookmark 1"
    assert find_bookmarks([]) == []


def test_frames_a_realtime_navigator_dropped_are_no_tracking_loss():
    # OK, DROPPED, OK: the navigator never started on the dropped frame, its tracking never changed;
    # OK, DROPPED, LOST: lost where the navigator said so, not where it skipped a frame
    states = ["OK", "OK", "DROPPED", "OK", "DROPPED", "DROPPED", "LOST", "OK"]
    marks = find_bookmarks(_frames(states), frame_t_s=np.arange(8) / 30.0)
    assert [(b.kind, b.frame) for b in marks] == [("tracking_lost", 6)]
    assert marks[0].label == "tracking LOST (was OK)"
