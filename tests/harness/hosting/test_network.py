"""NetworkHost: a navigator behind the frame transport, over real loopback TCP, its MAVLink arriving
at a real sink over UDP. A client that exits, is killed, hangs, raises, speaks another version or
sends garbage becomes a NavigatorFailure of the right kind, quickly; a full small run goes through a
frame client in a child process and still writes its report when the client fails."""

from __future__ import annotations

import json
import socket
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from harness.hosting import hosts
from harness.hosting.base import NavigatorFailure
from harness.hosting.network import NetworkHost
from harness.hosting.section import NavigatorSection
from harness.run.runner import lockstep_steps
from nav_under_test import transport as ft
from nav_under_test.contract.bridge_config import BridgeConfig
from nav_under_test.contract.navigator import TrackingState
from nav_under_test.transport.client import FrameClient

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:  # network_navigators, importable here and (via NetworkHost) in the child
    sys.path.insert(0, str(HERE))

from network_navigators import CAL, SCRIPTED, ScriptedNavigator, sim_frames  # noqa: E402


@pytest.fixture(autouse=True)
def _scripted_navigator_allowed(allow_plugin):
    """network_navigators:ScriptedNavigator is a plug-in, allowed as --plugin network_navigators would."""
    allow_plugin("network_navigators")


def section(**params) -> NavigatorSection:
    timeout_s = params.pop("timeout_s", 10.0)
    listen = params.pop("listen", None)
    return NavigatorSection(kind=SCRIPTED, params=params, isolation="network", timeout_s=timeout_s, listen=listen)


def make_host(sink, tmp_path, **params) -> NetworkHost:
    return hosts.make_host(section(**params), BridgeConfig(), f"udpout:127.0.0.1:{sink.port}",
                           tmp_path / "navigator.log")


def test_local_client_in_lockstep_like_the_other_hosts(sink, tmp_path):
    host = make_host(sink, tmp_path)
    assert isinstance(host, NetworkHost) and host.local and host.listen_address == "127.0.0.1:0"
    host.start(CAL)
    try:
        steps = list(lockstep_steps((s for s in sim_frames(8)), host, sink, sink.test_clock))
    finally:
        host.close()
    assert [sim.frame.index for sim, _ in steps] == list(range(8))
    for sim, step in steps:
        assert step.estimate.state == TrackingState.OK and step.sent
        assert step.estimate.t_s == sim.frame.t_s and step.estimate.num_tracked == 3
        np.testing.assert_allclose(step.estimate.keypoints_px, [[1, 2], [3, 4], [5.5, 6.5]])
    assert host.messages_sent == steps[-1][1].messages_sent >= 8  # kept after close
    assert sink.wait_for(host.messages_sent, 5.0)
    assert len(sink.received_poses()) == 8
    assert host._proc.returncode == 0
    log = (tmp_path / "navigator.log").read_text()
    assert "frames received 8, processed 8, dropped 0" in log and "ready with navigator" in log


def test_remote_client_connects_to_an_explicit_address(sink, tmp_path):
    host = make_host(sink, tmp_path, listen="127.0.0.1:0")
    assert not host.local
    _, port = host.bind()
    nav = ScriptedNavigator(ScriptedNavigator.Params())
    client = FrameClient(f"127.0.0.1:{port}", nav, name="remote test client", image_encoding=ft.ImageEncoding.JPEG)
    thread = threading.Thread(target=client.run, daemon=True)
    thread.start()
    host.start(CAL)
    try:
        assert host.client_name == "remote test client" and host.image_encoding == ft.ImageEncoding.JPEG
        for sim in sim_frames(3):
            step = host.step(sim.frame, sim.sensors)
            assert step.estimate is not None and step.sent
    finally:
        host.close()
    thread.join(10.0)
    assert nav.frames == [0, 1, 2] and nav.calibration.width_px == 32
    assert sink.wait_for(host.messages_sent, 5.0)


def _run_until_failure(host, n: int = 20) -> NavigatorFailure:
    try:
        with pytest.raises(NavigatorFailure) as info:
            host.start(CAL)
            for sim in sim_frames(n):
                host.step(sim.frame, sim.sensors)
    finally:
        host.close()
    return info.value


@pytest.mark.parametrize("params, kind, words", [
    ({"exit_at": 3, "exit_code": 7}, "exit", "exited with code 7"),
    ({"kill_at": 2}, "crash", "killed by signal 9"),
    ({"raise_at": 4}, "crash", "scripted failure at frame 4"),
])
def test_client_that_disconnects_mid_run_is_a_recorded_failure(sink, tmp_path, params, kind, words):
    t0 = time.monotonic()
    failure = _run_until_failure(make_host(sink, tmp_path, **params))
    assert failure.kind == kind and words in str(failure), str(failure)
    assert "Log tail" in str(failure) and failure.log_path == tmp_path / "navigator.log"
    assert time.monotonic() - t0 < 30.0


