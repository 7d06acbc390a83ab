"""Real-time delivery: frames at the camera's rate in wall-clock time, the navigator never waited for.

``harness run --realtime`` replaces the lockstep loop (runner.lockstep_steps) with
:func:`realtime_steps`. The navigator runs in its own process behind the frame transport (a
NetworkHost: a local frame client the harness starts, or a remote one); each frame is sent when the
mission clock reaches its timestamp, whether or not the navigator has finished the previous one.
The frame client keeps only the newest frame it has not started on and answers every frame it
replaced with DROPPED, so a navigator slower than the camera skips frames as it would on the
vehicle, and the drops are counted.

Clock: :class:`RealtimeClock` is mission time that follows the wall clock, offset so that mission time
equals each frame's timestamp (``frame.t_s``, the exposure middle) when the frame is sent. The sink
stamps arrivals with it, so its latency (exposure middle -> MAVLink arrival) is the real one: the
navigator's compute, the waiting for a free navigator, and both transports.

Rendering is slower than real time on a CPU (5-10 fps at full resolution). The frames are therefore
rendered ahead into a bounded buffer (``buffer_bytes``, 1 GiB by default: the whole of a short run at a
reduced resolution, about 3.5 s of full-resolution raw frames) before the clock starts, and rendering
goes on (in the calling thread, while a pacer thread sends) as frames leave the buffer. When the
renderer falls behind and the next frame is not ready at its time, the mission clock is paused until
it is (a "render stall", counted with its duration), so timestamps and latencies stay true; the
navigator then sees gaps at those points, never frames late against the clock. A run with no stall
delivered every frame at exactly the camera's rate.

Sending never waits for the navigator, only for TCP (and, on the shared-memory path, for a slot
of the ring the client has answered): when a send blocks (a link slower than the
frames, a client that does not read), later frames are sent late in a burst, and once the pacer is
more than ``SKIP_BEHIND_S`` behind the camera clock it skips to the newest due frame; skipped frames
are counted apart from the navigator's drops.

Yields (SimFrame, StepResult | None) in frame order, each as soon as its fate is known: a StepResult
for a frame the navigator processed, None for one it dropped or one the harness skipped.
``stats`` / ``summary()`` count everything.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from harness.hosting.base import StepResult
from nav_under_test.transport import ResultStatus

#: the default bound on frames rendered ahead and not yet yielded, bytes (images and encoded frames)
DEFAULT_BUFFER_BYTES = 1 << 30
#: how far behind the camera clock the pacer may fall before it skips frames, s
SKIP_BEHIND_S = 0.2
_POLL_S = 0.02


class RealtimeClock:
    """Mission time = ``time.monotonic()`` - offset; :meth:`start_at` sets the offset so that mission
    time is ``t_s`` now; :meth:`pause` freezes it (render stall) and :meth:`resume` lets it run on from
    where it stopped. Before ``start_at`` it counts seconds since construction. Thread-safe: one writer,
    any number of readers (the state is swapped as one tuple)."""

    def __init__(self) -> None:
        self._state = (time.monotonic(), None)  # (offset s, frozen mission s or None)
        self.paused_s = 0.0
        self._paused_wall: float | None = None

    def start_at(self, t_s: float) -> None:
        self._state = (time.monotonic() - float(t_s), None)

    def pause(self) -> None:
        if self._state[1] is None:
            self._paused_wall = time.monotonic()
            self._state = (self._state[0], self())

    def resume(self) -> None:
        frozen = self._state[1]
        if frozen is not None:
            now = time.monotonic()
            self.paused_s += now - self._paused_wall
            self._state = (now - frozen, None)

    @property
    def paused(self) -> bool:
        return self._state[1] is not None

    def __call__(self) -> float:
        offset, frozen = self._state
        return frozen if frozen is not None else time.monotonic() - offset


def _ms_stats(values) -> dict:
    """{mean, p95, max, n} of the finite values (ms), None entries when there are none."""
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if not len(v):
        return {"mean": None, "p95": None, "max": None, "n": 0}
    return {"mean": float(v.mean()), "p95": float(np.percentile(v, 95)), "max": float(v.max()), "n": int(len(v))}


@dataclass
class RealtimeStats:
    """Counts and timings of one real-time run (see ``RealtimeDelivery.summary`` for the report).

    delivery_lag_ms: per frame sent, how long after its time it was sent (thread wake-up, GIL);
    send_ms: how long the send took; round_trip_ms: send -> RESULT received (processed frames),
    wall ms; navigator_ms: the client's Navigator.process times.
    """

    fps: float
    buffer_bytes: int
    frames_rendered: int = 0
    frames_prerendered: int = 0
    frames_delivered: int = 0
    frames_processed: int = 0
    frames_dropped_by_navigator: int = 0
    frames_skipped_by_harness: int = 0
    render_stalls: int = 0
    render_stall_s: float = 0.0
    buffer_peak_bytes: int = 0
    first_send_s: float | None = None
    last_send_s: float | None = None
    delivery_lag_ms: list = field(default_factory=list)
    send_ms: list = field(default_factory=list)
    round_trip_ms: list = field(default_factory=list)
    navigator_ms: list = field(default_factory=list)


class _Slot:
    """One rendered frame on its way: its SimFrame, encoded bytes until sent, and its fate."""

    __slots__ = ("sim", "data", "nbytes", "due_s", "fate", "step")

    def __init__(self, sim, data: bytes) -> None:
        self.sim = sim
        self.data = data
        self.nbytes = int(sim.frame.image.nbytes) + len(data)
        self.due_s = float(sim.frame.t_s) + sim.delivery_delay_s  # sent when a delaying codec has decoded it
        self.fate: str | None = None  # "processed" | "dropped" | "skipped"
        self.step: StepResult | None = None


class RealtimeDelivery:
    """An iterable of (SimFrame, StepResult | None); see the module docstring. One pass only."""

    def __init__(self, frames, host, sink, clock: RealtimeClock, fps: float, buffer_bytes: int = DEFAULT_BUFFER_BYTES):
        for method in ("prepare", "submit", "poll"):
            if not callable(getattr(host, method, None)):
                raise TypeError(f"real-time delivery needs a host with prepare/submit/poll (a NetworkHost), "
                                f"got {type(host).__name__}")
        if not fps > 0:
            raise ValueError(f"fps must be > 0, got {fps}")
        self._frames = iter(frames)
        self._host = host
        self._sink = sink  # never waited on (the MAVLink arrives when it arrives); read for the latency
        self._clock = clock
        self._period_s = 1.0 / float(fps)
        self.skip_behind_s = SKIP_BEHIND_S
        self.stats = RealtimeStats(fps=float(fps), buffer_bytes=int(buffer_bytes))
        self._cond = threading.Condition()
        self._to_send: deque[_Slot] = deque()
        self._by_index: dict[int, _Slot] = {}
        self._exhausted = False
        self._stop = False
        self._bytes = 0
        self._pacer_error: BaseException | None = None
        self._pacer: threading.Thread | None = None

    # ---- rendering (calling thread) ------------------------------------------------------------
    def _render_one(self, order: deque) -> bool:
        """Render and encode the next frame into the buffer; False when the source is exhausted."""
        try:
            sim = next(self._frames)
        except StopIteration:
            with self._cond:
                self._exhausted = True
                self._cond.notify_all()
            return False
        slot = _Slot(sim, self._host.prepare(sim.frame, sim.sensors))
        with self._cond:
            self._to_send.append(slot)
            self._by_index[sim.frame.index] = slot
            self._bytes += slot.nbytes
            self.stats.buffer_peak_bytes = max(self.stats.buffer_peak_bytes, self._bytes)
            self._cond.notify_all()
        order.append(slot)
        self.stats.frames_rendered += 1
        return True

    def _has_room(self) -> bool:
        with self._cond:
            return self._bytes < self.stats.buffer_bytes

    # ---- pacing (pacer thread) -----------------------------------------------------------------
    def _pace(self) -> None:
        clock, stats = self._clock, self.stats
        last_due = None
        try:
            while True:
                with self._cond:
                    while not self._to_send and not self._exhausted and not self._stop:
                        expected = (last_due + self._period_s) if last_due is not None else None
                        if expected is not None and clock() >= expected and not clock.paused:
                            clock.pause()  # the renderer is late: stop mission time until the frame is here
                            stats.render_stalls += 1
                        wait = _POLL_S if expected is None or clock.paused else max(expected - clock(), 0.0) + 1e-4
                        self._cond.wait(wait)
                    if clock.paused:
                        clock.resume()
                    if self._stop or not self._to_send:
                        return
                    slot = self._to_send[0]
                while (ahead := slot.due_s - clock()) > 0:
                    time.sleep(min(ahead, 0.05))
                with self._cond:
                    # far behind (a send blocked: the link or the client does not keep up): skip to the
                    # newest due frame. A pacer merely woken late sends its due frames in a burst.
                    while (len(self._to_send) >= 2 and clock() >= self._to_send[1].due_s
                           and clock() - self._to_send[0].due_s > self.skip_behind_s):
                        skipped = self._to_send.popleft()
                        self._bytes -= len(skipped.data)
                        skipped.nbytes -= len(skipped.data)
                        skipped.fate, skipped.data = "skipped", None
                        stats.frames_skipped_by_harness += 1
                    slot = self._to_send.popleft()
                t_send = clock()
                self._host.submit(slot.sim.frame.index, slot.data)
                t_done = clock()
                with self._cond:
                    self._bytes -= len(slot.data)
                    slot.nbytes -= len(slot.data)
                    slot.data = None
                stats.frames_delivered += 1
                stats.delivery_lag_ms.append((t_send - slot.due_s) * 1e3)
                stats.send_ms.append((t_done - t_send) * 1e3)
                stats.first_send_s = t_send if stats.first_send_s is None else stats.first_send_s
                stats.last_send_s = t_send
                last_due = slot.due_s
        except BaseException as exc:  # noqa: BLE001 - handed to the calling thread, which raises it
            with self._cond:
                self._pacer_error = exc
                self._cond.notify_all()
        finally:
            if clock.paused:
                clock.resume()
            stats.render_stall_s = clock.paused_s

    # ---- results (calling thread) --------------------------------------------------------------
    def _collect(self, timeout_s: float) -> None:
        for reply in self._host.poll(timeout_s):
            r = reply.result
            slot = self._by_index.get(r.frame_index)
            if slot is None or slot.fate is not None:
                continue  # a late answer for a frame already decided (or not ours)
            if r.status == ResultStatus.PROCESSED:
                slot.fate = "processed"
                slot.step = StepResult(r.estimate(), r.sent, r.messages_sent, r.navigator_ms)
                self.stats.frames_processed += 1
                self.stats.round_trip_ms.append(reply.round_trip_ms)
                self.stats.navigator_ms.append(r.navigator_ms)
            else:
                slot.fate = "dropped"
                self.stats.frames_dropped_by_navigator += 1

    def __iter__(self):
        order: deque[_Slot] = deque()  # rendered, not yet yielded, in frame order
        while self._has_room() and self._render_one(order):
            pass
        self.stats.frames_prerendered = self.stats.frames_rendered
        if not order:
            return
        self._clock.start_at(order[0].due_s)
        self._pacer = threading.Thread(target=self._pace, name="realtime-pacer", daemon=True)
        self._pacer.start()
        try:
            while order or not self._exhausted:
                if self._pacer_error is not None:
                    raise self._pacer_error
                self._collect(0.0)
                while order and order[0].fate is not None:
                    slot = order.popleft()
                    with self._cond:
                        self._bytes -= slot.nbytes
                        del self._by_index[slot.sim.frame.index]
                    yield slot.sim, slot.step
                if not self._exhausted and self._has_room():
                    self._render_one(order)
                elif order:
                    self._collect(_POLL_S)
        finally:
            with self._cond:
                self._stop = True
                self._cond.notify_all()
            self._pacer.join(10.0)
            close = getattr(self._frames, "close", None)
            if close is not None:  # stop the frame source's own work (a prefetch thread) before it is closed
                close()

    def summary(self, sink_report: dict | None = None) -> dict:
        """The run's real-time figures for report.json's run.realtime (JSON-serialisable). With the
        sink's report, its latency (exposure middle -> MAVLink arrival, ms) is included."""
        s = self.stats
        span_s = (s.last_send_s - s.first_send_s) if s.first_send_s is not None and s.last_send_s is not None else 0.0
        out = {
            "fps_camera": s.fps,
            "fps_delivered": (s.frames_delivered - 1) / span_s if span_s > 0 else None,
            "frames_rendered": s.frames_rendered, "frames_prerendered": s.frames_prerendered,
            "frames_delivered": s.frames_delivered, "frames_processed": s.frames_processed,
            "frames_dropped_by_navigator": s.frames_dropped_by_navigator,
            "frames_skipped_by_harness": s.frames_skipped_by_harness,
            "drop_ratio": (s.frames_dropped_by_navigator + s.frames_skipped_by_harness) / s.frames_rendered
            if s.frames_rendered else None,
            "render_stalls": s.render_stalls, "render_stall_s": s.render_stall_s,
            "buffer_budget_mb": s.buffer_bytes / 2**20, "buffer_peak_mb": s.buffer_peak_bytes / 2**20,
            "delivery_lag_ms": _ms_stats(s.delivery_lag_ms), "send_ms": _ms_stats(s.send_ms),
            "round_trip_ms": _ms_stats(s.round_trip_ms), "navigator_ms": _ms_stats(s.navigator_ms),
        }
        sent_bytes = getattr(self._host, "bytes_sent", None)
        out["frame_path"] = getattr(self._host, "frame_path", None)  # "shm" | "tcp" | "tcp+jpeg"
        out["frame_path_note"] = getattr(self._host, "frame_path_note", None)
        out["transport_mb"] = sent_bytes / 2**20 if sent_bytes is not None else None
        out["transport_mbit_s"] = sent_bytes * 8e-6 / span_s if sent_bytes is not None and span_s > 0 else None
        shm_bytes = getattr(self._host, "shm_bytes", None)
        out["shm_mb"] = shm_bytes / 2**20 if shm_bytes is not None else None
        out["latency_ms"] = self.latency_ms()
        latency = (sink_report or {}).get("latency") or {}
        out["sink_latency_check"] = {"measurable": latency.get("measurable"),
                                     **{k: latency.get(f"{k}_ms") for k in ("mean", "p95", "max")}}
        return out

    def latency_ms(self) -> dict:
        """{mean, p95, max, n}: exposure middle -> arrival at the sink, ms, of every pose message the sink
        accepted (its arrival clock is this run's RealtimeClock; message time = usec - time offset).
        Unlike the sink's latency check this does not first require the time base to be proven from
        the timestamps' slope, which a short run with a navigator's varying latency may not allow."""
        if self._sink is None:
            return _ms_stats([])
        view = self._sink.view()
        mask = view.pose & view.timestamped
        return _ms_stats((view.arrival_s[mask] - view.t_msg_s[mask]) * 1e3)


def realtime_steps(frames, host, sink, clock: RealtimeClock, fps: float,
                   buffer_bytes: int = DEFAULT_BUFFER_BYTES) -> RealtimeDelivery:
    """Real-time delivery of ``frames`` (SimFrames) through ``host`` (prepare/submit/poll) at the
    camera's rate; iterate it for (SimFrame, StepResult | None); ``.summary(sink_report)`` after."""
    return RealtimeDelivery(frames, host, sink, clock, fps, buffer_bytes)
