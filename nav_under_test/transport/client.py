"""The navigator side of the frame transport, for a Python pipeline (and the model a C++ one follows).

    python -m nav_under_test.transport.client --connect HOST:PORT [--navigator KIND] [--params JSON]
        [--mavlink udpout:HOST:PORT | none] [--jpeg [--jpeg-quality Q]] [--connect-timeout S] [--plugin MODULE]

One session (docs/frame_transport.md): connect to the harness (retrying while it is not listening
yet), send HELLO, receive SESSION (calibration, MAVLink target, the run's navigator and bridge
configuration), build the navigator (``--navigator`` or the one the harness names: a registered kind,
an entry point, or a "module:Class" of the project or of a ``--plugin`` module, nothing else; see
nav_under_test/registry.py) and reset it with
the calibration, make the MAVLink bridge (nav_under_test.mavlink.bridge.make_bridge) towards
``--mavlink`` or the harness's target, send READY. Then:

- a receiver thread reads FRAMEs and keeps only the newest one the navigator has not taken yet; a
  frame replaced before the navigator took it is answered at once with a DROPPED RESULT;
- on the harness's machine (the harness's own child, a client_command) the pixels come through the
  harness's shared-memory ring when it grants what HELLO offers (CAP_SHM, nav_under_test/transport/
  shm.py): the FRAME names a slot, and the navigator gets a private copy of it, so the slot is free
  again once the frame is answered (``--no-shm`` offers nothing: pixels over TCP);
- the main thread hands the newest frame to ``Navigator.process``, sends the estimate through the
  bridge (MAVLink over UDP, never over this connection) and answers with a PROCESSED RESULT (tracking
  state, pose, tracked keypoints, whether MAVLink went out).

In lockstep the harness waits for each RESULT, so nothing is dropped; in real time the navigator
always works on the newest frame. BYE from the harness ends the session (answered with BYE).

Exit codes: 0 the harness ended the session; 1 the navigator failed (ERROR NAVIGATOR sent);
2 bad arguments; 3 the connection failed or the harness sent bad data.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import socket
import sys
import threading
import time

from nav_under_test import transport as ft
from nav_under_test.contract.navigator import Navigator
from nav_under_test.transport.shm import RingReader, client_can_attach

EXIT_OK, EXIT_NAVIGATOR, EXIT_USAGE, EXIT_CONNECTION = 0, 1, 2, 3


class FrameClient:
    """One session with the harness at ``address`` ("HOST:PORT"); see the module docstring.

    navigator: a Navigator instance to use, or None to build ``navigator_kind`` with ``params`` (or,
    when that is None too, the navigator the harness's SESSION names). mavlink_target:
    "udpout:HOST:PORT" overriding the harness's target, "" for no MAVLink at all, None for the
    harness's. image_encoding / jpeg_quality: what HELLO asks for. shared_memory: offer CAP_SHM (only
    with RAW frames, where /dev/shm exists; the harness grants it to a client on its machine);
    ``frame_path`` is then "shm" once granted and mapped, else "tcp". ``run()`` returns an exit code;
    ``frames_received``, ``frames_processed``, ``frames_dropped`` count the session's frames.
    """

    def __init__(self, address: str, navigator: Navigator | None = None, *, navigator_kind: str | None = None,
                 params: dict | None = None, mavlink_target: str | None = None, name: str = "python frame client",
                 image_encoding: ft.ImageEncoding = ft.ImageEncoding.RAW, jpeg_quality: int = ft.DEFAULT_JPEG_QUALITY,
                 connect_timeout_s: float = 30.0, session_timeout_s: float = 60.0, log=None,
                 shared_memory: bool = True) -> None:
        self.address = address
        self._navigator = navigator
        self._navigator_kind = navigator_kind
        self._params = params
        self._mavlink_target = mavlink_target
        encoding = ft.ImageEncoding(image_encoding)
        offer = ft.CAP_SHM if shared_memory and encoding == ft.ImageEncoding.RAW and client_can_attach() else 0
        self._hello = ft.Hello(name, image_encoding=encoding, jpeg_quality=int(jpeg_quality), capabilities=offer)
        self._ring: RingReader | None = None
        self.frame_path = "tcp+jpeg" if encoding == ft.ImageEncoding.JPEG else "tcp"
        self._connect_timeout_s = connect_timeout_s
        self._session_timeout_s = session_timeout_s
        self._log_file = sys.stderr if log is None else log
        self._sock: socket.socket | None = None
        self._bridge = None
        self._send_lock = threading.Lock()
        self._cond = threading.Condition()
        self._pending: ft.FrameMessage | None = None
        self._end: tuple[str, str] | None = None  # ("bye" | "error" | "lost", text)
        self.session: ft.Session | None = None
        self.frames_received = 0
        self.frames_processed = 0
        self.frames_dropped = 0

    def _log(self, text: str) -> None:
        print(f"frame client: {text}", file=self._log_file, flush=True)

    def _messages_sent(self) -> int:
        bridge = self._bridge
        return int(bridge.messages_sent) if bridge is not None else 0

    def _send(self, msg) -> None:
        with self._send_lock:
            ft.send_message(self._sock, msg, timeout_s=30.0)

    # ---- session -------------------------------------------------------------------------------
    def run(self) -> int:
        """Connect, handshake, process frames until BYE; the exit code (see the module docstring)."""
        try:
            self._sock = ft.connect(self.address, self._connect_timeout_s)
        except (OSError, ValueError) as exc:
            self._log(str(exc))
            return EXIT_CONNECTION
        navigator = None
        try:
            reader = ft.MessageReader(self._sock)
            self._send(self._hello)
            session = reader.read(self._session_timeout_s)
            if isinstance(session, ft.ErrorMessage):
                self._log(f"the harness refused the session: {session.code.name}: {session.text}")
                return EXIT_CONNECTION
            if not isinstance(session, ft.Session):
                raise ft.ProtocolError(f"expected SESSION after HELLO, got {type(session).__name__}")
            self.session = session
            try:
                navigator, name = self._build_navigator(session)
                navigator.reset(session.calibration)
                self._bridge = self._build_bridge(session)
            except Exception as exc:  # noqa: BLE001 - told to the harness, which records it
                self._log(f"navigator failed to start: {type(exc).__name__}: {exc}")
                self._send(ft.ErrorMessage(ft.ErrorCode.NAVIGATOR, f"navigator failed to start: "
                                                                    f"{type(exc).__name__}: {exc}"))
                return EXIT_NAVIGATOR
            cal = session.calibration
            taken = self._map_ring(session)
            self._log(f"session v{session.version} with {self.address}: {cal.width_px}x{cal.height_px} at "
                      f"{cal.fps:g} fps, {session.image_encoding.name} frames ({self.frame_path}), navigator "
                      f"{name}, MAVLink -> {self._target(session) or 'none'}")
            self._send(ft.Ready(name, taken))
            receiver = threading.Thread(target=self._receive, args=(reader,), name="frame-receiver", daemon=True)
            receiver.start()
            return self._loop(navigator)
        except ft.TransportError as exc:
            self._log(f"connection failed: {type(exc).__name__}: {exc}")
            if isinstance(exc, ft.ProtocolError):
                self._try_send(ft.ErrorMessage(ft.ErrorCode.PROTOCOL, str(exc)))
            return EXIT_CONNECTION
        finally:
            self._log(f"frames received {self.frames_received}, processed {self.frames_processed}, "
                      f"dropped {self.frames_dropped}")
            for part in (navigator, self._bridge, self._ring):
                if part is not None:
                    try:
                        part.close()
                    except Exception:  # noqa: BLE001 - closing must not hide the exit code
                        pass
            self._close_socket()

    def _map_ring(self, session: ft.Session) -> int:
        """Map the harness's shared-memory ring when SESSION grants it; the capabilities READY takes up
        (0: frames come over TCP). A ring that cannot be mapped (another /dev/shm: a container) is not
        an error: the harness then sends the pixels over TCP."""
        if session.image_encoding != ft.ImageEncoding.SHM:
            return 0
        if not self._hello.capabilities & ft.CAP_SHM:
            raise ft.ProtocolError("SESSION grants SHM frames, which this client did not offer")
        try:
            self._ring = RingReader(session.config.get("shm") or {})
        except OSError as exc:
            self._log(f"cannot map the harness's shared memory ({exc}); frames over TCP")
            return 0
        self.frame_path = "shm"
        return ft.CAP_SHM

    def _target(self, session: ft.Session) -> str:
        return session.mavlink_target if self._mavlink_target is None else self._mavlink_target

    def _build_navigator(self, session: ft.Session):
        if self._navigator is not None:
            return self._navigator, type(self._navigator).__name__
        from nav_under_test.registry import build_navigator

        named = session.config.get("navigator") or {}
        if self._navigator_kind is not None:  # our own navigator: the harness's params are not for it
            kind, params = self._navigator_kind, self._params or {}
        else:
            kind = named.get("kind") or "reference_vo"
            params = self._params if self._params is not None else named.get("params") or {}
        return build_navigator(kind, params), kind

    def _build_bridge(self, session: ft.Session):
        target = self._target(session)
        if not target:
            return None
        from nav_under_test.contract.bridge_config import BridgeConfig
        from nav_under_test.mavlink.bridge import make_bridge

        return make_bridge(BridgeConfig.model_validate(session.config.get("bridge") or {}), session.calibration, target)

    def _try_send(self, msg) -> None:
        try:
            self._send(msg)
        except (ft.TransportError, OSError):
            pass

    def _close_socket(self) -> None:
        sock, self._sock = self._sock, None
        if sock is not None:
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            sock.close()

    # ---- frames --------------------------------------------------------------------------------
    def _receive(self, reader: ft.MessageReader) -> None:
        """Receiver thread: newest frame into the mailbox (DROPPED for the one it replaces)."""
        end = None
        try:
            while end is None:
                msg = reader.read(None)
                if isinstance(msg, ft.FrameMessage):
                    with self._cond:
                        self.frames_received += 1
                        old, self._pending = self._pending, msg
                        self.frames_dropped += old is not None
                        self._cond.notify_all()
                    if old is not None:
                        self._send(ft.Result.dropped(old.frame.index, old.frame.t_s, self._messages_sent()))
                elif isinstance(msg, ft.Bye):
                    end = ("bye", msg.reason)
                elif isinstance(msg, ft.ErrorMessage):
                    end = ("error", f"the harness sent ERROR {msg.code.name}: {msg.text}")
                else:
                    text = f"unexpected {type(msg).__name__} from the harness during frames"
                    self._try_send(ft.ErrorMessage(ft.ErrorCode.PROTOCOL, text))
                    end = ("lost", text)
        except (ft.TransportError, OSError) as exc:
            if isinstance(exc, ft.ProtocolError):
                self._try_send(ft.ErrorMessage(ft.ErrorCode.PROTOCOL, str(exc)))
            end = ("lost", f"{type(exc).__name__}: {exc}")
        with self._cond:
            self._end = end
            self._cond.notify_all()

    def _loop(self, navigator: Navigator) -> int:
        while True:
            with self._cond:
                while self._pending is None and self._end is None:
                    self._cond.wait()
                if self._end is not None:
                    break
                msg, self._pending = self._pending, None
            frame, sensors = msg.frame, msg.sensors
            if msg.image_encoding == ft.ImageEncoding.SHM:
                try:  # a private copy: the slot is the harness's again once this frame is answered
                    if self._ring is None:
                        raise ft.ProtocolError(f"FRAME {frame.index} in shared memory, which READY did not take up")
                    frame = dataclasses.replace(frame, image=self._ring.read(msg.shm.slot, msg.shm.seq,
                                                                              frame.image.shape))
                except ft.ProtocolError as exc:
                    self._log(f"bad frame from the harness: {exc}")
                    self._try_send(ft.ErrorMessage(ft.ErrorCode.PROTOCOL, str(exc)))
                    return EXIT_CONNECTION
            t0 = time.perf_counter()
            try:
                estimate = navigator.process(frame, sensors)
            except Exception as exc:  # noqa: BLE001 - told to the harness, which records it
                text = f"navigator raised on frame {frame.index}: {type(exc).__name__}: {exc}"
                self._log(text)
                self._try_send(ft.ErrorMessage(ft.ErrorCode.NAVIGATOR, text))
                return EXIT_NAVIGATOR
            navigator_ms = (time.perf_counter() - t0) * 1e3
            sent = bool(estimate is not None and self._bridge is not None and self._bridge.send(estimate, sensors))
            self.frames_processed += 1
            try:
                self._send(ft.Result.from_estimate(frame.index, estimate, frame.t_s, sent, self._messages_sent(),
                                                   navigator_ms))
            except (ft.TransportError, OSError) as exc:
                self._log(f"connection lost: {exc}")
                return EXIT_CONNECTION
        how, text = self._end
        if how == "bye":
            self._try_send(ft.Bye("frame client done"))
            return EXIT_OK
        self._log(text)
        return EXIT_CONNECTION


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m nav_under_test.transport.client",
                                description="Run a navigator against a vo-harness over the frame transport "
                                            "(docs/frame_transport.md); MAVLink goes to the sink over UDP.")
    p.add_argument("--connect", required=True, metavar="HOST:PORT", help="the harness's frame transport address")
    p.add_argument("--navigator", metavar="KIND", help="navigator kind or 'module:Class' (default: the harness's)")
    p.add_argument("--params", metavar="JSON", help="navigator params as a JSON object (default: the harness's)")
    p.add_argument("--mavlink", metavar="udpout:HOST:PORT",
                   help="where to send MAVLink (default: the target the harness names; 'none': send nothing)")
    p.add_argument("--jpeg", action="store_true", help="ask for JPEG frames (for links slower than raw frames need)")
    p.add_argument("--jpeg-quality", type=int, default=ft.DEFAULT_JPEG_QUALITY, help="JPEG quality 1..100")
    p.add_argument("--no-shm", action="store_true",
                   help="do not offer shared memory: raw pixels over TCP even on the harness's machine")
    p.add_argument("--connect-timeout", type=float, default=30.0, metavar="S",
                   help="keep retrying the connection this long (s)")
    p.add_argument("--name", default="python frame client", help="client name for the harness's log")
    p.add_argument("--plugin", action="append", default=[], metavar="MODULE",
                   help="allow navigator kinds 'MODULE[.sub]:Class' (repeatable); the harness may name only these, "
                        "the project's own and installed entry points (vo_harness.navigators)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)

    def usage(text: str) -> int:
        print(f"frame client: {text}", file=sys.stderr)
        return EXIT_USAGE

    try:
        ft.parse_address(args.connect)
    except ValueError as exc:
        return usage(f"--connect: {exc}")
    from nav_under_test.registry import allow_plugins

    try:
        allow_plugins(args.plugin)
    except ValueError as exc:
        return usage(f"--plugin: {exc}")
    params = None
    if args.params is not None:
        try:
            params = json.loads(args.params)
        except json.JSONDecodeError as exc:
            return usage(f"--params: not JSON ({exc.msg} at character {exc.pos})")
        if not isinstance(params, dict):
            return usage("--params: expected a JSON object")
    if args.navigator is not None:
        from nav_under_test.registry import navigator_class, validated_params

        try:
            validated_params(navigator_class(args.navigator), params or {}, args.navigator)
        except ValueError as exc:
            return usage(f"--navigator {args.navigator}: {str(exc).splitlines()[-1].strip()}")
    target = args.mavlink
    if target is not None:
        if target.lower() == "none":
            target = ""
        else:
            from nav_under_test.contract.bridge_config import parse_udp_endpoint

            try:
                parse_udp_endpoint(target, "udpout")
            except ValueError as exc:
                return usage(f"--mavlink: {exc}")
    if not 1 <= args.jpeg_quality <= 100:
        return usage(f"--jpeg-quality: expected 1..100, got {args.jpeg_quality}")
    client = FrameClient(args.connect, navigator_kind=args.navigator, params=params, mavlink_target=target,
                         name=args.name, image_encoding=ft.ImageEncoding.JPEG if args.jpeg else ft.ImageEncoding.RAW,
                         jpeg_quality=args.jpeg_quality, connect_timeout_s=args.connect_timeout,
                         shared_memory=not args.no_shm)
    return client.run()


if __name__ == "__main__":
    sys.exit(main())
