"""A navigator in another process or on another host, fed over the frame transport.

``NetworkHost`` is the harness side of nav_under_test/transport/ (docs/frame_transport.md):
it listens on TCP, hands the frame client the calibration and the run's navigator and bridge
configuration, sends FRAMEs and reads RESULTs. The navigator's MAVLink goes from the client's
bridge straight to the sink over UDP, as it would from a companion computer.

- Local (``navigator.listen`` unset): the host listens on 127.0.0.1 (ephemeral port) and starts
  ``python -m nav_under_test.transport.client --connect 127.0.0.1:PORT`` as a child process, its output
  in navigator.log; the child builds the navigator the scenario names. This is how real-time mode
  runs a navigator in its own process.
- Remote (``navigator.listen: "HOST:PORT"``, or ``harness run --listen``): the host waits for an
  external frame client (a Jetson) to connect. Only an address given explicitly is listened on.

Frame path (``frame_path``): "shm" when the client offers shared memory (CAP_SHM), asks for raw
frames and connects from loopback (the local child, a client_command, a client started by hand on
this machine): the host creates a ring of frame slots in /dev/shm (nav_under_test/transport/shm.py),
copies each frame's pixels into a slot the client has answered, and the FRAME carries only the
slot and a sequence number. Otherwise "tcp" (raw pixels in the FRAME) or "tcp+jpeg". When shared
memory cannot be had (no /dev/shm, too little room) or the client cannot map it, the run goes on
over TCP, the reason in navigator.log and ``frame_path_note``. The ring is unlinked when the host
closes or fails (a client's crash included); if the harness itself dies, Python's resource tracker
unlinks it.

Lockstep: ``step(frame, sensors) -> StepResult`` sends a frame and waits up to
``navigator.timeout_s`` for its RESULT, like the other hosts. Real time (harness/hosting/realtime.py):
``prepare(frame, sensors)`` encodes a frame ahead of time (on the shm path it only wraps it: the
pixels are copied into a slot at the send), ``submit(index, data)`` sends it without waiting, ``poll(timeout_s) -> [Reply]`` returns the RESULTs received so far.

Whatever the remote side does becomes a NavigatorFailure, never a traceback: a connection closed or
reset mid-run ("exit", or "crash" with a local child killed by a signal), an ERROR from the client
("crash"), bad bytes ("crash": the stream cannot be trusted), no RESULT for a frame within
``timeout_s`` or no client / READY within the start timeouts ("hang"). A local child is then killed.
"""

from __future__ import annotations

import ipaddress
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

from harness.hosting.base import NavigatorFailure, StepResult, _log_tail
from harness.hosting.section import NavigatorSection
from nav_under_test import registry
from nav_under_test import transport as ft
from nav_under_test.contract.bridge_config import BridgeConfig, parse_udp_endpoint
from nav_under_test.contract.navigator import CameraCalibration, Frame, Sensors
from nav_under_test.transport.shm import DEFAULT_SLOTS, FrameRing

#: where a local frame client is listened for
LOCAL_LISTEN = "127.0.0.1:0"


class Reply(NamedTuple):
    """One RESULT and the wall time from sending its frame to receiving it, ms."""

    result: ft.Result
    round_trip_ms: float


class _ShmFrame:
    """A frame prepared for the shared-memory path: its pixels are copied into a slot when sent.
    ``len()`` is the bytes it holds beyond the frame's own image (none)."""

    __slots__ = ("frame", "sensors")

    def __init__(self, frame: Frame, sensors: Sensors) -> None:
        self.frame, self.sensors = frame, sensors

    def __len__(self) -> int:
        return 0


