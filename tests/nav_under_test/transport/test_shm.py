"""The shared-memory ring of the frame transport (nav_under_test/transport/shm.py), on real POSIX
shared memory: frames bit for bit, slots held until released, a rewritten slot detected, a ring that
is not the one described refused, the segment gone after close; the SHM encoding's bytes."""

from __future__ import annotations

import errno
import os
import threading
import time

import numpy as np
import pytest

from nav_under_test import transport as ft
from nav_under_test.contract.navigator import Frame, Sensors
from nav_under_test.transport import shm

pytestmark = pytest.mark.skipif(not shm.client_can_attach(), reason="needs POSIX shared memory in /dev/shm")


def _image(seed: int, shape=(480, 640, 3)) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, shape, dtype=np.uint8)


@pytest.fixture
def ring():
    r = shm.FrameRing.create(480 * 640 * 3, slots=3)
    yield r
    r.close()


def test_frames_round_trip_bit_for_bit_and_the_segment_is_unlinked(ring):
    path = os.path.join(shm.SHM_DIR, ring.name)
    assert ring.name.startswith(shm.NAME_PREFIX) and os.path.exists(path)
    assert os.path.getsize(path) == shm.DATA_OFFSET + 3 * ring.stride and ring.stride % 4096 == 0
    reader = shm.RingReader(ring.describe())
    try:
        seqs = set()
        for i, shape in enumerate([(480, 640, 3), (480, 640), (100, 50, 3), (480, 640, 3)]):
            image = _image(i, shape)
            slot = ring.acquire(i, 0.0)
            seq = ring.write(slot, image)
            seqs.add(seq)
            got = reader.read(slot, seq, shape)
            assert got.shape == shape and np.array_equal(got, image) and got.flags.writeable
            ring.release(i)
        assert len(seqs) == 4 and ring.frames_written == 4
    finally:
        reader.close()
    ring.close()
    assert not os.path.exists(path)
    ring.close()  # idempotent
    with pytest.raises(ValueError, match="closed"):
        ring.write(0, _image(0))


def test_a_slot_is_not_handed_out_again_until_its_frame_is_released(ring):
    slots = [ring.acquire(i, 0.0) for i in range(3)]
    assert sorted(slots) == [0, 1, 2] and ring.held() == [0, 1, 2]
    t0 = time.monotonic()
    assert ring.acquire(3, 0.2) is None and time.monotonic() - t0 >= 0.19  # all held: none within the timeout
    got = {}
    waiter = threading.Thread(target=lambda: got.update(slot=ring.acquire(3, 5.0), at=time.monotonic()))
    waiter.start()
    time.sleep(0.2)
    assert waiter.is_alive()  # still waiting
    released_at = time.monotonic()
    ring.release(1)  # frame 1 answered: its slot is the one handed out
    waiter.join(5.0)
    assert got["slot"] == slots[1] and got["at"] >= released_at and ring.held() == [0, 2, 3]
    ring.release(99)  # a frame that holds no slot (sent over TCP): nothing happens
    assert ring.held() == [0, 2, 3]


def test_a_rewritten_or_wrong_slot_is_a_protocol_error(ring):
    reader = shm.RingReader(ring.describe())
    try:
        slot = ring.acquire(0, 0.0)
        seq = ring.write(slot, _image(1))
        newer = ring.write(slot, _image(2))  # what a harness reusing an unanswered slot would do
        with pytest.raises(ft.ProtocolError, match=f"holds frame seq {newer}.*says seq {seq}"):
            reader.read(slot, seq, (480, 640, 3))
        with pytest.raises(ft.ProtocolError, match="480x640x3.*480x640x1"):
            reader.read(slot, newer, (480, 640))
        with pytest.raises(ft.ProtocolError, match="slot 3, the ring has 3"):
            reader.read(3, newer, (480, 640, 3))
    finally:
        reader.close()


