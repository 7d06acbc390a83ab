"""Frame pixels through shared memory, for a frame client on the same machine as the harness.

A raw full-resolution frame (2028x1520 RGB, 9.25 MB) takes tens of ms to push through a local TCP
socket, more than a 30 fps frame budget on a loaded host (docs/scaling.md). When the client offers
it in HELLO and its connection comes from loopback, the harness creates a POSIX shared-memory
segment holding a small ring of frame slots (:class:`FrameRing`), writes each frame's pixels into a
free slot, and the TCP FRAME carries only the slot index and a sequence number (image encoding
SHM). The client maps the segment read-only (:class:`RingReader`) and copies the slot out before its
navigator runs. A slot is written again only after the client answered its frame (RESULT PROCESSED
or DROPPED), so no navigator can see a frame overwritten under it; the sequence number in the slot,
checked before and after the copy, proves it.

Segment layout (little-endian, docs/frame_transport.md): a 64-byte segment header at offset 0
(magic ``VOSM``, u32 layout version, u32 slots, u32 reserved, u64 slot stride, u64 slot capacity,
16-byte token), slot k at ``DATA_OFFSET + k * stride``: a 64-byte slot header (u64 seq, u32 height,
u32 width, u32 channels, u32 reserved, u64 nbytes) and the pixels (row-major RGB or grey, uint8)
after it. Only the harness writes; the harness creates and unlinks the segment.
"""

from __future__ import annotations

import mmap
import os
import secrets
import struct
import sys
import threading
import time
from collections import deque
from multiprocessing import shared_memory

import numpy as np

from nav_under_test.transport.messages import ProtocolError

SEGMENT_MAGIC = b"VOSM"
LAYOUT_VERSION = 1
#: magic, layout version, slots, reserved, slot stride, slot capacity (pixel bytes), token
SEGMENT_HEADER = struct.Struct("<4sIIIQQ16s")
#: seq, height, width, channels, reserved, nbytes
SLOT_HEADER = struct.Struct("<QIIIIQ")
SLOT_HEADER_BYTES = 64
DATA_OFFSET = 4096
#: slots in a ring: one being processed, one pending at the client, one on its way, one spare
DEFAULT_SLOTS = 4
#: names of the harness's segments (``ls /dev/shm/vo_harness_*`` finds a leaked one)
NAME_PREFIX = "vo_harness_"
#: where Linux keeps POSIX shared memory (the client opens the segment there)
SHM_DIR = "/dev/shm"


def _round_up(n: int, to: int = 4096) -> int:
    return (n + to - 1) // to * to


def client_can_attach() -> bool:
    """Whether this process can map a harness's segment (Linux: POSIX shared memory in /dev/shm)."""
    return sys.platform.startswith("linux") and os.path.isdir(SHM_DIR)


