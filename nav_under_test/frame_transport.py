"""The frame transport: frames from the harness to a navigator in another process or on another host.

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

This module is pure encoding and decoding (:func:`encode`, :func:`decode`) plus a few blocking
socket helpers (:class:`MessageReader`, :func:`send_message`, :func:`connect`, :func:`listen`). Bad
bytes raise :class:`ProtocolError` naming the message and field; a peer that goes away raises
:class:`ConnectionClosed`; nothing here waits longer than the timeout it is given.
"""

from __future__ import annotations

import enum
import json
import socket
import struct
import time
from dataclasses import dataclass, field

import numpy as np

from nav_under_test.interface import CameraCalibration, Estimate, Frame, Sensors, TrackingState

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
    """How a FRAME carries its pixels: RAW row-major uint8, or a JPEG (JFIF) file."""

    RAW = 0
    JPEG = 1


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
_DISTORTION_NAMES = {v: k for k, v in DISTORTION_CODES.items()}
#: TrackingState <-> wire code (255: the navigator returned no estimate)
STATE_CODES = {TrackingState.NOT_INITIALIZED: 0, TrackingState.OK: 1, TrackingState.RECENTLY_LOST: 2,
               TrackingState.LOST: 3}
NO_STATE = 255
_STATES = {v: k for k, v in STATE_CODES.items()}
#: RESULT flag bits
FLAG_ESTIMATE, FLAG_POSE, FLAG_SENT = 1, 2, 4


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


# ---- messages ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Hello:
    """Client -> harness, first message. client_name: free text for the log. min_version, max_version:
    protocol versions the client speaks. image_encoding, jpeg_quality (1..100): how it wants frames."""

    client_name: str
    min_version: int = PROTOCOL_VERSION
    max_version: int = PROTOCOL_VERSION
    image_encoding: ImageEncoding = ImageEncoding.RAW
    jpeg_quality: int = DEFAULT_JPEG_QUALITY


@dataclass(frozen=True)
class Session:
    """Harness -> client, answer to HELLO. version: the protocol version of the rest of the session;
    image_encoding: the encoding FRAMEs will use; calibration: the camera of the frames;
    mavlink_target: where the client's bridge sends MAVLink ("udpout:HOST:PORT"); config: the run's
    configuration as JSON (``navigator`` {kind, params}, ``bridge`` (BridgeConfig fields), ``run``)."""

    calibration: CameraCalibration
    mavlink_target: str
    config: dict = field(default_factory=dict)
    version: int = PROTOCOL_VERSION
    image_encoding: ImageEncoding = ImageEncoding.RAW


@dataclass(frozen=True)
class Ready:
    """Client -> harness: the navigator is built and reset with the calibration; frames may come."""

    navigator_name: str


@dataclass(frozen=True)
class FrameMessage:
    """Harness -> client: one frame and what the autopilot offers at its time (see Frame, Sensors).
    image_encoding, jpeg_quality: how ``encode`` carries the pixels (decode sets the encoding it read)."""

    frame: Frame
    sensors: Sensors
    image_encoding: ImageEncoding = ImageEncoding.RAW
    jpeg_quality: int = DEFAULT_JPEG_QUALITY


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
_TYPE_OF = {Hello: MsgType.HELLO, Session: MsgType.SESSION, Ready: MsgType.READY, FrameMessage: MsgType.FRAME,
            Result: MsgType.RESULT, Bye: MsgType.BYE, ErrorMessage: MsgType.ERROR}


# ---- byte-level writer and reader ----------------------------------------------------------------

class _Writer:
    def __init__(self) -> None:
        self._parts: list[bytes] = []

    def pack(self, fmt: str, *values) -> None:
        self._parts.append(struct.pack("<" + fmt, *values))

    def f64s(self, values, n: int, what: str) -> None:
        a = np.ascontiguousarray(values, dtype="<f8").ravel()
        if a.size != n:
            raise ValueError(f"{what}: expected {n} numbers, got {a.size}")
        self._parts.append(a.tobytes())

    def raw(self, data: bytes) -> None:
        self._parts.append(bytes(data))

    def str16(self, text: str, what: str) -> None:
        data = str(text).encode("utf-8")
        if len(data) > 0xFFFF:
            raise ValueError(f"{what}: {len(data)} bytes, at most 65535")
        self.pack("H", len(data))
        self._parts.append(data)

    def str32(self, text: str) -> None:
        data = str(text).encode("utf-8")
        self.pack("I", len(data))
        self._parts.append(data)

    def payload(self) -> bytes:
        return b"".join(self._parts)


