"""Frames through shared memory to a frame client on this machine (harness/hosting/network.py,
nav_under_test/transport/shm.py), with real parts: loopback TCP, POSIX shared memory, frame clients in
child processes. Pixels arrive bit for bit; a slow navigator never sees a slot reused under it and
the harness waits for an answered slot instead of overwriting one; when shared memory cannot be had
or mapped the run goes on over TCP and says so; the harness's segment is gone after a client crash
and after the harness itself is killed."""

from __future__ import annotations

import dataclasses
import errno
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from harness.hosting import network
from harness.hosting.base import NavigatorFailure
from harness.hosting.network import NetworkHost
from harness.hosting.realtime import RealtimeClock, realtime_steps
from harness.hosting.section import NavigatorSection
from harness.mavlink.config import SinkConfig
from harness.mavlink.sink import MavlinkSink
from harness.run.runner import lockstep_steps
from nav_under_test import transport as ft
from nav_under_test.contract.bridge_config import BridgeConfig
from nav_under_test.contract.navigator import Frame
from nav_under_test.transport import shm
from nav_under_test.transport.client import FrameClient

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

from network_navigators import CAL, SCRIPTED, ScriptedNavigator, image_digest, sim_frames  # noqa: E402

pytestmark = pytest.mark.skipif(not shm.client_can_attach(), reason="needs POSIX shared memory in /dev/shm")

#: a 640x480 camera (0.92 MB frames), otherwise CAL
VGA = dataclasses.replace(CAL, width_px=640, height_px=480, cx_px=320.0, cy_px=240.0)


@pytest.fixture(autouse=True)
def _scripted_navigator_allowed(allow_plugin):
    allow_plugin("network_navigators")


def _host(sink, tmp_path, listen=None, timeout_s=10.0, **params) -> NetworkHost:
    section = NavigatorSection(kind=SCRIPTED, params=params, isolation="network", listen=listen, timeout_s=timeout_s)
    return NetworkHost(section, BridgeConfig(), f"udpout:127.0.0.1:{sink.port}", tmp_path / "navigator.log")


def _segment(name: str) -> str:
    return os.path.join(shm.SHM_DIR, name)


def _ours() -> set[str]:
    """The segments this test process created (its pid is in their names)."""
    return {n for n in os.listdir(shm.SHM_DIR) if n.startswith(f"{shm.NAME_PREFIX}{os.getpid()}_")}


def _lockstep(host, sink, frames):
    try:
        return list(lockstep_steps(iter(frames), host, sink, sink.test_clock))
    finally:
        host.close()


def test_the_local_child_gets_every_frame_bit_for_bit_through_shared_memory(sink, tmp_path):
    frames = list(sim_frames(6, h=480, w=640))
    grey = frames[-1]  # a grey frame travels the same way
    frames[-1] = dataclasses.replace(grey, frame=Frame(grey.frame.index, grey.frame.t_s,
                                                       np.ascontiguousarray(grey.frame.image[:, :, 1]), grey.frame.key))
    host = _host(sink, tmp_path, digest=True)
    host.start(VGA)
    assert host.frame_path == "shm" and host.frame_path_note is None
    name = host._ring.name
    assert os.path.exists(_segment(name))
    steps = _lockstep(host, sink, frames)
    for sim, step in steps:
        assert step.estimate.info["digest"] == image_digest(sim.frame.image), sim.frame.index
        assert step.estimate.info["shape"] == list(sim.frame.image.shape)
    assert host.shm_bytes == sum(sim.frame.image.nbytes for sim in frames)
    assert host.bytes_sent < 6 * 1000  # FRAMEs without pixels, HELLO..BYE
    assert not os.path.exists(_segment(name))  # unlinked at close
    log = (tmp_path / "navigator.log").read_text()
    assert f"created shared memory {name}: 4 slots of {640 * 480 * 3} bytes" in log
    assert "(frame path shm)" in log and f"unlinked shared memory {name}" in log
    assert "SHM frames (shm)" in log  # the client's own line
    assert host._proc.returncode == 0


def test_a_slow_navigator_never_sees_a_reused_slot_in_real_time(tmp_path):
    """10 frames/s against 30, 4 slots: slots are rewritten every few frames, and every frame the
    navigator processed is still the frame sent, checked after its 0.1 s of work."""
    clock = RealtimeClock()
    rt_sink = MavlinkSink(SinkConfig(), clock=clock).start()
    try:
        frames = list(sim_frames(60, h=480, w=640))
        digests = {sim.frame.index: image_digest(sim.frame.image) for sim in frames}
        host = _host(rt_sink, tmp_path, sleep_s=0.1, digest=True)
        host.start(VGA)
        assert host.frame_path == "shm"
        steps = realtime_steps(iter(frames), host, rt_sink, clock, 30.0)
        try:
            out = list(steps)
        finally:
            host.close()
    finally:
        rt_sink.stop()
    s = steps.summary()
    processed = [(sim, step) for sim, step in out if step is not None]
    assert len(out) == 60 and len(processed) == s["frames_processed"] >= 4
    for sim, step in processed:
        assert step.estimate.info["digest"] == digests[sim.frame.index], sim.frame.index
    assert s["frames_dropped_by_navigator"] >= 20 and s["frames_skipped_by_harness"] == 0
    assert s["frame_path"] == "shm" and s["shm_mb"] * 2**20 == s["frames_delivered"] * 640 * 480 * 3
    assert s["frames_delivered"] > 4 * NetworkHost.SHM_SLOTS  # every slot rewritten several times
    assert "dropped 0" not in (tmp_path / "navigator.log").read_text()


