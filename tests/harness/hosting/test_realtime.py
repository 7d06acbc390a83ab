"""Real-time delivery (harness/hosting/realtime.py): frames at the camera rate in wall-clock time to a
navigator behind the frame transport, over real loopback TCP, MAVLink over real UDP to the sink
stamped with the real-time clock. A slowed navigator drops frames and they are counted; latency is
measured; a renderer slower than real time pauses the clock instead of delivering late frames."""

from __future__ import annotations

import json
import socket
import sys
import threading
import time
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest

from harness.hosting.base import NavigatorFailure
from harness.hosting.network import NetworkHost
from harness.hosting.realtime import RealtimeClock, realtime_steps
from harness.hosting.section import NavigatorSection
from harness.mavlink.config import SinkConfig
from harness.mavlink.sink import MavlinkSink
from harness.report.gate import evaluate_gate, frames_skipped_check, render_stall_check, write_junit
from nav_under_test import transport as ft
from nav_under_test.contract.bridge_config import BridgeConfig
from nav_under_test.transport.client import FrameClient

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

from network_navigators import CAL, SCRIPTED, ScriptedNavigator, sim_frames  # noqa: E402


@pytest.fixture(autouse=True)
def _scripted_navigator_allowed(allow_plugin):
    """network_navigators:ScriptedNavigator is a plug-in, allowed as --plugin network_navigators would."""
    allow_plugin("network_navigators")


FPS = 30.0


def test_realtime_clock_follows_the_wall_clock_and_pauses():
    clock = RealtimeClock()
    clock.start_at(5.0)
    assert abs(clock() - 5.0) < 0.01
    time.sleep(0.05)
    assert 5.04 < clock() < 5.2
    clock.pause()
    frozen = clock()
    time.sleep(0.05)
    assert clock() == frozen and clock.paused
    clock.resume()
    assert abs(clock() - frozen) < 0.01 and not clock.paused
    assert 0.04 < clock.paused_s < 0.2


@pytest.fixture
def rt_sink():
    clock = RealtimeClock()
    sink = MavlinkSink(SinkConfig(), clock=clock).start()
    yield sink, clock
    sink.stop()


def _host(sink, tmp_path, listen=None, timeout_s=10.0, **params) -> NetworkHost:
    section = NavigatorSection(kind=SCRIPTED, params=params, isolation="network", listen=listen, timeout_s=timeout_s)
    return NetworkHost(section, BridgeConfig(), f"udpout:127.0.0.1:{sink.port}", tmp_path / "navigator.log")


def _thread_client(host: NetworkHost, **params) -> threading.Thread:
    """A frame client in a thread of this process (for tests that need no process of its own)."""
    client = FrameClient(f"127.0.0.1:{host.bind()[1]}", ScriptedNavigator(ScriptedNavigator.Params(**params)))
    thread = threading.Thread(target=client.run, daemon=True)
    thread.start()
    return thread


def _deliver(frames, host, sink, clock, **kwargs):
    steps = realtime_steps(frames, host, sink, clock, FPS, **kwargs)
    out = []
    try:
        out = list(steps)
    finally:
        host.close()
        sink.wait_for(host.messages_sent, 2.0)
    return out, steps


def test_slowed_navigator_in_its_own_process_drops_frames_and_they_are_counted(rt_sink, tmp_path):
    sink, clock = rt_sink
    sleep_s, n = 0.1, 45  # 10 frames/s against 30: about two frames in three dropped
    host = _host(sink, tmp_path, sleep_s=sleep_s)
    host.start(CAL)
    out, steps = _deliver(sim_frames(n), host, sink, clock)
    s = steps.summary()
    assert [sim.frame.index for sim, _ in out] == list(range(n))  # every frame once, in order
    processed = [sim.frame.index for sim, step in out if step is not None]
    assert s["frames_delivered"] + s["frames_skipped_by_harness"] == n
    assert s["frames_processed"] == len(processed)
    assert s["frames_processed"] + s["frames_dropped_by_navigator"] + s["frames_skipped_by_harness"] == n
    assert 4 <= s["frames_processed"] <= 1.5 / sleep_s + 2  # at most what 1.5 s of 0.1 s frames allows
    assert s["frames_dropped_by_navigator"] >= n // 2
    assert processed[0] == 0 and processed[-1] == n - 1  # the first frame and the newest at the end
    assert abs(s["fps_delivered"] - FPS) < 3.0 and s["render_stalls"] == 0
    assert s["frames_prerendered"] == n and s["buffer_peak_mb"] < 1.0
    # the local child gets the pixels through shared memory, only the frames' fields over TCP
    assert s["frame_path"] == "shm" and s["frame_path_note"] is None
    assert s["shm_mb"] * 2**20 == s["frames_delivered"] * 24 * 32 * 3
    assert 0 < s["transport_mb"] * 2**20 < n * 400
    lat = s["latency_ms"]  # exposure middle -> MAVLink arrival at the sink, real-time clock
    assert lat["n"] == s["frames_processed"]
    assert lat["mean"] >= sleep_s * 1e3 and lat["p95"] < 2000.0
    view = sink.view()
    assert np.all((view.arrival_s - view.t_msg_s) >= sleep_s)  # nothing faster than the navigator's sleep
    assert s["navigator_ms"]["mean"] >= sleep_s * 1e3
    log = (tmp_path / "navigator.log").read_text()
    assert f"dropped {s['frames_dropped_by_navigator']}" in log


