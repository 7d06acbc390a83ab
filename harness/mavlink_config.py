"""Configuration of the MAVLink link: the bridge (sender), the sink (receiver) and ArduPilot's parameters.

The scenario's optional ``mavlink:`` section is a :class:`MavlinkSection`; every field has a default
so the section may be omitted. The ArduPilot parameters the sink checks against (and the fake
autopilot obeys) are one model, :class:`ArduPilotParams`, that both :class:`SinkConfig` and
``harness.fake_autopilot.FakeAutopilotConfig`` extend, so their names are written once and match
ArduPilot's (lower-cased). See docs/mavlink.md.
"""

from __future__ import annotations

import re
from typing import Annotated, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, field_validator, model_validator

#: MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY, the component id a VIO companion should use.
COMPID_VISUAL_INERTIAL_ODOMETRY = 197
#: MAV_COMP_ID_AUTOPILOT1, the component id of ArduPilot itself.
COMPID_AUTOPILOT = 1

_HEX64 = re.compile(r"^[0-9a-fA-F]{64}$")


def parse_udp_endpoint(text: str, scheme: str) -> tuple[str, int]:
    """``"<scheme>:HOST:PORT"`` (e.g. ``udpin:127.0.0.1:14550``) -> (host, port).

    The host must be written out (no implicit "all interfaces"); port 0 means an ephemeral port.
    Raises ValueError naming what was expected.
    """
    parts = str(text).split(":")
    if len(parts) != 3 or parts[0] != scheme:
        raise ValueError(f"expected '{scheme}:HOST:PORT' (e.g. '{scheme}:127.0.0.1:14550'), got {text!r}")
    host, port_text = parts[1].strip(), parts[2].strip()
    if not host:
        raise ValueError(f"{text!r}: the host must be given explicitly (127.0.0.1 for this machine)")
    if not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
        raise ValueError(f"{text!r}: port must be an integer 0..65535")
    return host, int(port_text)


def signing_key_bytes(key_hex: str | None) -> bytes | None:
    """64 hex digits -> the 32-byte MAVLink2 signing key (None stays None)."""
    return None if key_hex is None else bytes.fromhex(key_hex)


def _check_key_hex(value: str | None) -> str | None:
    if value is not None and not _HEX64.match(value):
        raise ValueError("signing_key_hex must be 64 hex digits (a 32-byte MAVLink2 secret key)")
    return value


#: A 64-hex-digit MAVLink2 signing key, or None.
SigningKeyHex = Annotated[str | None, AfterValidator(_check_key_hex)]


