"""The frame transport's binary encoding: :func:`encode` a message to bytes, :func:`decode` it back.

Pure functions on bytes (layouts in docs/frame_transport.md). Bad bytes raise
:class:`~nav_under_test.transport.messages.ProtocolError` naming the message and field.
"""

from __future__ import annotations

import json
import struct

import numpy as np

from nav_under_test.contract.navigator import CameraCalibration, Frame, Sensors
from nav_under_test.transport.messages import (
    DEFAULT_JPEG_QUALITY,
    DISTORTION_CODES,
    HEADER,
    HEADER_BYTES,
    IMU_COLUMNS,
    MAGIC,
    MAX_INFO_BYTES,
    MAX_PAYLOAD_BYTES,
    NO_STATE,
    PROTOCOL_VERSION,
    STATE_CODES,
    Bye,
    ErrorCode,
    ErrorMessage,
    FrameMessage,
    Hello,
    ImageEncoding,
    Message,
    MsgType,
    ProtocolError,
    Ready,
    Result,
    ResultStatus,
    Session,
    ShmRef,
    _plain_json,
)

_DISTORTION_NAMES = {v: k for k, v in DISTORTION_CODES.items()}

_STATES = {v: k for k, v in STATE_CODES.items()}

#: RESULT flag bits
FLAG_ESTIMATE, FLAG_POSE, FLAG_SENT = 1, 2, 4


_TYPE_OF = {Hello: MsgType.HELLO, Session: MsgType.SESSION, Ready: MsgType.READY, FrameMessage: MsgType.FRAME,
            Result: MsgType.RESULT, Bye: MsgType.BYE, ErrorMessage: MsgType.ERROR}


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

    def remaining(self) -> int:
        return len(self._data) - self._pos

    def end(self) -> None:
        if self._pos != len(self._data):
            raise ProtocolError(f"{self._name}: {len(self._data) - self._pos} unexpected bytes after the last field "
                                f"(offset {self._pos})")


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


#: an SHM image's data: u32 slot, u64 sequence number
_SHM_REF = struct.Struct("<IQ")


def _encode_image(w: _Writer, image: np.ndarray, encoding: ImageEncoding, jpeg_quality: int,
                  shm: ShmRef | None = None) -> None:
    image = np.asarray(image)
    if image.dtype != np.uint8 or image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] not in (1, 3)):
        raise ValueError(f"frame.image must be (H, W) or (H, W, 3) uint8, got {image.shape} {image.dtype}")
    height, width = image.shape[:2]
    channels = 1 if image.ndim == 2 else image.shape[2]
    if encoding == ImageEncoding.SHM:
        if shm is None:
            raise ValueError("an SHM frame needs its shm slot and sequence number")
        data = _SHM_REF.pack(int(shm.slot), int(shm.seq))
    elif encoding == ImageEncoding.JPEG:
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


def _decode_image(r: _Reader) -> tuple[np.ndarray, ImageEncoding, ShmRef | None]:
    enc_code, channels, dtype_code, _, height, width, n = r.unpack("BBBBIII", "image header")
    encoding = r.code(ImageEncoding, enc_code, "image encoding")
    if channels not in (1, 3):
        raise ProtocolError(f"FRAME: image channels {channels}, expected 1 or 3")
    if dtype_code != 1:
        raise ProtocolError(f"FRAME: image dtype code {dtype_code}, expected 1 (uint8)")
    data = r.take(n, "image data")
    shape = (height, width) if channels == 1 else (height, width, 3)
    if encoding == ImageEncoding.SHM:
        if n != _SHM_REF.size:
            raise ProtocolError(f"FRAME: an SHM image's data is {_SHM_REF.size} bytes (slot, seq), the message says {n}")
        slot, seq = _SHM_REF.unpack(data)
        # the pixels are in the ring: a placeholder of the right shape that allocates nothing
        return np.broadcast_to(np.zeros((), np.uint8), shape), encoding, ShmRef(int(slot), int(seq))
    if encoding == ImageEncoding.RAW:
        expected = height * width * channels
        if n != expected:
            raise ProtocolError(f"FRAME: raw image of {height}x{width}x{channels} needs {expected} bytes, "
                                f"the message says {n}")
        image = np.frombuffer(data, dtype=np.uint8).reshape(shape)
        return (image if image.flags.writeable else image.copy()), encoding, None
    import cv2

    decoded = cv2.imdecode(np.frombuffer(data, dtype=np.uint8),
                           cv2.IMREAD_GRAYSCALE if channels == 1 else cv2.IMREAD_COLOR)
    if decoded is None:
        raise ProtocolError(f"FRAME: {n} bytes of JPEG image data could not be decoded")
    if channels == 3:
        decoded = cv2.cvtColor(decoded, cv2.COLOR_BGR2RGB)
    if decoded.shape != shape:
        raise ProtocolError(f"FRAME: JPEG decodes to {decoded.shape}, the message says {shape}")
    return decoded, encoding, None