def test_a_slot_is_written_again_only_after_the_client_answered_its_frame(sink, tmp_path):
    """A hand-written client maps the ring, takes four frames (every slot) without answering, waits,
    checks all four are intact, then answers: the harness's fifth send waited for that answer and
    went into the answered frame's slot."""
    frames = list(sim_frames(8, h=480, w=640))
    host = _host(sink, tmp_path, listen="127.0.0.1:0")
    port = host.bind()[1]
    seen: dict[int, tuple[int, bool]] = {}  # frame index -> (slot, pixels equal)
    answered_at: dict[int, float] = {}

    def holding_client():
        conn = ft.connect(("127.0.0.1", port), 10.0)
        reader = ft.MessageReader(conn)
        ft.send_message(conn, ft.Hello("holder", capabilities=ft.CAP_SHM))
        session = reader.read(5.0)
        ring = shm.RingReader(session.config["shm"])
        ft.send_message(conn, ft.Ready("holder", ft.CAP_SHM))
        held = [reader.read(5.0) for _ in range(4)]
        time.sleep(0.5)  # the harness wants to send frame 4 meanwhile: every slot is held
        for msg in held:
            image = ring.read(msg.shm.slot, msg.shm.seq, msg.frame.image.shape)
            seen[msg.frame.index] = (msg.shm.slot, np.array_equal(image, frames[msg.frame.index].frame.image))
        for msg in held:
            answered_at[msg.frame.index] = time.monotonic()
            ft.send_message(conn, ft.Result.dropped(msg.frame.index, msg.frame.t_s, 0))
        while not isinstance(msg := reader.read(10.0), ft.Bye):
            image = ring.read(msg.shm.slot, msg.shm.seq, msg.frame.image.shape)
            seen[msg.frame.index] = (msg.shm.slot, np.array_equal(image, frames[msg.frame.index].frame.image))
            ft.send_message(conn, ft.Result.dropped(msg.frame.index, msg.frame.t_s, 0))
        ft.send_message(conn, ft.Bye(""))
        ring.close()
        conn.close()

    thread = threading.Thread(target=holding_client, daemon=True)
    thread.start()
    host.start(VGA)
    assert host.frame_path == "shm"  # a client on loopback, even one the harness did not start
    sent_at = {}
    try:
        for sim in frames:
            host.submit(sim.frame.index, host.prepare(sim.frame, sim.sensors))
            sent_at[sim.frame.index] = time.monotonic()
        deadline = time.monotonic() + 5.0
        answered = set()
        while len(answered) < len(frames) and time.monotonic() < deadline:
            answered |= {r.result.frame_index for r in host.poll(0.1)}
    finally:
        host.close()
    thread.join(5.0)
    assert answered == set(range(8))
    assert all(ok for _, ok in seen.values()) and sorted(seen) == list(range(8))  # bit for bit, held or not
    assert sent_at[4] >= answered_at[0]  # frame 4 waited for a slot to be answered
    assert seen[4][0] == seen[0][0]  # ... and took the slot of frame 0, the first answered
    assert {seen[i][0] for i in range(4)} == {0, 1, 2, 3}


def test_no_room_for_shared_memory_falls_back_to_tcp_and_says_so(sink, tmp_path, monkeypatch, capfd):
    def no_space(fd, offset, length):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(shm.os, "posix_fallocate", no_space)  # /dev/shm too small for the ring
    before = _ours()
    frames = list(sim_frames(4, h=480, w=640))
    host = _host(sink, tmp_path, digest=True)
    host.start(VGA)
    assert host.frame_path == "tcp" and host._ring is None
    assert host.frame_path_note.startswith("shared memory unavailable: [Errno 28] No space left on device")
    steps = _lockstep(host, sink, frames)
    for sim, step in steps:  # the same frames, over TCP
        assert step.estimate.info["digest"] == image_digest(sim.frame.image)
    assert host.shm_bytes == 0 and host.bytes_sent > 4 * 640 * 480 * 3
    assert _ours() == before  # the segment that could not be filled was unlinked
    log = (tmp_path / "navigator.log").read_text()
    assert "shared memory unavailable" in log and "frames over TCP" in log and "(frame path tcp)" in log
    assert "RAW frames (tcp)" in log  # the client was told raw frames
    assert "frames go to the navigator over TCP" in capfd.readouterr().err