class _Reader:
    def __init__(self, name: str, data) -> None:
        self._name = name
        self._data = memoryview(data).cast("B")
        self._pos = 0

    def take(self, n: int, what: str) -> memoryview:
        if n < 0 or self._pos + n > len(self._data):
            raise ProtocolError(f"{self._name}: truncated: {what} needs {n} bytes at offset {self._pos}, "
                                f"only {len(self._data) - self._pos} left")
        out = self._data[self._pos:self._pos + n]
        self._pos += n
        return out

    def unpack(self, fmt: str, what: str) -> tuple:
        s = struct.Struct("<" + fmt)
        return s.unpack(self.take(s.size, what))

    def f64s(self, n: int, what: str) -> np.ndarray:
        return np.frombuffer(self.take(8 * n, what), dtype="<f8").astype(np.float64)

    def str16(self, what: str) -> str:
        (n,) = self.unpack("H", f"{what} length")
        return self._text(self.take(n, what), what)

    def str32(self, what: str) -> str:
        (n,) = self.unpack("I", f"{what} length")
        return self._text(self.take(n, what), what)

    def _text(self, data: memoryview, what: str) -> str:
        try:
            return bytes(data).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ProtocolError(f"{self._name}: {what} is not UTF-8 ({exc.reason} at byte {exc.start})") from None

    def code(self, enum_type, value: int, what: str):
        try:
            return enum_type(value)
        except ValueError:
            raise ProtocolError(f"{self._name}: {what} {value} is not one of "
                                f"{', '.join(f'{m.value} ({m.name})' for m in enum_type)}") from None

    def end(self) -> None:
        if self._pos != len(self._data):
            raise ProtocolError(f"{self._name}: {len(self._data) - self._pos} unexpected bytes after the last field "
                                f"(offset {self._pos})")


# ---- payloads ------------------------------------------------------------------------------------

def _write_calibration(w: _Writer, c: CameraCalibration) -> None:
    if c.distortion_model not in DISTORTION_CODES:
        raise ValueError(f"calibration.distortion_model {c.distortion_model!r} has no wire code "
                         f"(expected one of {', '.join(DISTORTION_CODES)})")
    w.pack("II", int(c.width_px), int(c.height_px))
    w.f64s([c.fx_px, c.fy_px, c.cx_px, c.cy_px, c.fps, c.line_time_s], 6, "calibration intrinsics")
    w.f64s(c.body_from_cam, 16, "calibration.body_from_cam")
    dist = [float(x) for x in c.distortion]
    if len(dist) > 255:
        raise ValueError("calibration.distortion: at most 255 coefficients")
    w.pack("BBH", DISTORTION_CODES[c.distortion_model], len(dist), 0)
    w.f64s(dist, len(dist), "calibration.distortion")


def _read_calibration(r: _Reader) -> CameraCalibration:
    width, height = r.unpack("II", "calibration width/height")
    fx, fy, cx, cy, fps, line_time = r.f64s(6, "calibration intrinsics")
    body_from_cam = r.f64s(16, "calibration.body_from_cam").reshape(4, 4)
    model_code, n_dist, _ = r.unpack("BBH", "calibration distortion model")
    if model_code not in _DISTORTION_NAMES:
        raise ProtocolError(f"SESSION: distortion model code {model_code} is not one of "
                            f"{', '.join(f'{v} ({k})' for k, v in DISTORTION_CODES.items())}")
    dist = tuple(float(x) for x in r.f64s(n_dist, "calibration.distortion"))
    return CameraCalibration(width_px=int(width), height_px=int(height), fx_px=float(fx), fy_px=float(fy),
                             cx_px=float(cx), cy_px=float(cy), fps=float(fps), body_from_cam=body_from_cam,
                             distortion_model=_DISTORTION_NAMES[model_code], distortion=dist,
                             line_time_s=float(line_time))


def _encode_image(w: _Writer, image: np.ndarray, encoding: ImageEncoding, jpeg_quality: int) -> None:
    image = np.asarray(image)
    if image.dtype != np.uint8 or image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] not in (1, 3)):
        raise ValueError(f"frame.image must be (H, W) or (H, W, 3) uint8, got {image.shape} {image.dtype}")
    height, width = image.shape[:2]
    channels = 1 if image.ndim == 2 else image.shape[2]
    if encoding == ImageEncoding.JPEG:
        import cv2

        bgr = image if channels == 1 else cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2BGR)
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(min(max(jpeg_quality, 1), 100))])
        if not ok:
            raise ValueError("frame.image: JPEG encoding failed")
        data = buf.tobytes()
    else:
        data = np.ascontiguousarray(image).tobytes()
    w.pack("BBBBIII", int(encoding), channels, 1, 0, height, width, len(data))
    w.raw(data)