def _encode_hello(w: _Writer, msg: Hello) -> None:
    if msg.image_encoding == ImageEncoding.SHM:
        raise ValueError("HELLO asks for RAW or JPEG; shared memory is offered with capabilities CAP_SHM")
    w.pack("HHBBH", msg.min_version, msg.max_version, int(msg.image_encoding), int(msg.jpeg_quality),
           int(msg.capabilities) & 0xFFFF)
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
    _encode_image(w, f.image, ImageEncoding(msg.image_encoding), msg.jpeg_quality, msg.shm)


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


def _encode_ready(w: _Writer, msg: Ready) -> None:
    w.str16(msg.navigator_name, "READY navigator_name")
    if msg.capabilities:  # optional: absent (a client that took up nothing, any older client) reads as 0
        w.pack("H", int(msg.capabilities) & 0xFFFF)


def _encode_error(w: _Writer, msg: ErrorMessage) -> None:
    w.pack("H", int(msg.code))
    w.str16(msg.text[:4000], "ERROR text")


_ENCODERS = {
    Hello: _encode_hello,
    Session: _encode_session,
    Ready: _encode_ready,
    FrameMessage: _encode_frame,
    Result: _encode_result,
    Bye: lambda w, msg: w.str16(msg.reason, "BYE reason"),
    ErrorMessage: _encode_error,
}


def _decode_hello(r: _Reader) -> Hello:
    lo, hi, enc, quality, capabilities = r.unpack("HHBBH", "HELLO versions/encoding")
    encoding = r.code(ImageEncoding, enc, "image encoding")
    if encoding == ImageEncoding.SHM:
        raise ProtocolError("HELLO: image encoding 2 (SHM) cannot be asked for; it is offered with capability "
                            "bit 0 and granted by SESSION")
    return Hello(r.str16("client_name"), lo, hi, encoding, quality or DEFAULT_JPEG_QUALITY, capabilities)


def _decode_ready(r: _Reader) -> Ready:
    name = r.str16("navigator_name")
    capabilities = r.unpack("H", "capabilities")[0] if r.remaining() else 0
    return Ready(name, capabilities)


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


def _decode_frame(r: _Reader) -> FrameMessage:
    index, t_s = r.unpack("Id", "frame index/t_s")
    (baro,) = r.unpack("d", "baro_alt_m")
    attitude = r.f64s(9, "attitude_ned_from_body").reshape(3, 3)
    (n_imu,) = r.unpack("I", "imu sample count")
    imu = r.f64s(n_imu * IMU_COLUMNS, "imu samples").reshape(n_imu, IMU_COLUMNS)
    key = r.str16("key")
    image, encoding, shm = _decode_image(r)
    return FrameMessage(Frame(index=int(index), t_s=float(t_s), image=image, key=key),
                        Sensors(baro_alt_m=float(baro), attitude_ned_from_body=attitude, imu=imu), encoding,
                        shm=shm)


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
    MsgType.READY: _decode_ready,
    MsgType.FRAME: _decode_frame,
    MsgType.RESULT: _decode_result,
    MsgType.BYE: lambda r: Bye(r.str16("reason")),
    MsgType.ERROR: lambda r: ErrorMessage(r.code(ErrorCode, r.unpack("H", "code")[0], "error code"), r.str16("text")),
}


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