def test_a_slot_rewritten_during_the_copy_is_detected(ring, monkeypatch):
    reader = shm.RingReader(ring.describe())
    slot = ring.acquire(0, 0.0)
    seq = ring.write(slot, _image(1))
    real_copy = reader._copy_out

    def copy_while_the_harness_writes(*args):
        out = real_copy(*args)
        ring.write(slot, _image(2))  # a write racing the client's copy
        return out

    monkeypatch.setattr(reader, "_copy_out", copy_while_the_harness_writes)
    try:
        with pytest.raises(ft.ProtocolError, match=f"rewritten \\(seq {seq} -> {seq + 1}\\) while it was read"):
            reader.read(slot, seq, (480, 640, 3))
    finally:
        reader.close()


def test_a_reader_refuses_a_ring_that_is_not_the_one_described(ring):
    spec = ring.describe()
    with pytest.raises(OSError, match="not the ring SESSION describes"):
        shm.RingReader({**spec, "token": "00" * 16})
    with pytest.raises(OSError):
        shm.RingReader({**spec, "name": "vo_harness_no_such_segment"})
    with pytest.raises(ft.ProtocolError, match="incomplete"):
        shm.RingReader({"name": ring.name})
    with pytest.raises(ft.ProtocolError, match="not a shared-memory object name"):
        shm.RingReader({**spec, "name": "../etc/passwd"})


def test_no_room_is_an_os_error_and_leaves_no_segment(monkeypatch):
    before = set(os.listdir(shm.SHM_DIR))

    def no_space(fd, offset, length):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(shm.os, "posix_fallocate", no_space)
    with pytest.raises(OSError, match="No space left"):
        shm.FrameRing.create(1000)
    monkeypatch.undo()
    assert set(os.listdir(shm.SHM_DIR)) - before == set()
    with pytest.raises(OSError, match="MiB free, the ring needs"):
        shm.FrameRing.create(1 << 50)  # more than any /dev/shm holds: refused before creating anything


def test_shm_frame_encoding_and_the_capability_fields():
    image = _image(3, (24, 32, 3))
    msg = ft.FrameMessage(Frame(5, 0.5, image, "000005.png"), Sensors(40.0, np.eye(3)), ft.ImageEncoding.SHM,
                          shm=ft.ShmRef(2, 77))
    data = ft.encode(msg)
    assert len(data) < 200  # the pixels are not in it
    back = ft.decode(data)
    assert back.image_encoding == ft.ImageEncoding.SHM and back.shm == ft.ShmRef(2, 77)
    assert back.frame.image.shape == (24, 32, 3) and back.frame.image.strides == (0, 0, 0)  # a placeholder
    with pytest.raises(ValueError, match="needs its shm slot"):
        ft.encode(ft.FrameMessage(msg.frame, msg.sensors, ft.ImageEncoding.SHM))
    # HELLO offers shared memory with a capability bit; asking for encoding 2 is refused both ways
    assert ft.decode(ft.encode(ft.Hello("c", capabilities=ft.CAP_SHM))).capabilities == ft.CAP_SHM
    with pytest.raises(ValueError, match="CAP_SHM"):
        ft.encode(ft.Hello("c", image_encoding=ft.ImageEncoding.SHM))
    hello = bytearray(ft.encode(ft.Hello("c")))
    hello[ft.HEADER_BYTES + 4] = 2
    with pytest.raises(ft.ProtocolError, match="cannot be asked for"):
        ft.decode(bytes(hello))
    # READY's capabilities are optional: an older client's READY is the name alone
    assert ft.encode(ft.Ready("nav")) == ft.encode(ft.Ready("nav", 0))
    assert ft.decode(ft.encode(ft.Ready("nav", ft.CAP_SHM))) == ft.Ready("nav", ft.CAP_SHM)
    assert ft.decode(ft.encode(ft.Ready("nav"))) == ft.Ready("nav", 0)