class ArduPilotParams(BaseModel):
    """The ArduPilot parameters that decide what the autopilot does with vision messages.

    viso_delay_ms: VISO_DELAY_MS, the delay subtracted from each corrected timestamp (0..250 ms).
    viso_pos_m_nse: VISO_POS_M_NSE, metres, the floor of posErr. viso_yaw_m_nse: VISO_YAW_M_NSE, rad,
    the floor of angErr. viso_qual_min: VISO_QUAL_MIN (-1..100). sysid_this_mav: the vehicle's
    system id. sysid_enforce / mav_gcs_sysid: SYSID_ENFORCE and the GCS system id it admits.
    signing_key_hex: the vehicle's MAVLink2 signing key (None: signing off).
    signing_allow_unsigned: model a channel that accepts unsigned frames (ArduPilot's channel 0, USB).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    viso_delay_ms: float = Field(10.0, ge=0.0, le=250.0)
    viso_pos_m_nse: float = Field(0.2, ge=0.0)
    viso_yaw_m_nse: float = Field(0.2, ge=0.0)
    viso_qual_min: int = Field(0, ge=-1, le=100)
    sysid_this_mav: int = Field(1, ge=1, le=255)
    sysid_enforce: bool = False
    mav_gcs_sysid: int = Field(255, ge=1, le=255)
    signing_key_hex: SigningKeyHex = None
    signing_allow_unsigned: bool = False


class SinkConfig(ArduPilotParams):
    """The MAVLink sink: where it listens and how it judges what it receives.

    listen: ``udpin:HOST:PORT``; 127.0.0.1 by default, port 0 = ephemeral. Any other host must be
    written out. time_offset_s: the bridge's time base, usec = (mission_s + time_offset_s) * 1e6.
    expected_compid: the sender's component id (197 = visual-inertial odometry).
    reset_jump_k, reset_jump_min_m: a position step larger than max(k * posErr, min) without a
    reset_counter change is a jump. min_rate_hz: below this median rate the link is warned.
    unit_slope_tolerance: allowed |slope - 1| of message time against arrival time.
    """

    listen: str = "udpin:127.0.0.1:0"
    time_offset_s: float = 0.0
    expected_compid: int = Field(COMPID_VISUAL_INERTIAL_ODOMETRY, ge=0, le=255)
    reset_jump_k: float = Field(5.0, gt=0.0)
    reset_jump_min_m: float = Field(1.0, ge=0.0)
    min_rate_hz: float = Field(4.0, gt=0.0)
    unit_slope_tolerance: float = Field(0.02, gt=0.0, lt=1.0)

    @field_validator("listen")
    @classmethod
    def _listen(cls, value: str) -> str:
        parse_udp_endpoint(value, "udpin")
        return value


class GpsOrigin(BaseModel):
    """The EKF origin sent once as SET_GPS_GLOBAL_ORIGIN: degrees and metres above mean sea level."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    lat_deg: float = Field(ge=-90.0, le=90.0)
    lon_deg: float = Field(ge=-180.0, le=180.0)
    alt_amsl_m: float = Field(ge=-500.0, le=9000.0)


class BridgeConfig(BaseModel):
    """The VO-to-MAVLink bridge (nav_under_test/mavlink_bridge.py).

    kind: "mavlink_bridge" (ours) or "seed_bridge" (the seed's ORBSLAM3Bridge, kept with its errors).
    message: the pose message. send_vision_speed: also send VISION_SPEED_ESTIMATE (NED m/s).
    rate_hz: at most this many pose messages per second of estimate time (None: every estimate).
    sysid, compid: the bridge's own ids (the vehicle's sysid, compid 197 = VIO).
    time_offset_s: usec = (estimate.t_s + time_offset_s) * 1e6 (the exposure middle on the link's
    time base; must match the sink's). gps_origin: sent once as SET_GPS_GLOBAL_ORIGIN before the
    first pose. signing_key_hex / signing_link_id: MAVLink2 signing of every frame.
    velocity_window_s: velocities are the position difference over about this much estimate time.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    kind: Literal["mavlink_bridge", "seed_bridge"] = "mavlink_bridge"
    message: Literal["VISION_POSITION_ESTIMATE", "ODOMETRY"] = "VISION_POSITION_ESTIMATE"
    send_vision_speed: bool = False
    rate_hz: float | None = Field(None, gt=0.0)
    sysid: int = Field(1, ge=1, le=255)
    compid: int = Field(COMPID_VISUAL_INERTIAL_ODOMETRY, ge=0, le=255)
    time_offset_s: float = Field(0.0, ge=0.0)
    gps_origin: GpsOrigin | None = None
    signing_key_hex: SigningKeyHex = None
    signing_link_id: int = Field(1, ge=0, le=255)
    velocity_window_s: float = Field(0.1, gt=0.0)


class MavlinkSection(BaseModel):
    """The scenario's ``mavlink:`` section: the bridge and the sink (both optional)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    bridge: BridgeConfig = BridgeConfig()
    sink: SinkConfig = SinkConfig()

    @model_validator(mode="after")
    def _same_time_base(self) -> "MavlinkSection":
        if self.bridge.time_offset_s != self.sink.time_offset_s:
            raise ValueError(
                f"mavlink.bridge.time_offset_s ({self.bridge.time_offset_s}) and mavlink.sink.time_offset_s "
                f"({self.sink.time_offset_s}) must be equal: the sink maps timestamps back with it")
        return self
