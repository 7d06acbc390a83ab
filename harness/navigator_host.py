"""Where the navigator under test runs, and how its failures become records instead of tracebacks.

A host owns the navigator and its MAVLink bridge (the companion-computer side of the link):
``start(calibration)``, ``step(frame, sensors) -> StepResult``, ``close()``. A crash in the
navigator raises NavigatorFailure, which the runner records (with the log) before it writes the
report of everything received so far.

- InProcessHost: the navigator is called in this process, in lockstep (the default; deterministic CI).
"""

from __future__ import annotations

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
        self.log_path.write_text(message + "\n\n" + traceback.format_exc())
        return NavigatorFailure(kind, message, self.log_path)

    @property
    def messages_sent(self) -> int:
        return self._bridge.messages_sent if self._bridge is not None else 0

    def close(self) -> None:
        for part in (self._navigator, self._bridge):
            if part is not None:
                try:
                    part.close()
                except Exception:  # noqa: BLE001 - closing must not hide the run's result
                    pass
        self._navigator = self._bridge = None