def _decode_image(r: _Reader) -> tuple[np.ndarray, ImageEncoding]:
    enc_code, channels, dtype_code, _, height, width, n = r.unpack("BBBBIII", "image header")
    encoding = r.code(ImageEncoding, enc_code, "image encoding")
    if channels not in (1, 3):
        raise ProtocolError(f"FRAME: image channels {channels}, expected 1 or 3")
    if dtype_code != 1:
        raise ProtocolError(f"FRAME: image dtype code {dtype_code}, expected 1 (uint8)")
    data = r.take(n, "image data")
    shape = (height, width) if channels == 1 else (height, width, 3)
    if encoding == ImageEncoding.RAW:
        expected = height * width * channels
        if n != expected:
            raise ProtocolError(f"FRAME: raw image of {height}x{width}x{channels} needs {expected} bytes, "
                                f"the message says {n}")
        image = np.frombuffer(data, dtype=np.uint8).reshape(shape)
        return (image if image.flags.writeable else image.copy()), encoding
    import cv2

    decoded = cv2.imdecode(np.frombuffer(data, dtype=np.uint8),
                           cv2.IMREAD_GRAYSCALE if channels == 1 else cv2.IMREAD_COLOR)
    if decoded is None:
        raise ProtocolError(f"FRAME: {n} bytes of JPEG image data could not be decoded")
    if channels == 3:
        decoded = cv2.cvtColor(decoded, cv2.COLOR_BGR2RGB)
    if decoded.shape != shape:
        raise ProtocolError(f"FRAME: JPEG decodes to {decoded.shape}, the message says {shape}")
    return decoded, encoding


def _encode_hello(w: _Writer, msg: Hello) -> None:
    w.pack("HHBBH", msg.min_version, msg.max_version, int(msg.image_encoding), int(msg.jpeg_quality), 0)
    w.str16(msg.client_name, "HELLO client_name")


def _encode_session(w: _Writer, msg: Session) -> None:
    w.pack("HBB", msg.version, int(msg.image_encoding), 0)
    _write_calibration(w, msg.calibration)
    w.str16(msg.mavlink_target, "SESSION mavlink_target")
    w.str32(json.dumps(msg.config, allow_nan=False, separators=(",", ":")))


def _encode_frame(w: _Writer, msg: FrameMessage) -> None:
    f, s = msg.frame, msg.sensors
    imu = np.asarray(s.imu, dtype=float).reshape(-1, IMU_COLUMNS)
    w.pack("Id", int(f.index), float(f.t_s))
    w.pack("d", float(s.baro_alt_m))
    w.f64s(s.attitude_ned_from_body, 9, "sensors.attitude_ned_from_body")
    w.pack("I", len(imu))
    w.f64s(imu, imu.size, "sensors.imu")
    w.str16(f.key, "frame.key")
    _encode_image(w, f.image, ImageEncoding(msg.image_encoding), msg.jpeg_quality)


def _encode_result(w: _Writer, msg: Result) -> None:
    flags = (FLAG_ESTIMATE if msg.state is not None else 0) | (FLAG_POSE if msg.odom_from_cam is not None else 0) \
        | (FLAG_SENT if msg.sent else 0)
    state = NO_STATE if msg.state is None else STATE_CODES[msg.state]
    w.pack("IBBBB", int(msg.frame_index), int(msg.status), state, flags, 0)
    w.pack("dd", float(msg.t_s), float(msg.navigator_ms))
    w.pack("IIQ", int(msg.reset_counter) & 0xFFFFFFFF, int(msg.num_tracked), int(msg.messages_sent))
    w.f64s(np.full(16, np.nan) if msg.odom_from_cam is None else msg.odom_from_cam, 16, "RESULT odom_from_cam")
    kp = np.zeros((0, 2)) if msg.keypoints_px is None else np.asarray(msg.keypoints_px).reshape(-1, 2)
    w.pack("I", len(kp))
    w.raw(np.ascontiguousarray(kp, dtype="<f4").tobytes())
    info = json.dumps(_plain_json(msg.info), allow_nan=False, separators=(",", ":")) if msg.info else ""
    if len(info) > MAX_INFO_BYTES:
        info = json.dumps({"info_dropped": f"{len(info)} bytes of JSON, more than {MAX_INFO_BYTES}"})
    w.str32(info)


