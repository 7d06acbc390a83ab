"""Fixtures the hosting tests share."""

from __future__ import annotations

import pytest

from harness.core.mission_clock import LockstepClock
from harness.mavlink.config import SinkConfig
from harness.mavlink.sink import MavlinkSink


@pytest.fixture
def sink():
    """A real MAVLink sink on 127.0.0.1 (an ephemeral UDP port) on a lockstep clock, ``sink.test_clock``."""
    clock = LockstepClock(0.0)
    s = MavlinkSink(SinkConfig(), clock=clock).start()
    s.test_clock = clock
    yield s
    s.stop()