class FrameRing:
    """The harness's ring: creates the segment (``create``), hands out free slots (``acquire``), writes
    frames into them (``write``), takes a slot back when its frame is answered (``release``), and
    unlinks the segment (``close``, idempotent; also run by the interpreter's resource tracker if this
    process dies without closing it). Thread-safe."""

    def __init__(self, shm: shared_memory.SharedMemory, slots: int, capacity: int, stride: int, token: bytes):
        self._shm = shm
        self.name = shm.name
        self.slots = slots
        self.capacity = capacity
        self.stride = stride
        self.token = token
        self._cond = threading.Condition()
        self._write_lock = threading.Lock()  # close() waits for a write in progress
        self._free: deque[int] = deque(range(slots))
        self._held: dict[int, int] = {}  # frame index -> slot
        self._seq = 0
        self._closed = False
        self.bytes_written = 0
        self.frames_written = 0

    @classmethod
    def create(cls, frame_bytes: int, slots: int = DEFAULT_SLOTS) -> "FrameRing":
        """A ring of ``slots`` slots of ``frame_bytes`` pixels each. OSError (the reason in words) when
        shared memory cannot be had: no /dev/shm, too little room in it, a name clash."""
        if frame_bytes <= 0 or slots <= 0:
            raise ValueError(f"frame_bytes and slots must be > 0, got {frame_bytes}, {slots}")
        stride = _round_up(SLOT_HEADER_BYTES + frame_bytes)
        size = DATA_OFFSET + slots * stride
        if sys.platform.startswith("linux"):
            if not os.path.isdir(SHM_DIR):
                raise OSError(f"no {SHM_DIR} on this machine")
            st = os.statvfs(SHM_DIR)
            if st.f_bavail * st.f_frsize < size:
                raise OSError(f"{SHM_DIR} has {st.f_bavail * st.f_frsize / 2**20:.1f} MiB free, the ring needs "
                              f"{size / 2**20:.1f} MiB ({slots} slots of {frame_bytes} bytes)")
        name = f"{NAME_PREFIX}{os.getpid()}_{secrets.token_hex(4)}"
        shm = shared_memory.SharedMemory(name=name, create=True, size=size)
        try:
            fd = getattr(shm, "_fd", -1)
            if fd >= 0 and hasattr(os, "posix_fallocate"):
                # reserve the pages now: a full tmpfs fails here (ENOSPC) instead of with SIGBUS on a write
                os.posix_fallocate(fd, 0, size)
            token = secrets.token_bytes(16)
            SEGMENT_HEADER.pack_into(shm.buf, 0, SEGMENT_MAGIC, LAYOUT_VERSION, slots, 0, stride, frame_bytes, token)
        except BaseException:
            _unlink(shm)
            raise
        return cls(shm, slots, frame_bytes, stride, token)

    def describe(self) -> dict:
        """What SESSION's config ``shm`` tells the client (docs/frame_transport.md)."""
        return {"name": self.name, "slots": self.slots, "slot_stride": self.stride, "slot_capacity": self.capacity,
                "data_offset": DATA_OFFSET, "token": self.token.hex()}

    def fits(self, image: np.ndarray) -> bool:
        return image.dtype == np.uint8 and image.nbytes <= self.capacity

    def acquire(self, frame_index: int, timeout_s: float) -> int | None:
        """A free slot for ``frame_index`` (held until ``release(frame_index)``), or None when none came
        free within ``timeout_s``."""
        deadline = time.monotonic() + max(timeout_s, 0.0)
        with self._cond:
            while not self._free:
                if self._closed:
                    return None
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return None
                self._cond.wait(remaining)
            slot = self._free.popleft()
            self._held[int(frame_index)] = slot
            return slot

    def release(self, frame_index: int) -> None:
        """The client answered ``frame_index``: its slot may be written again (no-op for a frame that
        holds none, e.g. one sent over TCP)."""
        with self._cond:
            slot = self._held.pop(int(frame_index), None)
            if slot is not None:
                self._free.append(slot)
                self._cond.notify()

    def held(self) -> list[int]:
        """The frame indices whose slots the client has not answered yet."""
        with self._cond:
            return sorted(self._held)

    def write(self, slot: int, image: np.ndarray) -> int:
        """Write ``image`` ((H, W) or (H, W, 3) uint8, at most ``capacity`` bytes) into ``slot``; its
        sequence number (unique in this ring, from 1), written last. ValueError once the ring is closed."""
        image = np.asarray(image)
        if not self.fits(image):
            raise ValueError(f"image {image.shape} {image.dtype} does not fit a slot of {self.capacity} bytes")
        height, width = image.shape[:2]
        channels = 1 if image.ndim == 2 else image.shape[2]
        base = DATA_OFFSET + slot * self.stride
        with self._write_lock:
            if self._closed:
                raise ValueError(f"shared memory {self.name} is closed")
            self._seq += 1
            seq = self._seq
            buf = self._shm.buf
            SLOT_HEADER.pack_into(buf, base, 0, height, width, channels, 0, image.nbytes)  # seq 0: being written
            dst = np.ndarray((image.nbytes,), dtype=np.uint8, buffer=buf, offset=base + SLOT_HEADER_BYTES)
            dst[:] = np.ascontiguousarray(image).reshape(-1)
            del dst
            struct.pack_into("<Q", buf, base, seq)
            self.bytes_written += image.nbytes
            self.frames_written += 1
        return seq

    def close(self) -> None:
        """Unlink the segment and unmap it (idempotent). Waiters in ``acquire`` return None."""
        with self._write_lock, self._cond:
            if self._closed:
                return
            self._closed = True
            self._cond.notify_all()
            _unlink(self._shm)