def _encode_error(w: _Writer, msg: ErrorMessage) -> None:
    w.pack("H", int(msg.code))
    w.str16(msg.text[:4000], "ERROR text")


_ENCODERS = {
    Hello: _encode_hello,
    Session: _encode_session,
    Ready: lambda w, msg: w.str16(msg.navigator_name, "READY navigator_name"),
    FrameMessage: _encode_frame,
    Result: _encode_result,
    Bye: lambda w, msg: w.str16(msg.reason, "BYE reason"),
    ErrorMessage: _encode_error,
}


def _decode_hello(r: _Reader) -> Hello:
    lo, hi, enc, quality, _ = r.unpack("HHBBH", "HELLO versions/encoding")
    encoding = r.code(ImageEncoding, enc, "image encoding")
    return Hello(r.str16("client_name"), lo, hi, encoding, quality or DEFAULT_JPEG_QUALITY)


def _decode_session(r: _Reader) -> Session:
    version, enc, _ = r.unpack("HBB", "SESSION version/encoding")
    encoding = r.code(ImageEncoding, enc, "image encoding")
    calibration = _read_calibration(r)
    target = r.str16("mavlink_target")
    return Session(calibration, target, _json_object(r.str32("config"), "SESSION: config"), version, encoding)


def _json_object(text: str, what: str) -> dict:
    """A JSON object from its text ("" = {}); ProtocolError otherwise."""
    try:
        value = json.loads(text) if text else {}
    except json.JSONDecodeError as exc:
        raise ProtocolError(f"{what} is not JSON ({exc.msg} at character {exc.pos})") from None
    if not isinstance(value, dict):
        raise ProtocolError(f"{what} must be a JSON object, got {type(value).__name__}")
    return value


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


def _decode_frame(r: _Reader) -> FrameMessage:
    index, t_s = r.unpack("Id", "frame index/t_s")
    (baro,) = r.unpack("d", "baro_alt_m")
    attitude = r.f64s(9, "attitude_ned_from_body").reshape(3, 3)
    (n_imu,) = r.unpack("I", "imu sample count")
    imu = r.f64s(n_imu * IMU_COLUMNS, "imu samples").reshape(n_imu, IMU_COLUMNS)
    key = r.str16("key")
    image, encoding = _decode_image(r)
    return FrameMessage(Frame(index=int(index), t_s=float(t_s), image=image, key=key),
                        Sensors(baro_alt_m=float(baro), attitude_ned_from_body=attitude, imu=imu), encoding)


def _decode_result(r: _Reader) -> Result:
    index, status_code, state_code, flags, _ = r.unpack("IBBBB", "RESULT index/status")
    status = r.code(ResultStatus, status_code, "status")
    t_s, navigator_ms = r.unpack("dd", "t_s/navigator_ms")
    reset_counter, num_tracked, messages_sent = r.unpack("IIQ", "counters")
    pose = r.f64s(16, "odom_from_cam").reshape(4, 4)
    (n_kp,) = r.unpack("I", "keypoint count")
    kp = np.frombuffer(r.take(8 * n_kp, "keypoints"), dtype="<f4").astype(np.float32).reshape(n_kp, 2)
    info = _json_object(r.str32("info"), "RESULT: info")
    state = None
    if flags & FLAG_ESTIMATE:
        if state_code not in _STATES:
            raise ProtocolError(f"RESULT: tracking state code {state_code} is not one of "
                                f"{', '.join(f'{v} ({k.value})' for k, v in STATE_CODES.items())}")
        state = _STATES[state_code]
    return Result(int(index), status, float(t_s), state, pose if flags & FLAG_POSE else None, int(reset_counter),
                  int(num_tracked), kp if flags & FLAG_ESTIMATE else None, bool(flags & FLAG_SENT),
                  int(messages_sent), float(navigator_ms), info)


_DECODERS = {
    MsgType.HELLO: _decode_hello,
    MsgType.SESSION: _decode_session,
    MsgType.READY: lambda r: Ready(r.str16("navigator_name")),
    MsgType.FRAME: _decode_frame,
    MsgType.RESULT: _decode_result,
    MsgType.BYE: lambda r: Bye(r.str16("reason")),
    MsgType.ERROR: lambda r: ErrorMessage(r.code(ErrorCode, r.unpack("H", "code")[0], "error code"), r.str16("text")),
}


