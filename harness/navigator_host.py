"""Where the navigator under test runs, and how its failures become records instead of tracebacks.

A host owns the navigator and its MAVLink bridge (the companion-computer side of the link):
``start(calibration)``, ``step(frame, sensors) -> StepResult``, ``close()``. A crash in the
navigator raises NavigatorFailure, which the runner records (with the log) before it writes the
report of everything received so far.

- InProcessHost: the navigator is called in this process, in lockstep (the default; deterministic CI).
- SubprocessHost: the navigator and its bridge run in a child process (spawned fresh, its stdout and
  stderr going to navigator.log), still in lockstep. A segfault, an ``exit()`` inside a C++ library,
  or a frame that takes longer than ``timeout_s`` becomes a NavigatorFailure with the log's tail;
  the child is killed, and the harness goes on to write its report. Use it for anything that can
  take the process down (ORB-SLAM3 calls exit() on a bad vocabulary and can segfault).
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

from harness.mavlink_config import BridgeConfig
from nav_under_test.interface import CameraCalibration, Estimate, Frame, Sensors
from nav_under_test.mavlink_bridge import make_bridge
from nav_under_test.registry import NavigatorSection


class NavigatorFailure(Exception):
    """The navigator crashed, hung or exited. kind: "crash" | "hang" | "exit"; log_path: its log."""

    def __init__(self, kind: str, message: str, log_path: Path | None = None):
        super().__init__(message)
        self.kind = kind
        self.log_path = log_path

    def to_dict(self) -> dict:
        return {"kind": self.kind, "message": str(self), "log": str(self.log_path) if self.log_path else None}


@dataclass(frozen=True)
class StepResult:
    """One frame's outcome: the navigator's estimate (or None), whether the bridge sent it, the bridge's
    running count of MAVLink messages sent, and the wall time the navigator took, milliseconds."""

    estimate: Estimate | None
    sent: bool
    messages_sent: int
    navigator_ms: float


class InProcessHost:
    """Runs the navigator in this process and its bridge beside it."""

    def __init__(self, section: NavigatorSection, bridge_config: BridgeConfig, target: str, log_path: Path):
        self.section = section
        self.bridge_config = bridge_config
        self.target = target
        self.log_path = Path(log_path)
        self._navigator = None
        self._bridge = None
        self._messages_sent = 0

    def start(self, calibration: CameraCalibration) -> None:
        try:
            self._navigator = self.section.build()
            self._navigator.reset(calibration)
        except Exception as exc:  # noqa: BLE001 - a navigator's own bug is a recorded failure
            raise self._failure("crash", f"navigator {self.section.kind!r} failed to start: {exc}") from exc
        self._bridge = make_bridge(self.bridge_config, calibration, self.target)

    def step(self, frame: Frame, sensors: Sensors) -> StepResult:
        t0 = time.perf_counter()
        try:
            estimate = self._navigator.process(frame, sensors)
        except Exception as exc:  # noqa: BLE001
            raise self._failure("crash", f"navigator {self.section.kind!r} raised on frame {frame.index}: "
                                         f"{type(exc).__name__}: {exc}") from exc
        navigator_ms = (time.perf_counter() - t0) * 1e3
        sent = bool(estimate is not None and self._bridge.send(estimate, sensors))
        return StepResult(estimate, sent, self._bridge.messages_sent, navigator_ms)

    def _failure(self, kind: str, message: str) -> NavigatorFailure:
        with open(self.log_path, "a") as log:
            log.write(message + "\n\n" + traceback.format_exc() + "\n")
        return NavigatorFailure(kind, message, self.log_path)

    @property
    def messages_sent(self) -> int:
        """MAVLink messages the bridge has sent (kept after close)."""
        if self._bridge is not None:
            self._messages_sent = self._bridge.messages_sent
        return self._messages_sent

    def close(self) -> None:
        self.messages_sent  # noqa: B018 - keep the count before the bridge goes
        for part in (self._navigator, self._bridge):
            if part is not None:
                try:
                    part.close()
                except Exception:  # noqa: BLE001 - closing must not hide the run's result
                    pass
        self._navigator = self._bridge = None


def _log_tail(path: Path, n_lines: int = 20) -> str:
    try:
        lines = Path(path).read_text(errors="replace").splitlines()
    except OSError:
        return ""
    return "\n".join(lines[-n_lines:])


def _child_main(conn, section_json: dict, bridge_json: dict, target: str, calibration: CameraCalibration,
                log_path: str) -> None:
    """The child process: navigator + bridge, answering one message per frame over ``conn``.

    Protocol (pickled tuples over a multiprocessing Pipe): parent sends ("frame", Frame, Sensors) or
    ("close",); child answers ("ok", StepResult) or ("error", text) after a Python exception.
    """
    log = open(log_path, "a", buffering=1)
    os.dup2(log.fileno(), 1)  # C++ prints (ORB-SLAM3) go to the log, not the harness's terminal
    os.dup2(log.fileno(), 2)
    sys.stdout = sys.stderr = log
    try:
        host = InProcessHost(NavigatorSection.model_validate(section_json), BridgeConfig.model_validate(bridge_json),
                             target, Path(log_path))
        host.start(calibration)
        conn.send(("ready", None))
        while True:
            msg = conn.recv()
            if msg[0] == "close":
                host.close()
                conn.send(("closed", None))
                return
            _, frame, sensors = msg
            try:
                conn.send(("ok", host.step(frame, sensors)))
            except NavigatorFailure as exc:  # its traceback is in the log already
                conn.send(("error", str(exc)))
                return
    except Exception as exc:  # noqa: BLE001 - reported to the parent, then the child ends
        print(traceback.format_exc(), flush=True)
        try:
            conn.send(("error", f"{type(exc).__name__}: {exc}"))
        except (OSError, ValueError):
            pass


class SubprocessHost:
    """Runs the navigator (and its bridge) in a spawned child process; see the module docstring."""

    #: seconds the child may take to import and construct the navigator
    START_TIMEOUT_S = 120.0

    def __init__(self, section: NavigatorSection, bridge_config: BridgeConfig, target: str, log_path: Path):
        self.section = section
        self.bridge_config = bridge_config
        self.target = target
        self.log_path = Path(log_path)
        self._proc = None
        self._conn = None
        self._messages_sent = 0

    def start(self, calibration: CameraCalibration) -> None:
        self.log_path.write_text(f"navigator {self.section.kind!r} in a child process\n")
        ctx = multiprocessing.get_context("spawn")
        parent, child = ctx.Pipe()
        self._proc = ctx.Process(target=_child_main, name=f"navigator-{self.section.kind}", daemon=True,
                                 args=(child, self.section.model_dump(mode="json"),
                                       self.bridge_config.model_dump(mode="json"), self.target, calibration,
                                       str(self.log_path)))
        self._proc.start()
        child.close()
        self._conn = parent
        self._expect("ready", self.START_TIMEOUT_S, "starting")

    def _expect(self, tag: str, timeout_s: float, doing: str):
        conn, proc = self._conn, self._proc
        try:
            ready = conn.poll(timeout_s)
        except (EOFError, OSError):
            ready = True
        if not ready:
            self._kill()
            raise NavigatorFailure("hang", f"navigator {self.section.kind!r} did not answer within {timeout_s:g} s "
                                           f"while {doing}; killed. Log tail:\n{_log_tail(self.log_path)}",
                                   self.log_path)
        try:
            got, payload = conn.recv()
        except (EOFError, OSError):
            proc.join(5.0)
            code = proc.exitcode
            kind, how = ("crash", f"was killed by signal {-code}") if code is not None and code < 0 else \
                ("exit", f"exited with code {code}")
            raise NavigatorFailure(kind, f"navigator {self.section.kind!r} {how} while {doing}. "
                                         f"Log tail:\n{_log_tail(self.log_path)}", self.log_path) from None
        if got == "error":
            self._kill()
            raise NavigatorFailure("crash", f"navigator {self.section.kind!r} failed while {doing}: {payload}",
                                   self.log_path)
        if got != tag:
            self._kill()
            raise NavigatorFailure("crash", f"navigator child answered {got!r} instead of {tag!r}", self.log_path)
        return payload

    def step(self, frame: Frame, sensors: Sensors) -> StepResult:
        try:
            self._conn.send(("frame", frame, sensors))
        except (OSError, ValueError, BrokenPipeError):
            pass  # the child is gone; _expect reports how
        result = self._expect("ok", self.section.timeout_s, f"processing frame {frame.index}")
        self._messages_sent = result.messages_sent
        return result

    @property
    def messages_sent(self) -> int:
        return self._messages_sent

    def _kill(self) -> None:
        if self._proc is not None and self._proc.is_alive():
            self._proc.kill()
            self._proc.join(5.0)

    def close(self) -> None:
        if self._proc is None:
            return
        if self._proc.is_alive():
            try:
                self._conn.send(("close",))
                if self._conn.poll(10.0):
                    self._conn.recv()
            except (OSError, EOFError, ValueError):
                pass
            self._proc.join(5.0)
        self._kill()
        self._conn.close()
        self._proc = None


def _network_host(*args):
    from harness.network_host import NetworkHost  # imports this module: resolved when first used

    return NetworkHost(*args)


#: NavigatorSection.isolation -> host class (or factory)
HOSTS = {"in_process": InProcessHost, "subprocess": SubprocessHost, "network": _network_host}
