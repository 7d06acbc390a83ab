"""The frame transport: how frames go to a navigator on another process or machine and results come
back (docs/frame_transport.md). messages: the message types and constants; codec: their binary
encoding; channel: framing over a TCP socket, connect / listen / accept; shm: the shared-memory
ring that carries a local client's pixels; client: the frame client that runs a navigator on the
companion computer."""

from __future__ import annotations

from nav_under_test.transport.channel import (
    MessageReader,
    accept,
    connect,
    listen,
    parse_address,
    send_message,
)
from nav_under_test.transport.codec import (
    decode,
    decode_header,
    decode_payload,
    encode,
)
from nav_under_test.transport.messages import (
    CAP_SHM,
    DEFAULT_JPEG_QUALITY,
    DEFAULT_PORT,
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
    ConnectionClosed,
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
    TransportError,
    TransportTimeout,
)

__all__ = [
    "Bye", "CAP_SHM", "ConnectionClosed", "DEFAULT_JPEG_QUALITY", "DEFAULT_PORT", "DISTORTION_CODES", "ErrorCode",
    "ErrorMessage", "FrameMessage", "HEADER", "HEADER_BYTES", "Hello", "IMU_COLUMNS", "ImageEncoding",
    "MAGIC", "MAX_INFO_BYTES", "MAX_PAYLOAD_BYTES", "Message", "MsgType", "NO_STATE", "PROTOCOL_VERSION",
    "ProtocolError", "Ready", "Result", "ResultStatus", "STATE_CODES", "Session", "ShmRef", "TransportError",
    "TransportTimeout", "decode", "decode_header", "decode_payload", "encode", "MessageReader", "accept",
    "connect", "listen", "parse_address", "send_message",
]