# ---- whole messages ------------------------------------------------------------------------------

def encode(msg: Message, version: int = PROTOCOL_VERSION) -> bytes:
    """The bytes of one message: header + payload. ValueError when a field cannot be carried."""
    encoder = _ENCODERS.get(type(msg))
    if encoder is None:
        raise TypeError(f"not a frame transport message: {type(msg).__name__}")
    w = _Writer()
    encoder(w, msg)
    payload = w.payload()
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise ValueError(f"{_TYPE_OF[type(msg)].name}: payload of {len(payload)} bytes exceeds {MAX_PAYLOAD_BYTES}")
    return HEADER.pack(MAGIC, version, int(_TYPE_OF[type(msg)]), len(payload)) + payload


def decode_header(header: bytes, max_payload_bytes: int = MAX_PAYLOAD_BYTES) -> tuple[MsgType, int]:
    """(message type, payload length) of a 12-byte header. ProtocolError names what is wrong."""
    if len(header) < HEADER_BYTES:
        raise ProtocolError(f"truncated header: {len(header)} of {HEADER_BYTES} bytes")
    magic, version, type_code, length = HEADER.unpack(bytes(header[:HEADER_BYTES]))
    if magic != MAGIC:
        raise ProtocolError(f"bad magic {magic!r} (expected {MAGIC!r}): not a frame transport message "
                            f"(first bytes {bytes(header[:HEADER_BYTES]).hex()})")
    if version != PROTOCOL_VERSION:
        raise ProtocolError(f"protocol version {version} in the header; this side speaks {PROTOCOL_VERSION}")
    try:
        msg_type = MsgType(type_code)
    except ValueError:
        raise ProtocolError(f"unknown message type {type_code} (known: "
                            f"{', '.join(f'{m.value} {m.name}' for m in MsgType)})") from None
    if length > max_payload_bytes:
        raise ProtocolError(f"{msg_type.name}: payload length {length} exceeds the limit of {max_payload_bytes} bytes")
    return msg_type, length


def decode_payload(msg_type: MsgType, payload) -> Message:
    """The message of this type in ``payload`` (bytes-like, exactly its length)."""
    reader = _Reader(MsgType(msg_type).name, payload)
    msg = _DECODERS[MsgType(msg_type)](reader)
    reader.end()
    return msg


def decode(data: bytes) -> Message:
    """Exactly one whole message (header + payload) from ``data``; ProtocolError otherwise."""
    msg_type, length = decode_header(data)
    got = len(data) - HEADER_BYTES
    if got < length:
        raise ProtocolError(f"{msg_type.name}: truncated: the header announces {length} payload bytes, {got} present")
    if got > length:
        raise ProtocolError(f"{msg_type.name}: {got - length} bytes after the end of the message")
    return decode_payload(msg_type, memoryview(data)[HEADER_BYTES:])


# ---- sockets -------------------------------------------------------------------------------------

class MessageReader:
    """Reads whole messages from a connected stream socket; keeps a partial message across timeouts.

    ``read(timeout_s)`` returns the next message, or raises TransportTimeout (nothing lost: the next
    call continues), ConnectionClosed (EOF or reset; ``partial`` when inside a message) or
    ProtocolError (the stream cannot be trusted any more: close it). A wrong magic is reported as
    soon as its first differing byte arrives, without waiting for a whole header.
    """

    def __init__(self, sock: socket.socket, max_payload_bytes: int = MAX_PAYLOAD_BYTES) -> None:
        self._sock = sock
        self._max = max_payload_bytes
        self._header = bytearray(HEADER_BYTES)
        self._header_got = 0
        self._payload: bytearray | None = None
        self._payload_got = 0
        self._type: MsgType | None = None
        self.bytes_received = 0

    def _recv_into(self, view: memoryview, deadline: float | None) -> int:
        if deadline is not None:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise socket.timeout
            self._sock.settimeout(remaining)
        else:
            self._sock.settimeout(None)
        try:
            n = self._sock.recv_into(view)
        except ConnectionResetError as exc:
            raise ConnectionClosed(f"connection reset by the peer ({exc}){self._where()}",
                                   partial=self._in_message(), reset=True) from None
        if n == 0:
            if self._in_message():
                raise ConnectionClosed(f"the peer closed the connection in the middle of a message{self._where()}",
                                       partial=True)
            raise ConnectionClosed("the peer closed the connection")
        self.bytes_received += n
        return n

    def _in_message(self) -> bool:
        return self._header_got > 0

    def _where(self) -> str:
        if self._type is not None and self._payload is not None:
            return f" (after {self._payload_got} of {len(self._payload)} payload bytes of a {self._type.name})"
        return f" (after {self._header_got} of {HEADER_BYTES} header bytes)" if self._header_got else ""

    def read(self, timeout_s: float | None = None) -> Message:
        deadline = None if timeout_s is None else time.monotonic() + max(float(timeout_s), 0.0)
        try:
            while self._header_got < HEADER_BYTES:
                n = self._recv_into(memoryview(self._header)[self._header_got:], deadline)
                start, self._header_got = self._header_got, self._header_got + n
                k = min(self._header_got, len(MAGIC))
                if start < k and bytes(self._header[:k]) != MAGIC[:k]:
                    raise ProtocolError(f"bad magic: received {bytes(self._header[:self._header_got]).hex()} "
                                        f"where a message must start with {MAGIC!r}")
            if self._payload is None:
                self._type, length = decode_header(self._header, self._max)
                self._payload, self._payload_got = bytearray(length), 0
            view = memoryview(self._payload)
            while self._payload_got < len(self._payload):
                self._payload_got += self._recv_into(view[self._payload_got:], deadline)
        except socket.timeout:
            raise TransportTimeout(f"no complete message within {timeout_s:g} s{self._where()}") from None
        msg_type, payload = self._type, self._payload
        self._header_got, self._payload, self._payload_got, self._type = 0, None, 0, None
        return decode_payload(msg_type, payload)


