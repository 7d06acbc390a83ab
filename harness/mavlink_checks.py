"""The sink's checks: what ArduPilot's EKF3 would make of the vision messages received, one by one.

Pure functions of a :class:`LinkView` (the received rows, the link's counters, the sink's config and,
optionally, ground truth) returning a :class:`CheckResult`. Each check names its count of offending
messages, the first of them (a row index; the report turns it into the message and its time), what
ArduPilot does (with the research note's source lines) and pass / warn / fail / skip. The registry
:data:`CHECKS` keeps the order of the report. See docs/mavlink.md.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import cached_property
from typing import Callable

import numpy as np

from harness.frame_diagnosis import FrameDiagnosis, diagnose_frames
from harness.geometry import matrix_from_quat_xyzw
from harness.jitter_correction import corrected_times_us
from harness.mavlink_config import COMPID_AUTOPILOT, SinkConfig
from harness.mavlink_records import POSE_MESSAGE_IDS, TIMESTAMPED_MESSAGE_IDS, Records
from harness.mavlink_wire import (MSG_ATT_POS_MOCAP, MSG_GLOBAL_VISION_POSITION_ESTIMATE, MSG_ODOMETRY,
                                  MSG_VISION_POSITION_DELTA, MSG_VISION_POSITION_ESTIMATE,
                                  MSG_VISION_SPEED_ESTIMATE, VISION_MESSAGE_IDS, mavlink2)
from harness.poses import StampedPoses

STATUSES = ("pass", "warn", "fail", "skip")
#: ArduPilot constants (research note §2).
HEALTH_TIMEOUT_S = 0.300          # AP_VISUALODOM_TIMEOUT_MS
EKF_MIN_INTERVAL_S = 0.020        # extNavIntervalMin_ms
JITTER_MAX_LAG_MS = 500           # JitterCorrection default max lag
CLAMPED_LAG_FRACTION = 0.8        # a lag this close to the maximum counts as clamped (transport jitter aside)
POS_ERR_MAX_M = 100.0
ANG_ERR_MAX_RAD = 1.5
VISO_DELAY_MAX_MS = 250.0
MAV_FRAME_LOCAL_FRD = mavlink2.MAV_FRAME_LOCAL_FRD    # 20
MAV_FRAME_BODY_FRD = mavlink2.MAV_FRAME_BODY_FRD      # 12
#: The harness's own thresholds.
TIME_BASE_TOLERANCE_S = 5.0       # |median(arrival - message time)| beyond this: another time base
FUTURE_TOLERANCE_S = 0.001        # a message time this far after its arrival comes "from the future"
LATENCY_PASS_MS, LATENCY_WARN_MS = 20.0, 50.0
QUAT_NORM_TOLERANCE = 1e-3
VELOCITY_REL_TOLERANCE = 0.35
MOVING_SPEED_M_S = 0.5
GLOBAL_VPE_MAX_LOCAL_M = 1e5      # larger x/y in GLOBAL_VISION_POSITION_ESTIMATE look like lat/lon


def message_name(msgid: int) -> str:
    """'VISION_POSITION_ESTIMATE' for 102, 'UNKNOWN_<id>' for an id outside the dialect."""
    cls = mavlink2.mavlink_map.get(int(msgid))
    return cls.msgname if cls is not None else f"UNKNOWN_{int(msgid)}"


@dataclass(frozen=True)
class LinkStats:
    """The sink's counters outside the per-message rows (all plain, JSON-serialisable values).

    datagrams: UDP datagrams received. messages: intact messages (known id, valid CRC).
    by_type: intact messages per type name. bad: bad pieces per reason (mavlink_wire.BAD_REASONS).
    first_bad: reason -> {"t_s", "source", "detail", "hex"} of the first. unknown_ids: id -> count.
    stream_parser_valid: what one stream parser per source decoded (mavlink_wire.StreamParserTally).
    signing: verdict -> count. first_rejected: verdict -> {"t_s", "message"}.
    origins: each SET_GPS_GLOBAL_ORIGIN as {"t_s", "sysid", "compid", "target_system", "latitude",
    "longitude", "altitude", "accepted"}. sources: "sysid/compid" -> {"messages", "address"}.
    duration_s: first to last arrival.
    """

    datagrams: int = 0
    messages: int = 0
    by_type: dict = field(default_factory=dict)
    bad: dict = field(default_factory=dict)
    first_bad: dict = field(default_factory=dict)
    unknown_ids: dict = field(default_factory=dict)
    stream_parser_valid: int = 0
    signing: dict = field(default_factory=dict)
    first_rejected: dict = field(default_factory=dict)
    origins: tuple = ()
    sources: dict = field(default_factory=dict)
    duration_s: float = 0.0


@dataclass
class CheckResult:
    """One check. first_row indexes the Records (the report shows that message); first is used instead
    when the offender is not a row (a bad datagram, an origin message)."""

    name: str
    status: str
    count: int
    summary: str
    ardupilot: str = ""
    first_row: int | None = None
    first: dict | None = None
    details: dict = field(default_factory=dict)


def _first(mask: np.ndarray) -> int | None:
    idx = np.flatnonzero(mask)
    return int(idx[0]) if len(idx) else None


def _robust_slope(x: np.ndarray, y: np.ndarray, baseline_s: float = 1.0) -> float | None:
    """Median slope dy/dx over pairs about ``baseline_s`` of x apart (a jump spoils only nearby pairs)."""
    if len(x) < 3 or x[-1] - x[0] <= 0:
        return None
    baseline = min(baseline_s, 0.5 * (x[-1] - x[0]))
    j = np.searchsorted(x, x + baseline)
    ok = j < len(x)
    i, j = np.flatnonzero(ok), j[ok]
    dx = x[j] - x[i]
    good = dx > 0.5 * baseline
    if good.sum() < 3:
        return None
    return float(np.median((y[j] - y[i])[good] / dx[good]))


class LinkView:
    """The received rows with what every check needs derived once (masks, times, errors, AP's lag).

    records: the rows. stats: the counters. config: the sink's config (ArduPilot parameters).
    gt: ground truth (world ENU poses of body FRD, mission s) for the frame and covariance checks.
    body_from_cam: (4, 4) camera mount, to recognise a camera frame sent as the body's.
    """

    def __init__(self, records: Records, stats: LinkStats, config: SinkConfig,
                 gt: StampedPoses | None = None, body_from_cam: np.ndarray | None = None) -> None:
        self.rec, self.stats, self.cfg, self.gt, self.body_from_cam = records, stats, config, gt, body_from_cam

    # ---- masks -----------------------------------------------------------------------------
    @cached_property
    def msgid(self) -> np.ndarray:
        return self.rec.col("msgid")

    @cached_property
    def accepted(self) -> np.ndarray:
        """(N,) rows that signing and routing let through."""
        return (self.rec.col("signing_ok") == 1) & (self.rec.col("routing_ok") == 1)

    @cached_property
    def odometry_frames_ok(self) -> np.ndarray:
        """(N,) False for ODOMETRY rows with frames other than 20/12 (ArduPilot drops those)."""
        odom = self.msgid == MSG_ODOMETRY
        good = (self.rec.col("frame_id") == MAV_FRAME_LOCAL_FRD) & (self.rec.col("child_frame_id") == MAV_FRAME_BODY_FRD)
        return ~odom | good

    @cached_property
    def usable(self) -> np.ndarray:
        """(N,) rows ArduPilot's vision code would receive."""
        return self.accepted & self.odometry_frames_ok

    def of(self, msgids) -> np.ndarray:
        """(N,) usable rows of these message ids."""
        return self.usable & np.isin(self.msgid, list(msgids))

    @cached_property
    def timestamped(self) -> np.ndarray:
        """(N,) usable rows whose timestamp ArduPilot jitter-corrects."""
        return self.of(TIMESTAMPED_MESSAGE_IDS) & np.isfinite(self.rec.col("usec"))

    @cached_property
    def pose(self) -> np.ndarray:
        """(N,) usable pose rows with a finite position."""
        return self.of(POSE_MESSAGE_IDS) & np.isfinite(self.rec.cols("x", "y", "z")).all(1)

    # ---- times -----------------------------------------------------------------------------
    @cached_property
    def arrival_s(self) -> np.ndarray:
        return self.rec.col("arrival_s")

    @cached_property
    def t_msg_s(self) -> np.ndarray:
        """(N,) message time mapped back to mission seconds: usec * 1e-6 - time_offset_s."""
        return self.rec.col("usec") * 1e-6 - self.cfg.time_offset_s

    @cached_property
    def time_base(self) -> dict:
        """median(arrival - message time); ok when within TIME_BASE_TOLERANCE_S and the timestamps are µs
        (or too few to tell)."""
        m = self.timestamped
        if not m.any():
            return {"ok": False, "offset_s": None, "near": False}
        offset = float(np.median(self.arrival_s[m] - self.t_msg_s[m]))
        near = abs(offset) <= TIME_BASE_TOLERANCE_S
        return {"ok": near and (self.units_ok or self.unit_slope is None), "offset_s": offset, "near": near}

    @cached_property
    def unit_slope(self) -> float | None:
        """Robust slope of usec (as seconds) against arrival (s), or None when too short to fit."""
        m = self.timestamped
        return _robust_slope(self.arrival_s[m], self.rec.col("usec")[m] * 1e-6)

    @cached_property
    def units_ok(self) -> bool:
        s = self.unit_slope
        return s is not None and abs(s - 1.0) <= self.cfg.unit_slope_tolerance

    @cached_property
    def fusion_t_s(self) -> np.ndarray:
        """(N,) the time ArduPilot would give each sample, up to a constant: usec if its units are
        right, else the arrival time."""
        return self.rec.col("usec") * 1e-6 if self.units_ok else self.arrival_s

    @cached_property
    def score_t_s(self) -> np.ndarray:
        """(N,) mission time for association with ground truth: message time if on the time base."""
        return self.t_msg_s if self.time_base["ok"] else self.arrival_s

    @cached_property
    def ap_corrected_s(self) -> np.ndarray:
        """(N,) ArduPilot's jitter-corrected time of each timestamped row, in the sink's clock (NaN elsewhere)."""
        out = np.full(len(self.rec), np.nan)
        m = self.timestamped
        if m.any():
            usec = self.rec.col("usec")[m]
            local_us = np.round(self.arrival_s[m] * 1e6)
            out[m] = corrected_times_us(usec, local_us, JITTER_MAX_LAG_MS) * 1e-6
        return out

    @cached_property
    def ap_lag_ms(self) -> np.ndarray:
        """(N,) the lag ArduPilot would apply, arrival - corrected + VISO_DELAY_MS, ms (NaN elsewhere)."""
        return (self.arrival_s - self.ap_corrected_s) * 1e3 + self.cfg.viso_delay_ms

    # ---- ArduPilot's error terms -----------------------------------------------------------
    @cached_property
    def pos_err_m(self) -> np.ndarray:
        """(N,) posErr as ArduPilot computes and clamps it."""
        return self._err((0, 6, 11), self.cfg.viso_pos_m_nse, POS_ERR_MAX_M)

    @cached_property
    def ang_err_rad(self) -> np.ndarray:
        """(N,) angErr as ArduPilot computes and clamps it."""
        return self._err((15, 18, 20), self.cfg.viso_yaw_m_nse, ANG_ERR_MAX_RAD)

    def _err(self, idx, floor: float, ceiling: float) -> np.ndarray:
        cov = self.rec.covariance
        raw = np.cbrt((cov[:, list(idx)] ** 2).sum(1))
        unknown = ~np.isfinite(cov[:, 0]) | (self.msgid == MSG_ATT_POS_MOCAP)
        raw = np.where(unknown | ~np.isfinite(raw), 0.0, raw)
        return np.clip(raw, floor, ceiling)

    @cached_property
    def rotations(self) -> np.ndarray:
        """(N, 3, 3) received ned_from_body (identity where the quaternion is not usable)."""
        q = self.rec.cols("qx", "qy", "qz", "qw")
        good = np.isfinite(q).all(1) & (np.linalg.norm(np.nan_to_num(q), axis=1) > 1e-6)
        out = np.tile(np.eye(3), (len(q), 1, 1))
        if good.any():
            out[good] = matrix_from_quat_xyzw(q[good])
        return out

    @cached_property
    def diagnosis(self) -> FrameDiagnosis | None:
        """The frame comparison with ground truth (None without ground truth)."""
        if self.gt is None:
            return None
        m = self.pose & np.isfinite(self.rec.cols("qw", "qx", "qy", "qz")).all(1)
        return diagnose_frames(self.score_t_s[m], self.rec.cols("x", "y", "z")[m], self.rotations[m],
                               self.gt, self.body_from_cam)


#: name -> (function, what ArduPilot does), in report order.
CHECKS: dict[str, tuple[Callable[[LinkView], CheckResult], str]] = {}


def check(name: str, ardupilot: str):
    """Register a check function under ``name`` with the ArduPilot behaviour it mirrors."""
    def register(fn: Callable[[LinkView], CheckResult]):
        CHECKS[name] = (fn, ardupilot)
        return fn
    return register


def run_checks(view: LinkView) -> dict[str, CheckResult]:
    """Every registered check, in order; a check that raises is reported as failed, not raised."""
    out = {}
    for name, (fn, ardupilot) in CHECKS.items():
        try:
            result = fn(view)
        except Exception as exc:  # noqa: BLE001 - a report must always be written
            result = CheckResult(name, "fail", 0, f"the check itself failed: {type(exc).__name__}: {exc}")
        result.name, result.ardupilot = name, ardupilot
        out[name] = result
    return out


def _skip(summary: str) -> CheckResult:
    return CheckResult("", "skip", 0, summary)


# ---- the checks, in report order ------------------------------------------------------------

@check("mavlink2_framing",
       "ODOMETRY (id 331) and VISION_POSITION_ESTIMATE's covariance and reset_counter exist only in MAVLink2; "
       "from a MAVLink1 frame ArduPilot reads them as zero, so posErr/angErr fall to the VISO_*_M_NSE floors "
       "and resets are never seen (research note §3.1).")
def check_mavlink2_framing(v: LinkView) -> CheckResult:
    vision = v.accepted & np.isin(v.msgid, list(VISION_MESSAGE_IDS))
    if not vision.any():
        return _skip("no vision messages received")
    bad = vision & (v.rec.col("mavlink2") == 0)
    n = int(bad.sum())
    if n:
        return CheckResult("", "fail", n, f"{n} of {int(vision.sum())} vision messages came in MAVLink1 framing: "
                           "covariance and reset_counter cannot travel", first_row=_first(bad))
    return CheckResult("", "pass", 0, f"all {int(vision.sum())} vision messages in MAVLink2 framing")


@check("odometry_frames",
       "ArduPilot uses ODOMETRY only with frame_id MAV_FRAME_LOCAL_FRD (20) and child_frame_id "
       "MAV_FRAME_BODY_FRD (12); anything else is dropped with no message (GCS_Common.cpp:3988), so the "
       "vision source never becomes healthy (SITL: 'PreArm: VisOdom: not healthy').")
def check_odometry_frames(v: LinkView) -> CheckResult:
    odom = v.accepted & (v.msgid == MSG_ODOMETRY)
    if not odom.any():
        return _skip("no ODOMETRY received")
    bad = odom & ~v.odometry_frames_ok
    pairs: dict[str, int] = {}
    for f, c in zip(v.rec.col("frame_id")[odom], v.rec.col("child_frame_id")[odom]):
        key = f"{int(f)}/{int(c)}"
        pairs[key] = pairs.get(key, 0) + 1
    n = int(bad.sum())
    if n:
        return CheckResult("", "fail", n, f"{n} of {int(odom.sum())} ODOMETRY messages have frame_id/child_frame_id "
                           "other than 20/12: ArduPilot drops them silently", first_row=_first(bad),
                           details={"frame_id/child_frame_id": pairs})
    return CheckResult("", "pass", 0, "every ODOMETRY has frame_id 20 (LOCAL_FRD) and child_frame_id 12 (BODY_FRD)",
                       details={"frame_id/child_frame_id": pairs})


@check("nan_inf",
       "EKF3 drops samples with a NaN position or posErr; a NaN attitude or angErr gives no yaw (research note "
       "§3.3). NaN in covariance[0] alone means 'unknown' and is allowed.")
def check_nan_inf(v: LinkView) -> CheckResult:
    rows = v.usable & np.isin(v.msgid, list(VISION_MESSAGE_IDS))
    if not rows.any():
        return _skip("no vision messages received")
    pose = np.isin(v.msgid, list(POSE_MESSAGE_IDS))
    has_vel = np.isin(v.msgid, [MSG_VISION_SPEED_ESTIMATE, MSG_ODOMETRY])
    finite = np.isfinite
    cov = v.rec.covariance
    groups = {
        "position": pose & ~finite(v.rec.cols("x", "y", "z")).all(1),
        "attitude": pose & ~finite(v.rec.cols("qw", "qx", "qy", "qz")).all(1),
        "velocity": has_vel & ~finite(v.rec.cols("vx", "vy", "vz")).all(1),
        "covariance": pose & finite(cov[:, 0]) & ~finite(cov).all(1),
        "vision_position_delta": (v.msgid == MSG_VISION_POSITION_DELTA)
        & ~finite(v.rec.cols("x", "y", "z", "roll", "pitch", "yaw")).all(1),
    }
    bad = rows & np.logical_or.reduce(list(groups.values()))
    counts = {k: int((g & rows).sum()) for k, g in groups.items() if (g & rows).any()}
    n = int(bad.sum())
    if n:
        return CheckResult("", "fail", n, f"{n} messages carry NaN/inf ({', '.join(f'{k}: {c}' for k, c in counts.items())})",
                           first_row=_first(bad), details={"by_field": counts})
    return CheckResult("", "pass", 0, f"no NaN/inf in {int(rows.sum())} vision messages")


@check("quaternion_norm",
       "ArduPilot uses ODOMETRY's and ATT_POS_MOCAP's q as sent, without normalising it: a quaternion that is "
       "not of unit norm distorts the attitude and the ODOMETRY velocity it rotates into NED.")
def check_quaternion_norm(v: LinkView) -> CheckResult:
    rows = v.of([MSG_ODOMETRY, MSG_ATT_POS_MOCAP])
    q = v.rec.cols("qw", "qx", "qy", "qz")
    rows &= np.isfinite(q).all(1)
    if not rows.any():
        return _skip("no ODOMETRY / ATT_POS_MOCAP with a finite quaternion")
    norm = np.linalg.norm(np.nan_to_num(q), axis=1)
    bad = rows & (np.abs(norm - 1.0) > QUAT_NORM_TOLERANCE)
    n = int(bad.sum())
    worst = float(np.max(np.abs(norm[rows] - 1.0)))
    if n:
        return CheckResult("", "fail", n, f"{n} quaternions with | |q| - 1 | > {QUAT_NORM_TOLERANCE} (worst {worst:.3g})",
                           first_row=_first(bad), details={"worst_norm_error": worst})
    return CheckResult("", "pass", 0, f"|q| = 1 within {QUAT_NORM_TOLERANCE} (worst {worst:.2g})")


@check("time_base",
       "Any epoch works for ArduPilot (the jitter correction learns the offset), but the harness measures latency "
       "and scores by time only when usec is each frame's exposure middle on the agreed time base "
       "(usec = (mission s + time_offset_s) * 1e6).")
def check_time_base(v: LinkView) -> CheckResult:
    m = v.timestamped
    if not m.any():
        return _skip("no timestamped vision messages")
    offset = v.time_base["offset_s"]
    ahead = m & (v.t_msg_s - v.arrival_s > FUTURE_TOLERANCE_S)
    details = {"median_arrival_minus_message_s": offset, "time_offset_s": v.cfg.time_offset_s,
               "messages_from_the_future": int(ahead.sum())}
    if not v.time_base["near"]:
        usec_s = float(np.median(v.rec.col("usec")[m])) * 1e-6
        hint = ""
        if abs(usec_s - time.time()) < 86400 * 3:
            hint = " They look like Unix wall-clock time at sending (time.time()), not exposure times."
        return CheckResult("", "fail", int(m.sum()),
                           f"timestamps are not exposure times on the agreed time base: they sit {offset:.6g} s from "
                           f"arrival (time_offset_s {v.cfg.time_offset_s}).{hint} Latency cannot be measured.",
                           first_row=_first(m), details=details)
    if not v.time_base["ok"]:
        return CheckResult("", "skip", 0, "usec is not in microseconds (see timestamp_units): no time base to check",
                           details=details)
    if ahead.any():
        n = int(ahead.sum())
        return CheckResult("", "fail", n, f"{n} messages are stamped after they arrived (clocks disagree)",
                           first_row=_first(ahead), details=details)
    return CheckResult("", "pass", 0, f"timestamps on the agreed time base (arrival - exposure median {offset * 1e3:.1f} ms)",
                       details=details)


@check("timestamp_units",
       "usec must be microseconds (AP_RTC/JitterCorrection.cpp, max lag 500 ms): milliseconds make every sample "
       "look ≈500 ms old (SITL: lag 512 ms, clamped); nanoseconds make ArduPilot fall back to the arrival time, "
       "the delay uncompensated (research note §3.4).")
def check_timestamp_units(v: LinkView) -> CheckResult:
    m = v.timestamped
    slope = v.unit_slope
    if slope is None:
        return _skip(f"too few samples or too short a span to fit ({int(m.sum())} timestamped messages)")
    lag = v.ap_lag_ms[m]
    details = {"slope": slope, "tolerance": v.cfg.unit_slope_tolerance,
               "ardupilot_lag_ms_median": float(np.median(lag))}
    if v.units_ok:
        return CheckResult("", "pass", 0, f"usec advances {slope:.4f} µs per µs of arrival time", details=details)
    if 0.0005 <= slope <= 0.002:
        words = (f"usec carries milliseconds (slope {slope:.5f}): ArduPilot treats every sample as about "
                 f"{np.median(lag):.0f} ms old (lag clamped)")
    elif 500.0 <= slope <= 2000.0:
        words = (f"usec carries nanoseconds (slope {slope:.0f}): ArduPilot falls back to the arrival time, the delay "
                 "is not compensated")
    else:
        words = (f"usec advances {slope:.4g} µs per µs of arrival time: not microseconds of the frame's exposure "
                 "(a wall clock in a lockstep run?)")
    return CheckResult("", "fail", int(m.sum()), words, first_row=_first(m), details=details)


@check("timestamp_monotonic",
       "One jitter estimator per MAVLink link, shared by every timestamped message on it: after a backward jump "
       "(a VO restart) ArduPilot kept the lag clamped near 510 ms for ≈6 s at 30 Hz, until a 100-sample window "
       "without the old samples had passed (research note §3.5, §5).")
def check_timestamp_monotonic(v: LinkView) -> CheckResult:
    m = v.timestamped
    idx = np.flatnonzero(m)
    if len(idx) < 2:
        return _skip("fewer than two timestamped messages")
    usec = v.rec.col("usec")[idx]
    back = np.diff(usec) < 0
    bad = np.zeros(len(v.rec), bool)
    bad[idx[1:][back]] = True
    per_type = {}
    for msgid in np.unique(v.msgid[idx]):
        sel = v.msgid[idx] == msgid
        per_type[message_name(msgid)] = float(np.median(v.arrival_s[idx][sel] - usec[sel] * 1e-6))
    bases_differ = len(per_type) > 1 and (max(per_type.values()) - min(per_type.values())) > 1.0
    lag = v.ap_lag_ms[idx]
    clamped = lag >= CLAMPED_LAG_FRACTION * JITTER_MAX_LAG_MS + v.cfg.viso_delay_ms
    dt = float(np.median(np.diff(v.arrival_s[idx]))) if len(idx) > 1 else 0.0
    details = {"backward_jumps": int(back.sum()), "arrival_minus_usec_s_by_type": per_type,
               "ardupilot_lag_clamped_samples": int(clamped.sum()),
               "ardupilot_lag_clamped_s": round(float(clamped.sum()) * dt, 3)}
    n = int(back.sum())
    if n or bases_differ:
        words = []
        if n:
            jump = float(np.min(np.diff(usec))) * 1e-6
            words.append(f"{n} backward timestamp jumps (largest {jump:.3f} s)")
        if bases_differ:
            words.append("message types use different time bases on one link: " +
                         ", ".join(f"{k} {val:.3f} s" for k, val in per_type.items()))
        words.append(f"ArduPilot's lag would sit clamped near {JITTER_MAX_LAG_MS} ms for about "
                     f"{details['ardupilot_lag_clamped_s']:.1f} s")
        return CheckResult("", "fail", max(n, 1), "; ".join(words), first_row=_first(bad) if n else int(idx[0]),
                           details=details)
    return CheckResult("", "pass", 0, "timestamps increase, one time base on the link", details=details)


@check("rate_gaps",
       "Vision is healthy only while the last message is less than 300 ms old (AP_VISUALODOM_TIMEOUT_MS; pre-arm "
       "'VisOdom: not healthy', reproduced at 2 Hz); the wiki asks for at least 4 Hz, T265 scripts send 30 Hz.")
def check_rate_gaps(v: LinkView) -> CheckResult:
    idx = np.flatnonzero(v.usable & np.isin(v.msgid, list(VISION_MESSAGE_IDS)))
    if len(idx) < 2:
        return _skip("fewer than two vision messages")
    t = v.arrival_s[idx]
    gaps = np.diff(t)
    long = gaps > HEALTH_TIMEOUT_S
    rates = {}
    for msgid in np.unique(v.msgid[idx]):
        tt = t[v.msgid[idx] == msgid]
        if len(tt) > 1:
            rates[message_name(msgid)] = float(1.0 / max(np.median(np.diff(tt)), 1e-9))
    details = {"max_gap_ms": float(gaps.max() * 1e3), "gaps_over_300ms": int(long.sum()),
               "unhealthy_s": float(np.sum(gaps[long] - HEALTH_TIMEOUT_S)), "median_rate_hz": rates}
    bad = np.zeros(len(v.rec), bool)
    bad[idx[1:][long]] = True
    slow = {k: r for k, r in rates.items() if r < v.cfg.min_rate_hz}
    if long.any():
        return CheckResult("", "fail", int(long.sum()),
                           f"{int(long.sum())} gaps over 300 ms (longest {gaps.max() * 1e3:.0f} ms): ArduPilot reports "
                           f"'VisOdom: not healthy' for {details['unhealthy_s']:.2f} s in all", first_row=_first(bad),
                           details=details)
    if slow:
        return CheckResult("", "warn", 0, "median rate below " f"{v.cfg.min_rate_hz:g} Hz: " +
                           ", ".join(f"{k} {r:.1f} Hz" for k, r in slow.items()), details=details)
    return CheckResult("", "pass", 0, f"longest gap {gaps.max() * 1e3:.0f} ms; rates " +
                       ", ".join(f"{k} {r:.1f} Hz" for k, r in rates.items()), details=details)


def _rate_capped(t_s: np.ndarray) -> np.ndarray:
    """(N,) True for samples EKF3 drops for coming < 20 ms after the last one it took."""
    dropped = np.zeros(len(t_s), bool)
    last = -np.inf
    for i, t in enumerate(t_s):
        if t - last < EKF_MIN_INTERVAL_S - 1e-6:
            dropped[i] = True
        else:
            last = t
    return dropped


@check("ekf_rate_cap",
       "EKF3 takes an ExtNav position and an ExtNav velocity at most once per 20 ms each (extNavIntervalMin_ms); "
       "faster samples are dropped silently (VISP still logs them) (research note §3.7).")
def check_ekf_rate_cap(v: LinkView) -> CheckResult:
    streams = {"position": v.pose, "velocity": v.of([MSG_VISION_SPEED_ESTIMATE, MSG_ODOMETRY])}
    bad = np.zeros(len(v.rec), bool)
    details = {}
    for name, m in streams.items():
        idx = np.flatnonzero(m)
        if len(idx):
            d = _rate_capped(v.fusion_t_s[idx])
            bad[idx[d]] = True
            details[f"{name}_dropped"] = int(d.sum())
            details[f"{name}_samples"] = len(idx)
    if not details:
        return _skip("no vision position or velocity samples")
    n = int(bad.sum())
    details["time_source"] = "usec" if v.units_ok else "arrival"
    if n:
        return CheckResult("", "warn", n, f"{n} samples come less than 20 ms after the previous one: EKF3 drops them "
                           f"({', '.join(f'{k} {val}' for k, val in details.items() if k.endswith('_dropped'))})",
                           first_row=_first(bad), details=details)
    return CheckResult("", "pass", 0, "no two samples of one kind less than 20 ms apart", details=details)


def latency_stats(v: LinkView) -> dict:
    """Latency from exposure middle to arrival at the sink: mean_ms, p95_ms, max_ms, min_ms, median_ms,
    against viso_delay_ms, and ArduPilot's view (its fusion-time error, the VISO_DELAY_MS that cancels it)."""
    m = v.timestamped
    out = {"n": int(m.sum()), "viso_delay_ms": v.cfg.viso_delay_ms, "measurable": bool(v.time_base["ok"])}
    if not m.any() or not v.time_base["ok"]:
        return out
    lat_ms = (v.arrival_s[m] - v.t_msg_s[m]) * 1e3
    corrected_minus_exposure_ms = (v.ap_corrected_s[m] - v.t_msg_s[m]) * 1e3
    out.update(mean_ms=float(lat_ms.mean()), p95_ms=float(np.percentile(lat_ms, 95)), max_ms=float(lat_ms.max()),
               min_ms=float(lat_ms.min()), median_ms=float(np.median(lat_ms)),
               ardupilot_fusion_time_error_ms=float(np.median(corrected_minus_exposure_ms)) - v.cfg.viso_delay_ms,
               recommended_viso_delay_ms=float(np.clip(np.median(corrected_minus_exposure_ms), 0.0,
                                                       VISO_DELAY_MAX_MS)))
    return out


@check("latency",
       "ArduPilot maps each timestamp to exposure + the least latency seen in its 100-sample window (jitter "
       "correction), then subtracts VISO_DELAY_MS (0-250 ms, default 10): the EKF fuses each sample on time when "
       "VISO_DELAY_MS equals that least latency (research note §2, §3.8).")
def check_latency(v: LinkView) -> CheckResult:
    stats = latency_stats(v)
    if stats["n"] == 0:
        return _skip("no timestamped vision messages")
    if not stats["measurable"]:
        return CheckResult("", "skip", 0, "latency not measurable: the timestamps are not on the agreed time base "
                           "(see time_base)", details=stats)
    m = v.timestamped
    err_ms = (v.ap_corrected_s - v.t_msg_s) * 1e3 - v.cfg.viso_delay_ms
    off = m & (np.abs(err_ms) > LATENCY_PASS_MS)
    median_err = stats["ardupilot_fusion_time_error_ms"]
    words = (f"latency mean {stats['mean_ms']:.1f} ms, p95 {stats['p95_ms']:.1f} ms, max {stats['max_ms']:.1f} ms against "
             f"VISO_DELAY_MS {v.cfg.viso_delay_ms:g}; ArduPilot would fuse samples {median_err:+.1f} ms off their "
             f"exposure time (set VISO_DELAY_MS ≈ {stats['recommended_viso_delay_ms']:.0f})")
    if stats["min_ms"] > VISO_DELAY_MAX_MS:
        return CheckResult("", "fail", int(off.sum()), words + f"; even the least latency exceeds "
                           f"{VISO_DELAY_MAX_MS:.0f} ms, the largest VISO_DELAY_MS", first_row=_first(off), details=stats)
    status = ("pass" if abs(median_err) <= LATENCY_PASS_MS else "warn" if abs(median_err) <= LATENCY_WARN_MS
              else "fail")
    return CheckResult("", status, int(off.sum()), words, first_row=_first(off) if status != "pass" else None,
                       details=stats)


def _covariance_consistency(v: LinkView, rows: np.ndarray) -> dict | None:
    """Sent position variance against the measured error (needs ground truth with the frames right)."""
    d = v.diagnosis
    if d is None or d.residual_ned_m is None or len(d.residual_ned_m) < 10:
        return None
    cov = v.rec.covariance[rows]
    known = np.isfinite(cov[:, 0])
    if not known.any():
        return None
    sent_var = float(np.median(cov[known][:, [0, 6, 11]].mean(1)))
    measured_var = float(np.mean(d.residual_ned_m ** 2))
    out = {"sent_variance_m2": sent_var, "measured_error_variance_m2": measured_var}
    if sent_var <= 0 or measured_var <= 0:
        return out
    ratio = sent_var / measured_var
    out["sent_over_measured"] = ratio
    if abs(np.log(ratio)) <= np.log(4.0):
        out["words"] = "consistent with the measured error"
    elif abs(np.log(sent_var / np.sqrt(measured_var))) <= np.log(2.0) and abs(np.log(measured_var)) > np.log(4.0):
        out["words"] = "looks like σ sent where σ² is meant: ArduPilot weighs the samples wrongly"
    else:
        out["words"] = f"{'under' if ratio > 1 else 'over'}-confident by a factor {max(ratio, 1 / ratio):.1f} in variance"
    return out


@check("covariance",
       "posErr = cbrt(c0² + c6² + c11²) and angErr = cbrt(c15² + c18² + c20²); NaN in [0] = unknown (both 0); then "
       "clamped to [VISO_POS_M_NSE, 100] m and [VISO_YAW_M_NSE, 1.5] rad (SITL: variance 0.5 -> VISP.PErr 0.909). "
       "ATT_POS_MOCAP's covariance is ignored (research note §1, §3.9).")
def check_covariance(v: LinkView) -> CheckResult:
    rows = v.of([MSG_VISION_POSITION_ESTIMATE, MSG_GLOBAL_VISION_POSITION_ESTIMATE, MSG_ODOMETRY])
    if not rows.any():
        return _skip("no message with a pose covariance")
    cov = v.rec.covariance
    diag = cov[:, [0, 6, 11, 15, 18, 20]]
    unknown = rows & ~np.isfinite(cov[:, 0])
    known = rows & ~unknown
    negative = known & (np.nan_to_num(diag, nan=0.0) < 0).any(1)
    zero = known & (np.nan_to_num(cov, nan=1.0) == 0).all(1)
    pos_floor = known & (v.pos_err_m <= v.cfg.viso_pos_m_nse)
    details = {"unknown": int(unknown.sum()), "all_zero": int(zero.sum()), "negative_variance": int(negative.sum()),
               "pos_err_m_median": float(np.median(v.pos_err_m[rows])),
               "ang_err_rad_median": float(np.median(v.ang_err_rad[rows])),
               "pos_err_at_floor_fraction": float(pos_floor.sum() / max(known.sum(), 1))}
    consistency = _covariance_consistency(v, rows)
    if consistency is not None:
        details["consistency"] = consistency
    n_rows = int(rows.sum())
    if negative.any() or zero.any():
        bad = negative | zero
        words = []
        if zero.any():
            words.append(f"{int(zero.sum())} all-zero covariances: ArduPilot clamps posErr to VISO_POS_M_NSE "
                         f"({v.cfg.viso_pos_m_nse:g} m) and angErr to VISO_YAW_M_NSE whatever the real error")
        if negative.any():
            words.append(f"{int(negative.sum())} covariances with negative variances")
        return CheckResult("", "fail", int(bad.sum()), "; ".join(words), first_row=_first(bad), details=details)
    if unknown[rows].all():
        return CheckResult("", "warn", int(unknown.sum()), "no covariance sent (NaN in [0]): ArduPilot uses the "
                           "VISO_POS_M_NSE / VISO_YAW_M_NSE floors", first_row=_first(unknown), details=details)
    words = (f"posErr median {details['pos_err_m_median']:.3g} m, angErr median {details['ang_err_rad_median']:.3g} "
             f"rad ({details['pos_err_at_floor_fraction'] * 100:.0f}% at the VISO_POS_M_NSE floor)")
    if consistency is not None and "words" in consistency and not consistency["words"].startswith("consistent"):
        return CheckResult("", "warn", n_rows, f"{words}; covariance {consistency['words']}", first_row=_first(rows),
                           details=details)
    if unknown.any():
        return CheckResult("", "warn", int(unknown.sum()), f"{int(unknown.sum())} of {n_rows} without covariance; "
                           + words, first_row=_first(unknown), details=details)
    return CheckResult("", "pass", 0, words + ("; " + consistency["words"] if consistency and "words" in consistency
                                              else ""), details=details)


@check("reset_counter",
       "A change of reset_counter makes EKF3 reset its position at once (AP_NavEKF3_PosVelFusion.cpp:637; SITL at "
       "5.28 m within 0.5 s); a jump with the same counter is rejected by the innovation gate (SITL: not followed "
       "for >3 s, then reset by 6 s). The counter is 8-bit and wraps 255 -> 0 (research note §3.10).")
def check_reset_counter(v: LinkView) -> CheckResult:
    rows = v.pose & np.isfinite(v.rec.col("reset_counter"))
    if rows.sum() < 3:
        return _skip("fewer than three poses with a reset_counter")
    jumps_unflagged = np.zeros(len(v.rec), bool)
    changes_no_jump, backward, wraps, changes = 0, 0, 0, 0
    sources = v.rec.cols("sysid", "compid")
    for src in np.unique(sources[rows], axis=0):
        idx = np.flatnonzero(rows & (sources == src).all(1))
        p = v.rec.cols("x", "y", "z")[idx]
        t = v.fusion_t_s[idx]
        rc = v.rec.col("reset_counter")[idx].astype(int)
        thr = np.maximum(v.cfg.reset_jump_k * v.pos_err_m[idx], v.cfg.reset_jump_min_m)
        velocity_valid = False
        for i in range(1, len(idx)):
            dt = t[i] - t[i - 1]
            predicted = p[i - 1].copy()
            if velocity_valid and i >= 2 and t[i - 1] - t[i - 2] > 1e-6 and dt > 0:
                predicted += (p[i - 1] - p[i - 2]) / (t[i - 1] - t[i - 2]) * dt
            jump = np.linalg.norm(p[i] - predicted) > thr[i]
            changed = rc[i] != rc[i - 1]
            if changed:
                changes += 1
                if rc[i] < rc[i - 1]:
                    if rc[i - 1] == 255 and rc[i] == 0:
                        wraps += 1
                    else:
                        backward += 1
            if jump and not changed:
                jumps_unflagged[idx[i]] = True
            elif changed and not jump:
                changes_no_jump += 1
            velocity_valid = not (jump or changed)
    n = int(jumps_unflagged.sum())
    details = {"counter_changes": changes, "changes_without_jump": changes_no_jump, "wraps_255_to_0": wraps,
               "backward_changes": backward, "jumps_without_change": n}
    notes = []
    if changes_no_jump:
        notes.append(f"{changes_no_jump} counter changes without a position jump (ArduPilot resets to the same place)")
    if backward:
        notes.append(f"{backward} counter decreases other than the 255 -> 0 wrap (still a change to ArduPilot)")
    if n:
        return CheckResult("", "fail", n, f"{n} position jumps larger than max({v.cfg.reset_jump_k:g} posErr, "
                           f"{v.cfg.reset_jump_min_m:g} m) without a reset_counter change: ArduPilot ignores the new "
                           "position for seconds" + ("; " + "; ".join(notes) if notes else ""),
                           first_row=_first(jumps_unflagged), details=details)
    return CheckResult("", "pass", 0, f"no unflagged jumps; {changes} counter changes" +
                       ("; " + "; ".join(notes) if notes else ""), details=details)


@check("odometry_quality",
       "quality (ODOMETRY only; -1 failed, 0 unknown, 1..100): samples below VISO_QUAL_MIN (default 0) are logged "
       "(VISP.Ign=1) but not fused (SITL: quality -1 not fused, 50 fused); other messages count as 0 (research note "
       "§2, §3.11).")
def check_odometry_quality(v: LinkView) -> CheckResult:
    rows = v.of([MSG_ODOMETRY])
    if not rows.any():
        return _skip("no ODOMETRY received")
    q = v.rec.col("quality")
    invalid = rows & ((q < -1) | (q > 100))
    unfused = rows & ~invalid & (q < v.cfg.viso_qual_min)
    details = {"invalid": int(invalid.sum()), "below_viso_qual_min": int(unfused.sum()),
               "viso_qual_min": v.cfg.viso_qual_min, "quality_median": float(np.median(q[rows]))}
    if invalid.any():
        return CheckResult("", "fail", int(invalid.sum()), f"{int(invalid.sum())} qualities outside -1..100",
                           first_row=_first(invalid), details=details)
    if unfused.any():
        status = "fail" if unfused[rows].all() else "warn"
        return CheckResult("", status, int(unfused.sum()), f"{int(unfused.sum())} of {int(rows.sum())} samples below "
                           f"VISO_QUAL_MIN {v.cfg.viso_qual_min}: logged, not fused", first_row=_first(unfused),
                           details=details)
    return CheckResult("", "pass", 0, f"every quality within -1..100 and at or above VISO_QUAL_MIN "
                       f"{v.cfg.viso_qual_min}", details=details)


@check("attitude_sent",
       "Only the yaw is fused, and only with EK3_SRCn_YAW = 6 (ExternalNav); a yaw of 0 is then fused as 'north' "
       "whatever the heading (research note §1).")
def check_attitude_sent(v: LinkView) -> CheckResult:
    rows = v.pose & np.isfinite(v.rec.cols("roll", "pitch", "yaw")).all(1)
    if rows.sum() < 2:
        return _skip("fewer than two poses with an attitude")
    rpy = v.rec.cols("roll", "pitch", "yaw")[rows]
    if np.all(rpy == 0):
        return CheckResult("", "fail", int(rows.sum()), "roll, pitch and yaw are exactly 0 in every message: yaw "
                           "not sent", first_row=_first(rows))
    if np.all(rpy[:, 2] == 0):
        return CheckResult("", "fail", int(rows.sum()), "yaw is exactly 0 in every message: yaw not sent",
                           first_row=_first(rows))
    return CheckResult("", "pass", 0, f"attitude sent (yaw spans {np.degrees(np.ptp(np.unwrap(rpy[:, 2]))):.1f} deg)")


def _fd_velocity(t: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    keep = np.concatenate([[True], np.diff(t) > 1e-4])
    t, p = t[keep], p[keep]
    return t, np.gradient(p, t, axis=0) if len(t) >= 3 else np.zeros_like(p)


def _velocity_error(sent: np.ndarray, ref: np.ndarray) -> float | None:
    moving = np.linalg.norm(ref, axis=1) > MOVING_SPEED_M_S
    if moving.sum() < 5:
        return None
    return float(np.median(np.linalg.norm(sent[moving] - ref[moving], axis=1)) /
                 np.median(np.linalg.norm(ref[moving], axis=1)))


@check("velocity",
       "VISION_SPEED_ESTIMATE is NED m/s (its covariance is ignored, VISO_VEL_M_NSE is the only noise); ODOMETRY's "
       "velocity is body FRD, rotated by q into NED (PR #22275) (research note §1, §3.13).")
def check_velocity(v: LinkView) -> CheckResult:
    results, bad = {}, np.zeros(len(v.rec), bool)
    pose_ids = [i for i in (MSG_VISION_POSITION_ESTIMATE, MSG_GLOBAL_VISION_POSITION_ESTIMATE, MSG_ODOMETRY,
                            MSG_ATT_POS_MOCAP) if (v.pose & (v.msgid == i)).sum() >= 3]
    if not pose_ids:
        return _skip("no position stream to differentiate")
    main = max(pose_ids, key=lambda i: (v.pose & (v.msgid == i)).sum())
    pm = v.pose & (v.msgid == main)
    t_ref, v_ref = _fd_velocity(v.fusion_t_s[pm], v.rec.cols("x", "y", "z")[pm])
    rot_ref = v.rotations[pm][np.concatenate([[True], np.diff(v.fusion_t_s[pm]) > 1e-4])]

    def ref_at(t):
        inside = (t >= t_ref[0]) & (t <= t_ref[-1])
        vel = np.stack([np.interp(t, t_ref, v_ref[:, k]) for k in range(3)], axis=1)
        near = np.clip(np.searchsorted(t_ref, t), 0, len(t_ref) - 1)
        return inside, vel, rot_ref[near]

    checks = []
    vse = v.of([MSG_VISION_SPEED_ESTIMATE]) & np.isfinite(v.rec.cols("vx", "vy", "vz")).all(1)
    if vse.any():
        inside, vel_ref, rot = ref_at(v.fusion_t_s[vse])
        sent = v.rec.cols("vx", "vy", "vz")[vse][inside]
        as_ned = _velocity_error(sent, vel_ref[inside])
        as_body = _velocity_error(np.einsum("nij,nj->ni", rot[inside], sent), vel_ref[inside])
        checks.append(("VISION_SPEED_ESTIMATE", vse, as_ned, as_body,
                       "VISION_SPEED_ESTIMATE looks like body-frame velocity; ArduPilot reads NED"))
    odom = v.of([MSG_ODOMETRY]) & np.isfinite(v.rec.cols("vx", "vy", "vz")).all(1)
    if odom.any():
        inside, vel_ref, _ = ref_at(v.fusion_t_s[odom])
        raw = v.rec.cols("vx", "vy", "vz")[odom][inside]
        rotated = np.einsum("nij,nj->ni", v.rotations[odom][inside], raw)
        checks.append(("ODOMETRY", odom, _velocity_error(rotated, vel_ref[inside]),
                       _velocity_error(raw, vel_ref[inside]),
                       "ODOMETRY velocity looks like NED; ArduPilot reads body FRD and rotates it by q"))
    words = []
    for name, mask, err, alt_err, alt_words in checks:
        results[name] = {"relative_error": err, "relative_error_other_frame": alt_err}
        if err is None:
            continue
        if err > VELOCITY_REL_TOLERANCE:
            bad |= mask
            if alt_err is not None and alt_err <= VELOCITY_REL_TOLERANCE:
                words.append(alt_words)
            else:
                words.append(f"{name} velocity disagrees with d(position)/dt by {err * 100:.0f}%")
    if not checks or all(r["relative_error"] is None for r in results.values()):
        return CheckResult("", "skip", 0, "no velocity messages, or too little motion to compare",
                           details={"by_message": results})
    if words:
        return CheckResult("", "fail", int(bad.sum()), "; ".join(words), first_row=_first(bad),
                           details={"by_message": results})
    return CheckResult("", "pass", 0, "velocities agree with d(position)/dt in the frames ArduPilot expects",
                       details={"by_message": results})


@check("gps_origin",
       "Without SET_GPS_GLOBAL_ORIGIN EKF3 still fuses ExtNav and gives local position, but GLOBAL_POSITION_INT "
       "stays 0/0 (no home, no Location-based modes). The origin is accepted once, a second one fails silently "
       "(GCS_Common.cpp:3867, 3898); latitude/longitude degE7 (check_latlng), altitude mm AMSL; target_system "
       "0 or the vehicle's (research note §1, §3.14).")
def check_gps_origin(v: LinkView) -> CheckResult:
    origins = [o for o in v.stats.origins if o.get("accepted", True)]
    if not origins:
        return CheckResult("", "warn", 0, "no SET_GPS_GLOBAL_ORIGIN: local position only, no global position or "
                           "home")
    problems, first = [], None
    for o in origins:
        words = []
        if not (-90e7 <= o["latitude"] <= 90e7 and -180e7 <= o["longitude"] <= 180e7):
            words.append(f"latitude/longitude out of range ({o['latitude']}, {o['longitude']} degE7)")
        if o["target_system"] not in (0, v.cfg.sysid_this_mav):
            words.append(f"target_system {o['target_system']} is neither 0 nor the vehicle's "
                         f"{v.cfg.sysid_this_mav}")
        if not -500_000 <= o["altitude"] <= 9_000_000:
            words.append(f"altitude {o['altitude']} mm is outside -500..9000 m AMSL (not mm?)")
        elif o["altitude"] != 0 and abs(o["altitude"]) < 1000:
            words.append(f"altitude {o['altitude']} mm = {o['altitude'] / 1000:g} m AMSL: metres or cm sent "
                         "where mm are meant?")
        if words:
            problems.append("; ".join(words))
            first = first or o
    details = {"count": len(origins), "first": origins[0]}
    if problems:
        return CheckResult("", "fail", len(problems), problems[0], first=first, details=details)
    if len(origins) > 1:
        return CheckResult("", "warn", len(origins) - 1, f"{len(origins)} SET_GPS_GLOBAL_ORIGIN: ArduPilot keeps the "
                           "first and ignores the rest silently", first=origins[1], details=details)
    o = origins[0]
    return CheckResult("", "pass", 0, f"origin sent once: {o['latitude'] / 1e7:.7f}, {o['longitude'] / 1e7:.7f}, "
                       f"{o['altitude'] / 1000:.1f} m AMSL", details=details)


@check("addressing",
       "A companion uses the vehicle's sysid and its own compid (197 = MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY). "
       "ArduPilot drops frames carrying its own (sysid, compid 1) as loopback (MAVLink_routing.cpp) and, with "
       "SYSID_ENFORCE, frames from system ids other than its own and the GCS's (accept_packet, GCS_Common.cpp:7069) "
       "(research note §3.15).")
def check_addressing(v: LinkView) -> CheckResult:
    rows = np.isin(v.msgid, list(VISION_MESSAGE_IDS))
    if not rows.any():
        return _skip("no vision messages received")
    sysid, compid = v.rec.col("sysid"), v.rec.col("compid")
    own = v.cfg.sysid_this_mav
    loopback = rows & (sysid == own) & (compid == COMPID_AUTOPILOT)
    enforced = rows & v.cfg.sysid_enforce & (sysid != own) & (sysid != v.cfg.mav_gcs_sysid)
    foreign = rows & (sysid != own) & ~enforced
    wrong_comp = rows & (compid != v.cfg.expected_compid) & ~loopback
    sources = sorted({(int(s), int(c)) for s, c in zip(sysid[rows], compid[rows])})
    details = {"sources": [f"{s}/{c}" for s, c in sources], "loopback": int(loopback.sum()),
               "dropped_by_sysid_enforce": int(enforced.sum()), "foreign_sysid": int(foreign.sum()),
               "unexpected_compid": int(wrong_comp.sum())}
    if loopback.any() or enforced.any():
        bad = loopback | enforced
        words = []
        if loopback.any():
            words.append(f"{int(loopback.sum())} messages carry the autopilot's own ids ({own}/1): dropped as loopback")
        if enforced.any():
            words.append(f"{int(enforced.sum())} messages from sysids other than {own} / GCS "
                         f"{v.cfg.mav_gcs_sysid}: dropped by SYSID_ENFORCE")
        return CheckResult("", "fail", int(bad.sum()), "; ".join(words), first_row=_first(bad), details=details)
    words = []
    if foreign.any():
        words.append(f"sysid {sorted({int(s) for s in sysid[foreign]})} differs from the vehicle's {own} "
                     "(accepted only while SYSID_ENFORCE is 0)")
    if wrong_comp.any():
        words.append(f"compid {sorted({int(c) for c in compid[wrong_comp]})} instead of {v.cfg.expected_compid} "
                     "(visual-inertial odometry)")
    if len(sources) > 1:
        words.append(f"{len(sources)} sources send vision messages on one link: " + ", ".join(details["sources"]))
    if words:
        bad = foreign | wrong_comp
        return CheckResult("", "warn", int(bad.sum()), "; ".join(words), first_row=_first(bad) if bad.any() else None,
                           details=details)
    return CheckResult("", "pass", 0, f"one source {sources[0][0]}/{sources[0][1]}", details=details)


@check("signing",
       "With a key set ArduPilot accepts only signed frames with the right key and a newer timestamp per stream "
       "(replays rejected), except RADIO/RADIO_STATUS and channel 0 (GCS_Signing.cpp:114); SITL: a companion "
       "unsigned or with a wrong key stayed 'not healthy' (research note §3.16, §5).")
def check_signing(v: LinkView) -> CheckResult:
    counts = dict(v.stats.signing)
    rejected = {k: c for k, c in counts.items() if k.startswith("rejected")}
    n = sum(rejected.values())
    details = {"verdicts": counts}
    if v.cfg.signing_key_hex is None:
        return CheckResult("", "skip", 0, f"no key configured: {counts.get('not_checked_no_key', 0)} frames accepted "
                           "unchecked", details=details)
    if n:
        first_kind = min(v.stats.first_rejected, key=lambda k: v.stats.first_rejected[k]["t_s"])
        return CheckResult("", "fail", n, f"{n} frames rejected (" + ", ".join(f"{k}: {c}" for k, c in rejected.items())
                           + ")", first=v.stats.first_rejected[first_kind], details=details)
    return CheckResult("", "pass", 0, f"{counts.get('signed_ok', 0)} signed frames accepted", details=details)


@check("framing",
       "ArduPilot's parser is stream-based, so garbage on the link costs it valid samples (pymavlink's stream "
       "parser lost 10 valid messages to 5 bad datagrams); the sink parses each datagram on its own, counts bad "
       "data by reason and unknown ids separately, and loses none (research note §3.17, §4).")
def check_framing(v: LinkView) -> CheckResult:
    s = v.stats
    if s.datagrams == 0:
        return _skip("no datagrams received")
    n_bad = sum(s.bad.values())
    lost = max(s.messages - s.stream_parser_valid, 0)
    details = {"datagrams": s.datagrams, "messages": s.messages, "bad_by_reason": dict(s.bad),
               "unknown_message_ids": dict(s.unknown_ids), "stream_parser_would_lose": lost}
    if n_bad:
        first_reason = min(s.first_bad, key=lambda k: s.first_bad[k]["t_s"])
        return CheckResult("", "warn", n_bad, f"{n_bad} pieces of bad data (" + ", ".join(f"{k}: {c}" for k, c in s.bad.items())
                           + f"); a stream parser would have lost {lost} of {s.messages} valid messages",
                           first=s.first_bad[first_reason], details=details)
    return CheckResult("", "pass", 0, f"{s.datagrams} datagrams, {s.messages} messages, no bad data", details=details)


@check("message_types",
       "ArduPilot reads VISION_POSITION_ESTIMATE, GLOBAL_VISION_POSITION_ESTIMATE (x, y, z local NED metres, not "
       "lat/lon), VISION_SPEED_ESTIMATE, ODOMETRY, ATT_POS_MOCAP (covariance ignored, reset_counter 0), "
       "VISION_POSITION_DELTA (arrival time, at most one per 50 ms) and SET_GPS_GLOBAL_ORIGIN; TIMESYNC is "
       "answered but not used to correct vision timestamps (research note §1).")
def check_message_types(v: LinkView) -> CheckResult:
    by_type = dict(v.stats.by_type)
    details = {"by_type": by_type}
    if not v.of(VISION_MESSAGE_IDS).any():
        return CheckResult("", "fail", 0, "no usable vision message received: ArduPilot would never use ExternalNav "
                           f"(received: {', '.join(f'{k} {c}' for k, c in sorted(by_type.items())) or 'nothing'})",
                           details=details)
    words, status, bad = [], "pass", np.zeros(len(v.rec), bool)
    gvpe = v.of([MSG_GLOBAL_VISION_POSITION_ESTIMATE])
    latlon = gvpe & (np.abs(np.nan_to_num(v.rec.cols("x", "y"))) > GLOBAL_VPE_MAX_LOCAL_M).any(1)
    if latlon.any():
        status, bad = "fail", bad | latlon
        words.append(f"{int(latlon.sum())} GLOBAL_VISION_POSITION_ESTIMATE with x/y beyond 100 km: lat/lon sent "
                     "where local NED metres are meant")
    vpd = v.of([MSG_VISION_POSITION_DELTA])
    if vpd.any():
        conf = v.rec.col("confidence")
        bad_conf = vpd & ((conf < 0) | (conf > 100))
        fast = np.zeros(len(v.rec), bool)
        idx = np.flatnonzero(vpd)
        fast[idx[1:][np.diff(v.arrival_s[idx]) < 0.050]] = True
        if bad_conf.any():
            status, bad = "fail", bad | bad_conf
            words.append(f"{int(bad_conf.sum())} VISION_POSITION_DELTA confidences outside 0..100 %")
        if fast.any():
            status = "fail" if status == "fail" else "warn"
            bad |= fast
            words.append(f"{int(fast.sum())} VISION_POSITION_DELTA less than 50 ms apart: ArduPilot uses one per 50 ms")
    pose_kinds = [message_name(i) for i in (MSG_VISION_POSITION_ESTIMATE, MSG_GLOBAL_VISION_POSITION_ESTIMATE,
                                            MSG_ODOMETRY, MSG_ATT_POS_MOCAP) if v.of([i]).any()]
    if len(pose_kinds) > 1:
        status = "fail" if status == "fail" else "warn"
        words.append(f"several pose messages on one link ({', '.join(pose_kinds)}): ArduPilot fuses them all, "
                     "interleaved")
    notes = []
    if by_type.get("ATT_POS_MOCAP"):
        notes.append("ATT_POS_MOCAP: covariance ignored, reset_counter taken as 0")
    if by_type.get("TIMESYNC"):
        notes.append(f"{by_type['TIMESYNC']} TIMESYNC: not used for vision timestamps")
    details["notes"] = notes
    summary = "; ".join(words) if words else ", ".join(f"{k} {c}" for k, c in sorted(by_type.items())) or "nothing received"
    return CheckResult("", status, int(bad.sum()), summary, first_row=_first(bad), details=details)


@check("frame_conventions",
       "With VISO_TYPE = 1 nothing is rotated, offset or yaw-aligned (AP_VisualOdom_MAV.cpp): the sender must "
       "deliver the EKF's NED frame (z down) and the body FRD attitude; VISO_ORIENT is ignored; with compass yaw "
       "(EK3_SRC1_YAW = 1) the VO x axis must point north (research note §2, §3.12).")
def check_frame_conventions(v: LinkView) -> CheckResult:
    d = v.diagnosis
    if d is None:
        return _skip("needs ground truth (report(gt=...))")
    details = {"position": d.position, "attitude": d.attitude, "associated": d.n_associated,
               "time_source": "message" if v.time_base["ok"] else "arrival"}
    if d.status == "skip":
        return CheckResult("", "skip", 0, d.summary, details=details)
    count = int(v.pose.sum()) if d.status == "fail" else 0
    return CheckResult("", d.status, count, d.summary, first_row=_first(v.pose) if count else None, details=details)