def test_client_that_hangs_is_a_hang_after_timeout_s(sink, tmp_path):
    host = make_host(sink, tmp_path, hang_at=2, timeout_s=1.0)
    t0 = time.monotonic()
    failure = _run_until_failure(host)
    assert failure.kind == "hang" and "did not answer frame 2 within 1 s" in str(failure)
    assert host._proc.poll() is not None  # killed
    assert time.monotonic() - t0 < 30.0


class _RawClient(threading.Thread):
    """A hand-written client on a raw socket: HELLO (optionally), READY, then ``script(conn, reader)``."""

    def __init__(self, port: int, script, hello: ft.Hello | None = ft.Hello("raw")):
        super().__init__(daemon=True)
        self.port, self.script, self.hello = port, script, hello
        self.got: list = []

    def run(self):
        conn = ft.connect(("127.0.0.1", self.port), 10.0)
        reader = ft.MessageReader(conn)
        try:
            if self.hello is not None:
                ft.send_message(conn, self.hello)
                self.got.append(reader.read(5.0))
                if isinstance(self.got[-1], ft.Session):
                    ft.send_message(conn, ft.Ready("raw"))
            self.script(conn, reader)
        except ft.TransportError as exc:
            self.got.append(exc)
        finally:
            time.sleep(0.2)
            conn.close()


def _remote_failure(sink, tmp_path, script, hello=ft.Hello("raw"), n: int = 5, **params):
    host = make_host(sink, tmp_path, listen="127.0.0.1:0", **params)
    client = _RawClient(host.bind()[1], script, hello)
    client.start()
    t0 = time.monotonic()
    failure = _run_until_failure(host, n)
    client.join(5.0)
    return failure, client, time.monotonic() - t0


def test_client_that_sends_garbage_is_a_crash_at_once(sink, tmp_path):
    def garbage_instead_of_a_result(conn, reader):
        reader.read(5.0)  # the first FRAME
        conn.sendall(b"\xde\xad\xbe\xef this is not a RESULT")
        reader.read(5.0)  # the harness's ERROR

    failure, client, elapsed = _remote_failure(sink, tmp_path, garbage_instead_of_a_result, timeout_s=20.0)
    assert failure.kind == "crash" and "sent bad data" in str(failure) and "bad magic" in str(failure)
    assert elapsed < 10.0  # not the 20 s timeout


def test_garbage_instead_of_hello_and_a_truncated_result(sink, tmp_path):
    failure, _, elapsed = _remote_failure(sink, tmp_path, lambda conn, reader: conn.sendall(b"HTTP/1.1 200 OK\r\n"),
                                          hello=None)
    assert failure.kind == "crash" and "bad magic" in str(failure) and elapsed < 10.0

    def half_a_result_then_close(conn, reader):
        frame = reader.read(5.0)
        data = ft.encode(ft.Result.dropped(frame.frame.index, frame.frame.t_s, 0))
        conn.sendall(data[:30])
        conn.shutdown(socket.SHUT_WR)

    failure, _, elapsed = _remote_failure(sink, tmp_path, half_a_result_then_close)
    assert failure.kind == "exit" and "in the middle of a message" in str(failure) and elapsed < 10.0


def test_client_speaking_another_version_or_out_of_turn(sink, tmp_path):
    failure, client, _ = _remote_failure(sink, tmp_path, lambda conn, reader: None,
                                         hello=ft.Hello("future", min_version=2, max_version=3))
    assert failure.kind == "crash" and "versions 2..3" in str(failure)
    assert isinstance(client.got[0], ft.ErrorMessage) and client.got[0].code == ft.ErrorCode.VERSION

    def hello_again(conn, reader):
        reader.read(5.0)
        ft.send_message(conn, ft.Hello("again"))

    failure, _, _ = _remote_failure(sink, tmp_path, hello_again)
    assert failure.kind == "crash" and "sent Hello while processing frame 0" in str(failure)


def test_no_client_or_no_ready_is_a_hang(sink, tmp_path, monkeypatch):
    monkeypatch.setattr(NetworkHost, "REMOTE_CONNECT_TIMEOUT_S", 0.5)
    host = make_host(sink, tmp_path, listen="127.0.0.1:0")
    with pytest.raises(NavigatorFailure, match="did not connect within 0.5 s") as info:
        host.start(CAL)
    assert info.value.kind == "hang"
    host.close()

    monkeypatch.setattr(NetworkHost, "START_TIMEOUT_S", 0.5)
    host2 = make_host(sink, tmp_path, listen="127.0.0.1:0")
    port2 = host2.bind()[1]

    def silent():
        conn = ft.connect(("127.0.0.1", port2), 5.0)
        ft.send_message(conn, ft.Hello("silent"))
        time.sleep(2.0)
        conn.close()

    threading.Thread(target=silent, daemon=True).start()
    with pytest.raises(NavigatorFailure, match="READY expected") as info:
        host2.start(CAL)
    assert info.value.kind == "hang"
    host2.close()