def send_message(sock: socket.socket, msg: Message | bytes, timeout_s: float | None = None) -> int:
    """Send one message (or the bytes of an encoded one) in full; returns the bytes sent.

    ConnectionClosed when the peer is gone; TransportTimeout when it could not all be sent in time.
    """
    data = msg if isinstance(msg, (bytes, bytearray, memoryview)) else encode(msg)
    sock.settimeout(timeout_s)
    try:
        sock.sendall(data)
    except socket.timeout:
        raise TransportTimeout(f"could not send {len(data)} bytes within {timeout_s:g} s") from None
    except (BrokenPipeError, ConnectionResetError, ConnectionAbortedError) as exc:
        raise ConnectionClosed(f"the peer is gone ({exc})", reset=isinstance(exc, ConnectionResetError)) from None
    return len(data)


def parse_address(text: str, default_port: int | None = None) -> tuple[str, int]:
    """"HOST:PORT" (or "HOST" when ``default_port`` is given) -> (host, port). ValueError otherwise."""
    host, sep, port_text = str(text).strip().rpartition(":")
    if not sep:
        host, port_text = port_text, ("" if default_port is None else str(default_port))
    if not host or not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
        raise ValueError(f"expected HOST:PORT (e.g. 127.0.0.1:{DEFAULT_PORT}), got {text!r}")
    return host, int(port_text)


def _tune(sock: socket.socket) -> socket.socket:
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # RESULTs are small: no Nagle delay
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_KEEPALIVE, 1)
    return sock


def connect(address: str | tuple[str, int], timeout_s: float = 30.0, retry_s: float = 0.2) -> socket.socket:
    """A TCP connection to the harness, retrying a refused connection until ``timeout_s`` (the
    harness may not be listening yet). OSError when it cannot be made in time."""
    host, port = parse_address(address) if isinstance(address, str) else address
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            sock = socket.create_connection((host, port), timeout=max(deadline - time.monotonic(), 0.1))
            return _tune(sock)
        except (ConnectionRefusedError, socket.timeout, OSError) as exc:
            if time.monotonic() + retry_s >= deadline:
                raise OSError(f"cannot connect to {host}:{port} within {timeout_s:g} s: {exc}") from None
            time.sleep(retry_s)


def listen(address: str | tuple[str, int]) -> socket.socket:
    """A TCP socket bound to ``address`` ("HOST:PORT", port 0 = ephemeral) and listening for one client."""
    host, port = parse_address(address) if isinstance(address, str) else address
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((host, port))
        sock.listen(1)
    except OSError:
        sock.close()
        raise
    return sock


def accept(server: socket.socket, timeout_s: float | None) -> tuple[socket.socket, tuple]:
    """The next connection on a listening socket (TransportTimeout after ``timeout_s``)."""
    server.settimeout(timeout_s)
    try:
        conn, peer = server.accept()
    except socket.timeout:
        raise TransportTimeout(f"no frame client connected within {timeout_s:g} s") from None
    return _tune(conn), peer