def test_a_client_that_cannot_map_the_ring_gets_tcp_and_the_ring_is_unlinked(sink, tmp_path, monkeypatch):
    host = _host(sink, tmp_path, listen="127.0.0.1:0", digest=True)
    client = FrameClient(f"127.0.0.1:{host.bind()[1]}", ScriptedNavigator(ScriptedNavigator.Params(digest=True)),
                         log=open(tmp_path / "client.log", "w"))
    monkeypatch.setattr(shm.RingReader, "directory", str(tmp_path / "no_dev_shm"))  # not the harness's /dev/shm
    thread = threading.Thread(target=client.run, daemon=True)
    thread.start()
    before = _ours()
    host.start(VGA)
    assert host.frame_path == "tcp" and "could not map" in host.frame_path_note
    assert _ours() <= before  # given back at once
    frames = list(sim_frames(3, h=480, w=640))
    for sim, step in _lockstep(host, sink, frames):
        assert step.estimate.info["digest"] == image_digest(sim.frame.image)
    thread.join(5.0)
    assert client.frame_path == "tcp"
    assert "cannot map the harness's shared memory" in (tmp_path / "client.log").read_text()


@pytest.mark.parametrize("how, path, note", [
    ({"image_encoding": ft.ImageEncoding.JPEG}, "tcp+jpeg", None),
    ({"shared_memory": False}, "tcp", None),
    ("remote", "tcp", "the client is on another machine"),
])
def test_jpeg_clients_clients_not_offering_and_remote_clients_keep_tcp(sink, tmp_path, monkeypatch, how, path, note):
    if how == "remote":
        monkeypatch.setattr(network, "_is_loopback", lambda host: False)
        how = {}
    host = _host(sink, tmp_path, listen="127.0.0.1:0")
    client = FrameClient(f"127.0.0.1:{host.bind()[1]}", ScriptedNavigator(ScriptedNavigator.Params()), **how)
    thread = threading.Thread(target=client.run, daemon=True)
    thread.start()
    host.start(CAL)
    assert host.frame_path == path and host.frame_path_note == note and host._ring is None
    steps = _lockstep(host, sink, sim_frames(3))
    assert all(step.estimate is not None for _, step in steps)
    thread.join(5.0)
    assert client.frame_path == path and host.shm_bytes == 0


@pytest.mark.parametrize("params, kind", [({"kill_at": 2}, "crash"), ({"exit_at": 2}, "exit")])
def test_no_segment_is_left_after_the_client_crashes(sink, tmp_path, params, kind):
    host = _host(sink, tmp_path, **params)
    with pytest.raises(NavigatorFailure) as info:
        try:
            host.start(VGA)
            name = host._ring.name
            assert os.path.exists(_segment(name))
            for sim in sim_frames(10, h=480, w=640):
                host.step(sim.frame, sim.sensors)
        finally:
            host.close()
    assert info.value.kind == kind
    assert not os.path.exists(_segment(name))


_KILLED_HARNESS = """
import dataclasses, sys, time
sys.path.insert(0, {here!r})
from harness.hosting.network import NetworkHost
from harness.hosting.section import NavigatorSection
from harness.scenario import allow_plugins
from nav_under_test.contract.bridge_config import BridgeConfig
from network_navigators import CAL, SCRIPTED
VGA = dataclasses.replace(CAL, width_px=640, height_px=480, cx_px=320.0, cy_px=240.0)
allow_plugins(["network_navigators"])
host = NetworkHost(NavigatorSection(kind=SCRIPTED, isolation="network"), BridgeConfig(), "udpout:127.0.0.1:9",
                   {log!r})
host.start(VGA)
print(host._ring.name, host._proc.pid, flush=True)
time.sleep(120)
"""


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_no_segment_is_left_when_the_harness_itself_is_killed(tmp_path, sig):
    """No close() runs: Python's resource tracker, which outlives the harness, unlinks the segment."""
    script = _KILLED_HARNESS.format(here=str(HERE), log=str(tmp_path / "navigator.log"))
    stderr = open(tmp_path / "harness.err", "w+")
    harness = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=stderr, text=True,
                               env={**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)})
    child_pid = None
    try:
        line = harness.stdout.readline()
        assert line, f"the harness process said nothing: {(tmp_path / 'harness.err').read_text()[-2000:]}"
        name, child = line.split()
        child_pid = int(child)
        assert os.path.exists(_segment(name))
        harness.send_signal(sig)
        assert harness.wait(10.0) == -sig
        deadline = time.monotonic() + 10.0
        while os.path.exists(_segment(name)) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not os.path.exists(_segment(name))
    finally:
        if harness.poll() is None:
            harness.kill()
            harness.wait(5.0)
        if child_pid is not None:  # the frame client child (its own session) ends at the EOF; make sure
            try:
                os.kill(child_pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        stderr.close()