def _tiny_scenario(tmp_path, navigator: dict, render_scale: float = 0.1):
    from harness.scenario import load_scenario

    return load_scenario(HERE.parents[2] / "scenarios" / "demo.yaml", {
        "camera": {"render_scale": render_scale}, "navigator": navigator, "recording": {"enabled": False}})


def test_full_small_run_through_a_frame_client_child(tmp_path):
    from harness.run.runner import run_scenario

    n = 32  # at render scale 0.2 the reference VO initialises at about frame 24
    scenario = _tiny_scenario(tmp_path, {"kind": "reference_vo", "isolation": "network"}, render_scale=0.2)
    result = run_scenario(scenario, tmp_path / "run", max_frames=n, progress=False)
    report = json.loads((tmp_path / "run" / "report.json").read_text())
    run = report["run"]
    assert run["frames_run"] == n and run["navigator_failure"] is None and run["realtime"] is None
    assert sum(run["states"].values()) == n and "DROPPED" not in run["states"]
    assert run["navigator_ms"]["n"] == n
    ok = run["states"].get("OK", 0)
    by_type = report["sink"]["link"]["by_type"]
    assert ok > 0 and by_type["VISION_POSITION_ESTIMATE"] == ok
    assert run["messages_sent"] == ok + by_type.get("SET_GPS_GLOBAL_ORIGIN", 0)  # the demo sends an origin
    assert len((tmp_path / "run" / "est.tum").read_text().splitlines()) == ok + 1  # + the header
    assert result.out_dir == tmp_path / "run"
    log = (tmp_path / "run" / "navigator.log").read_text()
    assert "navigator reference_vo" in log and f"processed {n}, dropped 0" in log


def test_failed_client_still_writes_the_report(tmp_path):
    from harness.run.runner import run_scenario

    # exits on the last frame: the frame source has nothing left to render when the run stops
    scenario = _tiny_scenario(tmp_path, {"kind": SCRIPTED, "isolation": "network", "params": {"exit_at": 5}})
    result = run_scenario(scenario, tmp_path / "run", max_frames=6, progress=False)
    assert result.exit_code == 1
    report = json.loads((tmp_path / "run" / "report.json").read_text())
    failure = report["run"]["navigator_failure"]
    assert failure["kind"] == "exit" and "exited with code 3" in failure["message"]
    assert report["run"]["frames_run"] == 5
    assert report["sink"]["link"]["messages"] >= 5
    for name in ("report.md", "junit.xml", "sink_report.json", "mavlink.tlog", "gt.tum", "est.tum"):
        assert (tmp_path / "run" / name).exists(), name


def test_a_client_command_runs_the_users_pipeline_as_the_frame_client(tmp_path):
    """navigator.client_command: the harness starts the user's own program (here the Python client
    under another name, as a C++ pipeline would be started) and it speaks the frame transport."""
    from harness.run.runner import run_scenario

    n = 32
    command = f"{sys.executable} -u -m nav_under_test.transport.client --connect {{connect}} --name user-pipeline"
    scenario = _tiny_scenario(tmp_path, {"kind": "reference_vo", "isolation": "network", "client_command": command},
                              render_scale=0.2)
    run_scenario(scenario, tmp_path / "run", max_frames=n, progress=False)
    report = json.loads((tmp_path / "run" / "report.json").read_text())
    assert report["run"]["frames_run"] == n and report["run"]["navigator_failure"] is None
    ok = report["run"]["states"].get("OK", 0)
    assert ok > 0 and report["sink"]["link"]["by_type"]["VISION_POSITION_ESTIMATE"] == ok
    log = (tmp_path / "run" / "navigator.log").read_text()
    assert "starting the client command" in log and "user-pipeline" in log


def test_a_client_command_that_fails_is_a_recorded_failure(tmp_path):
    from harness.run.runner import run_scenario

    scenario = _tiny_scenario(tmp_path, {"kind": "reference_vo", "isolation": "network",
                                         "client_command": "echo no such pipeline {connect}; exit 3"})
    result = run_scenario(scenario, tmp_path / "run", max_frames=8, progress=False)
    failure = json.loads((tmp_path / "run" / "report.json").read_text())["run"]["navigator_failure"]
    assert result.exit_code == 1 and failure["kind"] == "exit" and "code 3" in failure["message"], failure
    assert "no such pipeline 127.0.0.1:" in (tmp_path / "run" / "navigator.log").read_text()


def test_client_command_needs_network_isolation_and_the_connect_placeholder(tmp_path):
    from harness.core.errors import HarnessError

    with pytest.raises(HarnessError, match="navigator: client_command needs isolation: network"):
        _tiny_scenario(tmp_path, {"kind": "reference_vo", "client_command": "x {connect}"})
    with pytest.raises(HarnessError, match="client_command must contain"):
        _tiny_scenario(tmp_path, {"kind": "reference_vo", "isolation": "network", "client_command": "x"})
