"""The frame transport's messages: types, constants, error kinds and the dataclasses they decode to.

Version 1 of the protocol specified in docs/frame_transport.md (byte layouts, handshake, timeouts,
disconnects), so that a C++ pipeline on a Jetson can implement it from the page alone. One TCP
connection per run; the harness listens, the navigator side (the "frame client") connects:

    client  HELLO   ->                 (name, protocol versions, image encoding it wants)
            <- SESSION                 (calibration, MAVLink UDP target, run configuration as JSON)
            READY   ->                 (navigator built and reset)
            <- FRAME  ... RESULT ->    (one RESULT per FRAME: processed, or dropped unprocessed)
            <- BYE    ... BYE ->       (end of run; either side may send ERROR and close instead)

Every message is a 12-byte little-endian header (magic ``VOFT``, u16 version, u16 type, u32 payload
length) and its payload. The navigator's MAVLink goes back over UDP through its bridge, not here.
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass, field

import numpy as np

from nav_under_test.contract.navigator import CameraCalibration, Estimate, Frame, Sensors, TrackingState

#: the protocol version this module speaks (the only one so far)
PROTOCOL_VERSION = 1

MAGIC = b"VOFT"

#: magic (4 bytes), version (u16), message type (u16), payload length in bytes (u32); little-endian
HEADER = struct.Struct("<4sHHI")

HEADER_BYTES = HEADER.size

#: the largest payload accepted (a raw 4056x3040 RGB frame is 37 MB)
MAX_PAYLOAD_BYTES = 128 * 1024 * 1024

#: the port a harness listening for a remote client uses when told only a host
DEFAULT_PORT = 5780

#: JPEG quality when a client asks for JPEG without giving one
DEFAULT_JPEG_QUALITY = 90

#: IMU columns: t_s, gyro x y z (rad/s), accel x y z (m/s^2), body FRD
IMU_COLUMNS = 7

#: the largest RESULT info JSON sent (larger is replaced by a note)
MAX_INFO_BYTES = 64 * 1024


class MsgType(enum.IntEnum):
    """The message types (header field ``type``)."""

    HELLO = 1
    SESSION = 2
    READY = 3
    FRAME = 4
    RESULT = 5
    BYE = 6
    ERROR = 7


class ImageEncoding(enum.IntEnum):
    """How a FRAME carries its pixels: RAW row-major uint8, a JPEG (JFIF) file, or SHM: a slot of the
    harness's shared-memory ring (nav_under_test/transport/shm.py), only when the client offered
    CAP_SHM and is on the harness's machine. A HELLO asks for RAW or JPEG, never SHM."""

    RAW = 0
    JPEG = 1
    SHM = 2


#: HELLO / READY capability bit: the client can read frames from a shared-memory ring on this machine
#: (HELLO: offered; READY: the ring SESSION described is mapped and SHM frames may come)
CAP_SHM = 1


class ResultStatus(enum.IntEnum):
    """PROCESSED: the navigator ran on the frame. DROPPED: a newer frame replaced it before it ran."""

    PROCESSED = 0
    DROPPED = 1


class ErrorCode(enum.IntEnum):
    """ERROR codes: bad bytes, no common version, the navigator failed, the sender is shutting down."""

    PROTOCOL = 1
    VERSION = 2
    NAVIGATOR = 3
    SHUTDOWN = 4


#: CameraCalibration.distortion_model <-> wire code
DISTORTION_CODES = {"none": 0, "brown_conrady": 1, "kannala_brandt": 2}

#: TrackingState <-> wire code (255: the navigator returned no estimate)
STATE_CODES = {TrackingState.NOT_INITIALIZED: 0, TrackingState.OK: 1, TrackingState.RECENTLY_LOST: 2,
               TrackingState.LOST: 3}


NO_STATE = 255


class TransportError(Exception):
    """Base of the frame transport's errors."""


class ProtocolError(TransportError, ValueError):
    """Bytes that are not a valid message: the text names the message type, the field and the offset."""


class ConnectionClosed(TransportError, ConnectionError):
    """The peer closed or reset the connection. ``partial``: it did so in the middle of a message;
    ``reset``: the connection was reset (RST), not closed in order."""

    def __init__(self, message: str, partial: bool = False, reset: bool = False):
        super().__init__(message)
        self.partial = partial
        self.reset = reset


class TransportTimeout(TransportError, TimeoutError):
    """No complete message within the timeout (what was received is kept for the next read)."""


@dataclass(frozen=True)
class Hello:
    """Client -> harness, first message. client_name: free text for the log. min_version, max_version:
    protocol versions the client speaks. image_encoding, jpeg_quality (1..100): how it wants frames.
    capabilities: CAP_* bits it offers (CAP_SHM: frames through shared memory when it is local)."""

    client_name: str
    min_version: int = PROTOCOL_VERSION
    max_version: int = PROTOCOL_VERSION
    image_encoding: ImageEncoding = ImageEncoding.RAW
    jpeg_quality: int = DEFAULT_JPEG_QUALITY
    capabilities: int = 0