def _unlink(shm: shared_memory.SharedMemory) -> None:
    try:
        shm.unlink()
    except FileNotFoundError:
        pass
    try:
        shm.close()
    except BufferError:  # a view still exported (cannot happen here: write() drops its view); the name is gone
        pass


class RingReader:
    """The client's read-only mapping of the harness's ring, from SESSION's config ``shm``.
    ``read(slot, seq, shape)`` copies a frame out; ProtocolError when the slot does not hold that
    frame (a torn or reused slot: the harness broke the protocol). OSError when it cannot be mapped."""

    #: where the segment is opened (the harness's /dev/shm, if this process shares it)
    directory = SHM_DIR

    def __init__(self, spec: dict) -> None:
        try:
            name = str(spec["name"])
            self.slots = int(spec["slots"])
            self.stride = int(spec["slot_stride"])
            self.capacity = int(spec["slot_capacity"])
            self.data_offset = int(spec["data_offset"])
            token = bytes.fromhex(spec["token"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ProtocolError(f"SESSION: config.shm is incomplete or malformed ({type(exc).__name__}: {exc})") from None
        if "/" in name or not name:
            raise ProtocolError(f"SESSION: config.shm.name {name!r} is not a shared-memory object name")
        if not client_can_attach():
            raise OSError(f"no {SHM_DIR} here: cannot map shared memory")
        fd = os.open(os.path.join(self.directory, name), os.O_RDONLY)
        try:
            size = os.fstat(fd).st_size
            need = self.data_offset + self.slots * self.stride
            if size < need:
                raise OSError(f"segment {name} is {size} bytes, the ring described needs {need}")
            self._map = mmap.mmap(fd, size, prot=mmap.PROT_READ)
        finally:
            os.close(fd)
        magic, version, slots, _, stride, capacity, seg_token = SEGMENT_HEADER.unpack_from(self._map, 0)
        if (magic, version, slots, stride, capacity, seg_token) != (SEGMENT_MAGIC, LAYOUT_VERSION, self.slots,
                                                                     self.stride, self.capacity, token):
            self._map.close()
            raise OSError(f"segment {name} is not the ring SESSION describes (another machine's /dev/shm?)")
        self.name = name

    def read(self, slot: int, seq: int, shape: tuple[int, ...]) -> np.ndarray:
        """A private copy of the frame ``seq`` in ``slot``, of ``shape`` ((H, W) or (H, W, 3))."""
        if not 0 <= slot < self.slots:
            raise ProtocolError(f"FRAME: shared-memory slot {slot}, the ring has {self.slots}")
        base = self.data_offset + slot * self.stride
        got_seq, height, width, channels, _, nbytes = SLOT_HEADER.unpack_from(self._map, base)
        want = (shape[0], shape[1], 1 if len(shape) == 2 else shape[2])
        if got_seq != seq or (height, width, channels) != want or nbytes != height * width * channels:
            raise ProtocolError(f"FRAME: shared-memory slot {slot} holds frame seq {got_seq} {height}x{width}x{channels}, "
                                f"the message says seq {seq} {want[0]}x{want[1]}x{want[2]}")
        image = self._copy_out(base + SLOT_HEADER_BYTES, nbytes, shape)
        (after,) = struct.unpack_from("<Q", self._map, base)
        if after != seq:
            raise ProtocolError(f"FRAME: shared-memory slot {slot} was rewritten (seq {seq} -> {after}) while it was "
                                "read: the harness reused a slot before its RESULT")
        return image

    def _copy_out(self, offset: int, nbytes: int, shape: tuple[int, ...]) -> np.ndarray:
        return np.frombuffer(self._map, dtype=np.uint8, count=nbytes, offset=offset).reshape(shape).copy()

    def close(self) -> None:
        try:
            self._map.close()
        except (BufferError, ValueError):
            pass