class NetworkHost:
    """See the module docstring. Constructed like the other hosts (HOSTS in navigator_host.py)."""

    #: seconds a local child may take to start Python, import and connect
    LOCAL_CONNECT_TIMEOUT_S = 120.0
    #: seconds the harness waits for a remote client to connect (someone starts it on the Jetson)
    REMOTE_CONNECT_TIMEOUT_S = 600.0
    #: seconds from connection to HELLO
    HELLO_TIMEOUT_S = 10.0
    #: seconds from SESSION to READY (the client builds and resets its navigator)
    START_TIMEOUT_S = 120.0
    #: seconds close() waits for the client's BYE and a local child's exit
    CLOSE_TIMEOUT_S = 5.0
    _READ_SLICE_S = 0.2
    #: slots in the shared-memory ring
    SHM_SLOTS = DEFAULT_SLOTS

    def __init__(self, section: NavigatorSection, bridge_config: BridgeConfig, target: str, log_path: Path):
        self.section = section
        self.bridge_config = bridge_config
        self.target = target
        self.log_path = Path(log_path)
        listen = getattr(section, "listen", None)
        self.local = listen is None
        self.listen_address = LOCAL_LISTEN if self.local else listen
        self.client_command = getattr(section, "client_command", None)  # a user's frame client, or None
        self.image_encoding = ft.ImageEncoding.RAW
        self.jpeg_quality = ft.DEFAULT_JPEG_QUALITY
        self.peer: str | None = None
        self.client_name: str | None = None
        self.mavlink_target: str | None = None
        self.calibration: CameraCalibration | None = None
        self._server = None
        self._conn = None
        self._proc: subprocess.Popen | None = None
        self._log_file = None
        self._reader_thread: threading.Thread | None = None
        self._stopping = threading.Event()
        self._events: queue.Queue = queue.Queue()
        self._lock = threading.Lock()
        self._fail_lock = threading.RLock()
        self._outstanding: dict[int, float] = {}  # frame index -> monotonic s when sent
        self._messages_sent = 0
        self._failure: NavigatorFailure | None = None
        self.frames_sent = 0
        self.bytes_sent = 0
        self._ring: FrameRing | None = None
        self._shm_bytes = 0  # of rings already closed
        self.frame_path: str | None = None  # "shm" | "tcp" | "tcp+jpeg", once the handshake is done
        self.frame_path_note: str | None = None  # why not shared memory, when the client offered it

    # ---- log -----------------------------------------------------------------------------------
    def _note(self, text: str) -> None:
        with open(self.log_path, "a") as log:
            log.write(f"[harness] {text}\n")

    @property
    def _who(self) -> str:
        return f"navigator {self.section.kind!r} " + ("(local frame client)" if self.local else
                                                       f"(frame client at {self.peer or self.listen_address})")

    def _fail(self, kind: str, text: str) -> NavigatorFailure:
        """Record, kill a local child, close the connection; the failure to raise (the first one
        recorded, when two threads fail at once)."""
        with self._fail_lock:
            if self._failure is None:
                self._note(f"failure ({kind}): {text}")
                if self.local:
                    text += f". Log tail:\n{_log_tail(self.log_path)}"
                self._failure = NavigatorFailure(kind, f"{self._who} {text}", self.log_path)
                self._shutdown(kill=True)
            return self._failure

    # ---- start ---------------------------------------------------------------------------------
    def bind(self) -> tuple[str, int]:
        """Bind and listen (done by start() when not before); the (host, port) listened on."""
        if self._server is None:
            try:
                self._server = ft.listen(self.listen_address)
            except (OSError, ValueError) as exc:
                raise NavigatorFailure("crash", f"cannot listen for the frame client on {self.listen_address}: {exc}",
                                       self.log_path) from None
        return self._server.getsockname()[:2]

    @property
    def port(self) -> int:
        return self.bind()[1]

    def start(self, calibration: CameraCalibration) -> None:
        self.calibration = calibration
        self.log_path.write_text(f"navigator {self.section.kind!r} behind the frame transport\n")
        host, port = self.bind()
        if self.local:
            self._spawn_local(port)
        else:
            print(f"harness: waiting for a frame client on {host}:{port} "
                  f"(python -m nav_under_test.transport.client --connect HOST:{port})", file=sys.stderr, flush=True)
        self._note(f"listening on {host}:{port}")
        self._accept()
        self._handshake(calibration)
        self._reader_thread = threading.Thread(target=self._read_loop, args=(self._reader,), name="frame-results",
                                               daemon=True)
        self._reader_thread.start()

    def _spawn_local(self, port: int) -> None:
        env = dict(os.environ)
        paths = [p for p in sys.path if p and os.path.isdir(p)]  # what a spawned multiprocessing child gets
        env["PYTHONPATH"] = os.pathsep.join(paths + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
        self._log_file = open(self.log_path, "a", buffering=1)
        if self.client_command:  # the user's own pipeline as the frame client, in a process group of its own
            command = self.client_command.replace("{connect}", f"127.0.0.1:{port}")
            self._log_file.write(f"[harness] starting the client command: {command}\n")
            self._proc = subprocess.Popen(command, shell=True, stdin=subprocess.DEVNULL, stdout=self._log_file,
                                          stderr=subprocess.STDOUT, env=env, start_new_session=True)
            return
        cmd = [sys.executable, "-u", "-m", "nav_under_test.transport.client", "--connect", f"127.0.0.1:{port}",
               "--name", "local frame client", "--connect-timeout", f"{self.LOCAL_CONNECT_TIMEOUT_S:g}"]
        for module in registry.allowed_plugins():  # the kinds this process may build, the child may too
            cmd += ["--plugin", module]
        self._log_file.write(f"[harness] starting {' '.join(cmd)}\n")
        self._proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=self._log_file,
                                      stderr=subprocess.STDOUT, env=env, start_new_session=True)

    def _child_gone(self) -> NavigatorFailure | None:
        """A failure when the local child has exited, else None."""
        if self._proc is None or self._proc.poll() is None:
            return None
        code = self._proc.returncode
        if code < 0:
            return self._fail("crash", f"was killed by signal {-code}")
        return self._fail("exit", f"exited with code {code}")

    def _accept(self) -> None:
        timeout_s = self.LOCAL_CONNECT_TIMEOUT_S if self.local else self.REMOTE_CONNECT_TIMEOUT_S
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                conn, peer = ft.accept(self._server, min(0.2, max(deadline - time.monotonic(), 0.01)))
                break
            except ft.TransportTimeout:
                gone = self._child_gone()
                if gone is not None:
                    raise gone from None
                if time.monotonic() >= deadline:
                    raise self._fail("hang", f"did not connect within {timeout_s:g} s") from None
        self._conn, self.peer = conn, f"{peer[0]}:{peer[1]}"
        self._server.close()  # one client per run
        self._server = None
        self._reader = ft.MessageReader(conn)
        self._note(f"frame client connected from {self.peer}")

    def _read(self, timeout_s: float, doing: str):
        """The next message during the handshake; failures for a timeout, a disconnect or bad bytes."""
        try:
            return self._reader.read(timeout_s)
        except ft.TransportTimeout:
            raise self._fail("hang", f"sent nothing within {timeout_s:g} s while {doing}") from None
        except ft.TransportError as exc:
            raise self._transport_failure(exc, doing) from None

    def _handshake(self, calibration: CameraCalibration) -> None:
        hello = self._read(self.HELLO_TIMEOUT_S, "expected to say HELLO")
        if not isinstance(hello, ft.Hello):
            raise self._protocol_failure(f"sent {type(hello).__name__} instead of HELLO")
        self.client_name = hello.client_name
        if not hello.min_version <= ft.PROTOCOL_VERSION <= hello.max_version:
            self._try_send(ft.ErrorMessage(ft.ErrorCode.VERSION, f"the harness speaks frame transport version "
                                                                 f"{ft.PROTOCOL_VERSION} only"))
            raise self._fail("crash", f"speaks frame transport versions {hello.min_version}..{hello.max_version}; "
                                      f"the harness speaks {ft.PROTOCOL_VERSION}")
        self.image_encoding, self.jpeg_quality = hello.image_encoding, hello.jpeg_quality
        self.mavlink_target = self._target_for_peer()
        config = {"navigator": {"kind": self.section.kind, "params": self.section.model_dump(mode="json")["params"]},
                  "bridge": self.bridge_config.model_dump(mode="json"),
                  "run": {"timeout_s": self.section.timeout_s, "harness": "vo-harness"}}
        session_encoding = self.image_encoding
        if self._offer_shm(hello, calibration):
            config["shm"] = self._ring.describe()
            session_encoding = ft.ImageEncoding.SHM
        self._send(ft.Session(calibration, self.mavlink_target, config, ft.PROTOCOL_VERSION, session_encoding),
                   "sending SESSION")
        ready = self._read(self.START_TIMEOUT_S, "building its navigator (SESSION sent, READY expected)")
        if isinstance(ready, ft.ErrorMessage):
            raise self._fail("crash", f"failed to start: {ready.text}")
        if not isinstance(ready, ft.Ready):
            raise self._protocol_failure(f"sent {type(ready).__name__} instead of READY")
        if self._ring is not None and not ready.capabilities & ft.CAP_SHM:
            self._close_ring()
            self.frame_path_note = "the client could not map the shared memory (see its log)"
            self._note(f"{self.frame_path_note}: frames over TCP")
        self.frame_path = ("shm" if self._ring is not None else
                           "tcp+jpeg" if self.image_encoding == ft.ImageEncoding.JPEG else "tcp")
        how = (f"frames through shared memory {self._ring.name} ({self._ring.slots} slots of "
               f"{self._ring.capacity} bytes)" if self._ring is not None else f"{self.image_encoding.name} frames over TCP")
        self._note(f"client {hello.client_name!r} ready with navigator {ready.navigator_name!r}; "
                   f"{how} (frame path {self.frame_path}); MAVLink -> {self.mavlink_target}")

    def _offer_shm(self, hello: ft.Hello, calibration: CameraCalibration) -> bool:
        """Create the shared-memory ring when the client offers it, wants raw frames and is on this
        machine; False (the reason in the log and ``frame_path_note``) when it is not to be had."""
        if not hello.capabilities & ft.CAP_SHM or hello.image_encoding != ft.ImageEncoding.RAW:
            return False
        if not _is_loopback(self._conn.getpeername()[0]):
            self.frame_path_note = "the client is on another machine"
            return False
        frame_bytes = int(calibration.width_px) * int(calibration.height_px) * 3
        try:
            self._ring = FrameRing.create(frame_bytes, self.SHM_SLOTS)
        except (OSError, ValueError) as exc:
            self.frame_path_note = f"shared memory unavailable: {exc}"
            self._note(f"{self.frame_path_note}; frames over TCP")
            print(f"harness: {self.frame_path_note}; frames go to the navigator over TCP", file=sys.stderr, flush=True)
            return False
        self._note(f"created shared memory {self._ring.name}: {self._ring.slots} slots of {frame_bytes} bytes")
        return True

    def _close_ring(self) -> None:
        ring, self._ring = self._ring, None
        if ring is not None:
            self._shm_bytes += ring.bytes_written
            ring.close()
            self._note(f"unlinked shared memory {ring.name}")

    def _target_for_peer(self) -> str:
        """The MAVLink target to tell the client: ours, with 127.0.0.1 replaced by this host's address on
        the connection when the client is on another machine (the sink must then listen there too)."""
        host, port = parse_udp_endpoint(self.target, "udpout")
        if not _is_loopback(self._conn.getpeername()[0]) and host in ("127.0.0.1", "localhost"):
            host = self._conn.getsockname()[0]
            self._note(f"the client is remote: MAVLink target {host}:{port} (mavlink.sink.listen must bind that "
                       "address, e.g. udpin:0.0.0.0:14550)")
        return f"udpout:{host}:{port}"

    # ---- failures ------------------------------------------------------------------------------
    def _protocol_failure(self, text: str) -> NavigatorFailure:
        self._try_send(ft.ErrorMessage(ft.ErrorCode.PROTOCOL, text))
        return self._fail("crash", f"broke the frame transport protocol: {text}")

    def _transport_failure(self, exc: Exception, doing: str) -> NavigatorFailure:
        if isinstance(exc, ft.ProtocolError):
            self._try_send(ft.ErrorMessage(ft.ErrorCode.PROTOCOL, str(exc)))
            return self._fail("crash", f"sent bad data while {doing}: {exc}")
        said = self._error_said()
        if said is not None:  # it told us why before it went (a send can fail before its ERROR is read)
            return self._event_failure(said, doing)
        if self._proc is not None:  # a local child: its exit status says what happened
            try:
                self._proc.wait(3.0)
            except subprocess.TimeoutExpired:
                pass
            gone = self._child_gone()
            if gone is not None:
                return gone
        if isinstance(exc, ft.ConnectionClosed) and exc.reset:
            return self._fail("crash", f"reset the connection while {doing}: {exc}")
        return self._fail("exit", f"closed the connection without BYE while {doing}: {exc}")

    def _error_said(self) -> ft.ErrorMessage | None:
        """An ERROR the client sent before the connection went, once the reader thread has read all."""
        reader = self._reader_thread
        if reader is not None and reader is not threading.current_thread():
            reader.join(1.0)
        while True:
            try:
                event, _ = self._events.get_nowait()
            except queue.Empty:
                return None
            if isinstance(event, ft.ErrorMessage):
                return event

    def _event_failure(self, event, doing: str) -> NavigatorFailure:
        if isinstance(event, ft.ErrorMessage):
            if event.code == ft.ErrorCode.NAVIGATOR:
                return self._fail("crash", f"failed while {doing}: {event.text}")
            return self._fail("crash", f"ended the session with ERROR {event.code.name} while {doing}: {event.text}")
        if isinstance(event, ft.Bye):
            return self._fail("exit", f"ended the session (BYE {event.reason!r}) while {doing}")
        if isinstance(event, _Unexpected):
            return self._protocol_failure(f"sent {event.name} while {doing}")
        return self._transport_failure(event, doing)

    # ---- sending and receiving -----------------------------------------------------------------
    def _send(self, msg, doing: str) -> None:
        try:
            n = ft.send_message(self._conn, msg, timeout_s=self.section.timeout_s)
        except ft.TransportTimeout:
            raise self._fail("hang", f"did not read {doing} within {self.section.timeout_s:g} s") from None
        except ft.TransportError as exc:
            raise self._transport_failure(exc, doing) from None
        except OSError as exc:
            raise self._transport_failure(ft.ConnectionClosed(str(exc)), doing) from None
        self.bytes_sent += n

    def _try_send(self, msg) -> None:
        if self._conn is None:
            return
        try:
            ft.send_message(self._conn, msg, timeout_s=1.0)
        except (ft.TransportError, OSError):
            pass

    def _read_loop(self, reader: ft.MessageReader) -> None:
        """Reader thread: every message from the client into the event queue, with its arrival time."""
        while not self._stopping.is_set():
            try:
                msg = reader.read(self._READ_SLICE_S)
            except ft.TransportTimeout:
                continue
            except (ft.TransportError, OSError) as exc:
                if not self._stopping.is_set():
                    self._events.put((exc, time.monotonic()))
                return
            if isinstance(msg, ft.Result):
                ring = self._ring
                if ring is not None:  # answered: its slot may be written again
                    ring.release(msg.frame_index)
                self._events.put((msg, time.monotonic()))
                continue
            if not isinstance(msg, (ft.ErrorMessage, ft.Bye)):
                msg = _Unexpected(type(msg).__name__)
            self._events.put((msg, time.monotonic()))
            return

    def _take(self, timeout_s: float, doing: str) -> list[Reply]:
        """Replies received within ``timeout_s`` (at least one unless it passes); raises failures."""
        if self._failure is not None:
            raise self._failure
        out: list[Reply] = []
        block = True
        while True:
            try:
                event, arrival = self._events.get(block, max(timeout_s, 0.0) if block else None)
            except queue.Empty:
                return out
            block = False
            if not isinstance(event, ft.Result):
                raise self._event_failure(event, doing)
            with self._lock:
                sent_at = self._outstanding.pop(event.frame_index, None)
            self._messages_sent = max(self._messages_sent, event.messages_sent)
            out.append(Reply(event, (arrival - sent_at) * 1e3 if sent_at is not None else float("nan")))

    def prepare(self, frame: Frame, sensors: Sensors):
        """The encoded FRAME message (raw or JPEG, as the client asked); on the shared-memory path the
        frame itself, its pixels copied into a slot when it is sent."""
        ring = self._ring
        if ring is not None and ring.fits(np.asarray(frame.image)):
            return _ShmFrame(frame, sensors)
        return ft.encode(ft.FrameMessage(frame, sensors, self.image_encoding, self.jpeg_quality))

    def submit(self, index: int, data) -> None:
        """Send a prepared frame now without waiting for its result (thread-safe against poll()). On
        the shared-memory path this first waits for a free slot (one the client has answered), at
        most ``navigator.timeout_s``."""
        if self._failure is not None:
            raise self._failure
        if isinstance(data, _ShmFrame):
            data = self._into_ring(int(index), data)
        with self._lock:
            self._outstanding[int(index)] = time.monotonic()
        self._send(data, f"receiving frame {index}")
        self.frames_sent += 1

    def _into_ring(self, index: int, prepared: _ShmFrame) -> bytes:
        """Copy the frame's pixels into a free slot of the ring; the FRAME message naming it."""
        ring = self._ring
        if ring is None:  # the host failed and closed its ring
            raise self._closed_failure()
        deadline = time.monotonic() + self.section.timeout_s
        while (slot := ring.acquire(index, 0.05)) is None:
            if self._failure is not None:
                raise self._failure
            if time.monotonic() >= deadline:
                raise self._fail("hang", f"did not answer frames {ring.held()} within {self.section.timeout_s:g} s: "
                                         "no shared-memory slot came free")
        try:
            seq = ring.write(slot, prepared.frame.image)
        except ValueError:  # closed by a failure on another thread meanwhile
            raise self._closed_failure() from None
        return ft.encode(ft.FrameMessage(prepared.frame, prepared.sensors, ft.ImageEncoding.SHM,
                                         shm=ft.ShmRef(slot, seq)))

    def _closed_failure(self) -> NavigatorFailure:
        """The failure that closed the ring, or one saying it is closed."""
        return self._failure or NavigatorFailure("crash", f"{self._who}: the frame transport is closed", self.log_path)

    @property
    def shm_bytes(self) -> int:
        """Pixel bytes delivered through shared memory so far (0 on the TCP path; kept after close)."""
        return self._shm_bytes + (self._ring.bytes_written if self._ring is not None else 0)

    def poll(self, timeout_s: float = 0.0) -> list[Reply]:
        """RESULTs received so far (waiting up to ``timeout_s`` for the first). NavigatorFailure on a
        disconnect, an ERROR, bad data, or a frame unanswered for longer than ``navigator.timeout_s``."""
        replies = self._take(timeout_s, "processing frames")
        with self._lock:
            oldest = min(self._outstanding.items(), key=lambda kv: kv[1], default=None)
        if oldest is not None and time.monotonic() - oldest[1] > self.section.timeout_s:
            raise self._fail("hang", f"did not answer frame {oldest[0]} within {self.section.timeout_s:g} s")
        return replies

    def step(self, frame: Frame, sensors: Sensors) -> StepResult:
        """Lockstep: send the frame, wait for its RESULT (at most ``navigator.timeout_s``)."""
        self.submit(frame.index, self.prepare(frame, sensors))
        deadline = time.monotonic() + self.section.timeout_s
        doing = f"processing frame {frame.index}"
        while True:
            for reply in self._take(deadline - time.monotonic(), doing):
                if reply.result.frame_index == frame.index:
                    r = reply.result
                    return StepResult(r.estimate(), r.sent, r.messages_sent, r.navigator_ms)
            if time.monotonic() >= deadline:
                raise self._fail("hang", f"did not answer frame {frame.index} within {self.section.timeout_s:g} s")

    @property
    def messages_sent(self) -> int:
        """The client bridge's count of MAVLink messages sent, as of the last RESULT (kept after close)."""
        return self._messages_sent

    # ---- close ---------------------------------------------------------------------------------
    def close(self) -> None:
        """BYE, wait for the client's BYE (late RESULTs still update messages_sent), stop a local child."""
        if self._conn is not None and self._failure is None:
            self._try_send(ft.Bye("run over"))
            deadline = time.monotonic() + self.CLOSE_TIMEOUT_S
            while time.monotonic() < deadline:
                try:
                    event, _ = self._events.get(True, max(deadline - time.monotonic(), 0.0))
                except queue.Empty:
                    break
                if isinstance(event, ft.Result):
                    self._messages_sent = max(self._messages_sent, event.messages_sent)
                    continue
                break  # BYE, EOF or anything else: the session is over
        self._shutdown(kill=False)

    def _shutdown(self, kill: bool) -> None:
        self._stopping.set()
        conn, self._conn = self._conn, None
        if conn is not None:
            try:
                conn.close()
            except OSError:
                pass
        if self._reader_thread is not None and self._reader_thread is not threading.current_thread():
            self._reader_thread.join(2.0)
        if self._server is not None:
            self._server.close()
            self._server = None
        proc = self._proc
        if proc is not None:
            if not kill:
                try:
                    proc.wait(self.CLOSE_TIMEOUT_S)
                except subprocess.TimeoutExpired:
                    pass
            if proc.poll() is None:
                if self.client_command:
                    try:  # the shell and everything the user's command started
                        os.killpg(proc.pid, signal.SIGKILL)
                    except ProcessLookupError:
                        pass
                else:
                    proc.kill()
                proc.wait(5.0)
        if self._ring is not None:  # after the child: it no longer reads it (unlinked even if it still did)
            self._close_ring()
        if self._log_file is not None:
            self._log_file.close()
            self._log_file = None


def _is_loopback(host: str) -> bool:
    """Whether a peer's address (getpeername's numeric IPv4 / IPv6) is this machine's loopback."""
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class _Unexpected(NamedTuple):
    """A message the client must not send during frames (HELLO, READY, SESSION, FRAME)."""

    name: str