def test_fast_navigator_keeps_up(rt_sink, tmp_path):
    sink, clock = rt_sink
    host = _host(sink, tmp_path, listen="127.0.0.1:0")
    thread = _thread_client(host)
    host.start(CAL)
    out, steps = _deliver(sim_frames(30), host, sink, clock)
    thread.join(5.0)
    s = steps.summary()
    assert s["frames_processed"] >= 20 and s["frames_skipped_by_harness"] == 0
    assert s["latency_ms"]["n"] == s["frames_processed"] and 0.0 <= s["latency_ms"]["mean"] < 500.0
    assert s["delivery_lag_ms"]["n"] == 30 and s["delivery_lag_ms"]["mean"] < 50.0


def _slow_render(frames, render_s: float, after: int):
    """SimFrames, sleeping ``render_s`` before each one from index ``after`` on (a renderer at 1/render_s fps)."""
    for sim in frames:
        if sim.frame.index >= after:
            time.sleep(render_s)
        yield sim


def test_renderer_slower_than_real_time_pauses_the_clock(rt_sink, tmp_path):
    sink, clock = rt_sink
    host = _host(sink, tmp_path, listen="127.0.0.1:0")
    thread = _thread_client(host)
    host.start(CAL)
    frame_bytes = 24 * 32 * 3
    assert host.frame_path == "shm"  # a client on loopback: a prepared frame is its image, nothing encoded
    per_frame = frame_bytes + 200
    budget = 4 * per_frame  # about 4 frames ahead
    out, steps = _deliver(_slow_render(sim_frames(24), 0.08, after=4), host, sink, clock, buffer_bytes=budget)
    thread.join(5.0)
    s = steps.summary()
    assert len(out) == 24 and s["frames_prerendered"] <= 5
    assert s["render_stalls"] >= 5 and s["render_stall_s"] > 0.3  # 20 frames at 12.5 fps against 30
    assert s["frames_skipped_by_harness"] == 0  # late renders are waited for, never skipped
    assert s["buffer_peak_mb"] * 2**20 <= budget + per_frame
    assert s["delivery_lag_ms"]["p95"] < 60.0  # each frame sent at its own mission time
    assert 0.0 <= s["latency_ms"]["mean"] < 500.0  # and latency measured from it, not from the stall
    check = render_stall_check(s, "rendered live")  # a stall is a fault of the run: its gate fails
    _assert_fails_the_gate(check, "realtime.render_stalls", f"{s['render_stalls']} render stalls", "RenderStalled",
                           tmp_path)


def _assert_fails_the_gate(check, name: str, reason_start: str, junit_type: str, tmp_path) -> None:
    """A real-time fault: the check named ``name`` fails with its reason, fails the gate, and is a junit
    failure of type ``junit_type``."""
    assert check.name == name and check.verdict == "fail"
    assert check.reason.startswith(reason_start)
    gate = evaluate_gate([], {}, checks=[check])
    assert not gate.passed
    write_junit(tmp_path / "junit.xml", gate)
    failure = ElementTree.parse(tmp_path / "junit.xml").getroot().find("testsuite/testcase/failure")
    assert failure.get("type") == junit_type