@dataclass(frozen=True)
class Session:
    """Harness -> client, answer to HELLO. version: the protocol version of the rest of the session;
    image_encoding: the encoding FRAMEs will use; calibration: the camera of the frames;
    mavlink_target: where the client's bridge sends MAVLink ("udpout:HOST:PORT"); config: the run's
    configuration as JSON (``navigator`` {kind, params}, ``bridge`` (BridgeConfig fields), ``run``;
    with image_encoding SHM also ``shm``, the ring: name, slots, slot_stride, slot_capacity,
    data_offset, token)."""

    calibration: CameraCalibration
    mavlink_target: str
    config: dict = field(default_factory=dict)
    version: int = PROTOCOL_VERSION
    image_encoding: ImageEncoding = ImageEncoding.RAW


@dataclass(frozen=True)
class Ready:
    """Client -> harness: the navigator is built and reset with the calibration; frames may come.
    capabilities: CAP_* bits of SESSION's offer the client took up (CAP_SHM: it mapped the ring)."""

    navigator_name: str
    capabilities: int = 0


@dataclass(frozen=True)
class FrameMessage:
    """Harness -> client: one frame and what the autopilot offers at its time (see Frame, Sensors).
    image_encoding, jpeg_quality: how ``encode`` carries the pixels (decode sets the encoding it read).
    shm: with SHM, where the pixels are (decode then gives ``frame.image`` as a zero-strided placeholder
    of the right shape: read the pixels with RingReader.read(shm.slot, shm.seq, shape))."""

    frame: Frame
    sensors: Sensors
    image_encoding: ImageEncoding = ImageEncoding.RAW
    jpeg_quality: int = DEFAULT_JPEG_QUALITY
    shm: "ShmRef | None" = None


@dataclass(frozen=True)
class ShmRef:
    """Where an SHM FRAME's pixels are: a slot of the ring and the sequence number written into it."""

    slot: int
    seq: int


@dataclass(frozen=True)
class Result:
    """Client -> harness: what became of one frame.

    frame_index: the FRAME's index. status: PROCESSED or DROPPED. t_s: the estimate's time (the
    frame's exposure middle), mission s. state: the tracking state, None when the navigator returned
    no estimate. odom_from_cam: (4, 4) camera (RDF) pose in the navigator's odometry frame, m, or None.
    reset_counter, num_tracked: as in Estimate. keypoints_px: (K, 2) float32 pixels of the tracked
    features, or None. sent: the bridge sent MAVLink for this frame; messages_sent: the bridge's
    running count of MAVLink messages; navigator_ms: wall time of Navigator.process, ms.
    info: the estimate's ``info`` as JSON (events, scalars; what JSON cannot hold becomes a string or null).
    """

    frame_index: int
    status: ResultStatus
    t_s: float
    state: TrackingState | None = None
    odom_from_cam: np.ndarray | None = None
    reset_counter: int = 0
    num_tracked: int = 0
    keypoints_px: np.ndarray | None = None
    sent: bool = False
    messages_sent: int = 0
    navigator_ms: float = 0.0
    info: dict = field(default_factory=dict)

    @classmethod
    def from_estimate(cls, frame_index: int, estimate: Estimate | None, t_s: float, sent: bool,
                      messages_sent: int, navigator_ms: float) -> "Result":
        """A PROCESSED result of ``estimate`` (None: the navigator returned nothing); t_s: the frame's."""
        if estimate is None:
            return cls(frame_index, ResultStatus.PROCESSED, float(t_s), sent=sent, messages_sent=messages_sent,
                       navigator_ms=navigator_ms)
        kp = None if estimate.keypoints_px is None else np.asarray(estimate.keypoints_px, dtype=np.float32).reshape(-1, 2)
        return cls(frame_index, ResultStatus.PROCESSED, float(estimate.t_s), estimate.state, estimate.odom_from_cam,
                   int(estimate.reset_counter), int(estimate.num_tracked), kp, sent, messages_sent, navigator_ms,
                   _plain_json(estimate.info or {}))

    @classmethod
    def dropped(cls, frame_index: int, t_s: float, messages_sent: int) -> "Result":
        """A DROPPED result: the frame was replaced by a newer one before the navigator saw it."""
        return cls(frame_index, ResultStatus.DROPPED, float(t_s), messages_sent=messages_sent)

    def estimate(self) -> Estimate | None:
        """The Estimate this result describes (no covariances: those travel in MAVLink), or None."""
        if self.status != ResultStatus.PROCESSED or self.state is None:
            return None
        return Estimate(t_s=self.t_s, state=self.state, odom_from_cam=self.odom_from_cam,
                        reset_counter=self.reset_counter, num_tracked=self.num_tracked,
                        keypoints_px=self.keypoints_px, info=dict(self.info))


@dataclass(frozen=True)
class Bye:
    """Either side: the run is over (the harness sends it, the client answers and closes)."""

    reason: str = ""


@dataclass(frozen=True)
class ErrorMessage:
    """Either side: a fatal error; the sender closes the connection after it."""

    code: ErrorCode
    text: str


Message = Hello | Session | Ready | FrameMessage | Result | Bye | ErrorMessage


def _plain_json(value):
    """``value`` with what strict JSON cannot hold replaced: numpy scalars and arrays -> numbers and
    lists, NaN/inf -> None, anything else unknown -> its str(). (Unlike the reports' json_safe, no
    "NaN" strings: a C++ client reads plain values; and no harness import in the client's module.)"""
    if isinstance(value, dict):
        return {str(k): _plain_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain_json(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain_json(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float):
        return value if np.isfinite(value) else None
    if value is None or isinstance(value, (bool, int, str)):
        return value
    return str(value)