def test_a_client_that_reads_slowly_makes_the_harness_skip_frames(rt_sink, tmp_path):
    sink, clock = rt_sink
    host = _host(sink, tmp_path, listen="127.0.0.1:0")
    port = host.bind()[1]

    def slow_reader():  # a small receive window and 10 frames/s of reading: the harness's sends block
        conn = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        conn.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 64 * 1024)
        conn.connect(("127.0.0.1", port))
        reader = ft.MessageReader(conn)
        ft.send_message(conn, ft.Hello("slow reader"))
        reader.read(5.0)
        ft.send_message(conn, ft.Ready("none"))
        while not isinstance(msg := reader.read(10.0), ft.Bye):
            time.sleep(0.1)
            ft.send_message(conn, ft.Result.from_estimate(msg.frame.index, None, msg.frame.t_s, False, 0, 0.0))
        ft.send_message(conn, ft.Bye(""))
        conn.close()

    thread = threading.Thread(target=slow_reader, daemon=True)
    thread.start()
    host.start(CAL)
    n = 45
    out, steps = _deliver(sim_frames(n, h=600, w=600), host, sink, clock)  # 1 MB frames
    thread.join(5.0)
    s = steps.summary()
    assert len(out) == n and s["frames_skipped_by_harness"] > 0
    assert s["frames_processed"] + s["frames_dropped_by_navigator"] + s["frames_skipped_by_harness"] == n
    assert s["frames_dropped_by_navigator"] == 0  # this client drops nothing: the harness did
    assert s["send_ms"]["max"] > 50.0  # sends blocked on the full TCP window
    check = frames_skipped_check(s)  # frames the navigator never saw: a fault of the run, its gate fails
    _assert_fails_the_gate(check, "realtime.frames_skipped",
                           f"{s['frames_skipped_by_harness']} frames skipped by the harness", "FramesSkipped", tmp_path)


def test_navigator_failure_and_hang_in_real_time_are_raised(rt_sink, tmp_path):
    sink, clock = rt_sink
    host = _host(sink, tmp_path, listen="127.0.0.1:0", raise_at=3)
    thread = _thread_client(host, raise_at=3)
    host.start(CAL)
    with pytest.raises(NavigatorFailure, match="scripted failure at frame 3") as info:
        _deliver(sim_frames(30), host, sink, clock)
    assert info.value.kind == "crash"
    thread.join(5.0)

    host = _host(sink, tmp_path, listen="127.0.0.1:0", timeout_s=0.5)
    _thread_client(host, hang_at=2)  # its thread sleeps on; a daemon
    host.start(CAL)
    t0 = time.monotonic()
    with pytest.raises(NavigatorFailure, match="did not answer frame 2 within 0.5 s") as info:
        _deliver(sim_frames(300), host, sink, clock)
    assert info.value.kind == "hang" and time.monotonic() - t0 < 8.0  # not the 10 s the 300 frames last


def test_realtime_needs_a_host_that_can_submit():
    with pytest.raises(TypeError, match="prepare/submit/poll"):
        realtime_steps([], object(), None, RealtimeClock(), FPS)


def test_full_small_realtime_run(tmp_path):
    from harness.run.runner import run_scenario
    from harness.scenario import load_scenario

    scenario = load_scenario(HERE.parents[2] / "scenarios" / "demo.yaml", {
        "camera": {"render_scale": 0.1}, "recording": {"enabled": False},
        "navigator": {"kind": SCRIPTED, "params": {"sleep_s": 0.06}}})  # in_process: real time runs it in a child
    result = run_scenario(scenario, tmp_path / "run", max_frames=30, progress=False, realtime=True)
    report = json.loads((tmp_path / "run" / "report.json").read_text())
    run, rt = report["run"], report["run"]["realtime"]
    assert run["navigator_failure"] is None and run["frames_run"] == 30
    assert rt["frames_delivered"] + rt["frames_skipped_by_harness"] == 30 and rt["frames_dropped_by_navigator"] > 0
    assert run["states"].get("DROPPED", 0) == rt["frames_dropped_by_navigator"] + rt["frames_skipped_by_harness"]
    assert run["states"]["OK"] == rt["frames_processed"]
    # the navigator tracked every frame it worked on: its drops are no tracking loss to bookmark
    assert set(run["states"]) == {"OK", "DROPPED"}
    assert [b for b in report["bookmarks"] if b["kind"] == "tracking_lost"] == []
    assert rt["latency_ms"]["n"] > 0 and rt["latency_ms"]["mean"] >= 60.0
    assert rt["frame_path"] == "shm" and run["frame_path"] == "shm"  # the local child: pixels through /dev/shm
    assert report["metrics"]["realtime_drop_ratio"] == rt["drop_ratio"]
    assert "local frame client" in (tmp_path / "run" / "navigator.log").read_text()
    assert result.exit_code in (0, 1)
