"""The frame cache's entry format: one uncompressed .npy a frame, read back bit for bit as delivered, the camera
codec's samples beside it, and an entry of another format (the PNG entries before it) never read as valid."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from harness.camera.video_codec import EncodedSample
from harness.core.errors import HarnessError
from harness.frames.cache import (
    CACHE_FORMAT,
    FrameCache,
    frame_file,
    read_frame,
    read_samples,
    samples_file,
    write_frame,
    write_samples,
)
from harness.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[3]


@pytest.mark.parametrize("shape", [(15, 20, 3), (15, 20)], ids=["rgb", "grey"])
def test_a_cached_frame_reads_back_bit_for_bit(tmp_path, shape):
    image = np.random.default_rng(1).integers(0, 256, size=shape, dtype=np.uint8)
    path = tmp_path / frame_file(7)
    assert path.name == "000007.npy"
    write_frame(path, image[:, ::-1])  # not contiguous: stored as the array it shows
    back = read_frame(path)
    assert back.dtype == np.uint8 and back.shape == shape
    np.testing.assert_array_equal(back, image[:, ::-1])
    assert path.stat().st_size - image.nbytes < 200  # uncompressed: a header and the bytes


def test_a_frame_that_is_not_uint8_is_refused(tmp_path):
    with pytest.raises(HarnessError):
        write_frame(tmp_path / "x.npy", np.zeros((4, 4), np.float32))
    (tmp_path / "bad.npy").write_bytes(b"\x89PNG\r\n")
    with pytest.raises(HarnessError):
        read_frame(tmp_path / "bad.npy")


def test_an_entry_of_another_format_is_not_read(tmp_path):
    cache = FrameCache(load_scenario(ROOT / "scenarios" / "demo.yaml"), tmp_path)
    cache.folder.mkdir(parents=True)
    manifest = cache.folder / "manifest.json"
    manifest.write_text(json.dumps({"frames": 5, "key": cache.key}))  # a PNG entry: no format marker
    assert cache.frames_cached() == 0
    manifest.write_text(json.dumps({"frames": 5, "key": cache.key, "format": "png"}))
    assert cache.frames_cached() == 0
    manifest.write_text(json.dumps({"frames": 5, "key": cache.key, "format": CACHE_FORMAT}))
    assert cache.frames_cached() == 5


def test_a_frames_codec_samples_read_back_bit_for_bit_and_a_truncated_file_is_refused(tmp_path):
    samples = (EncodedSample(7, b"\x00\x00\x00\x01\x67key", True), EncodedSample(5, b"", False),
               EncodedSample(6, bytes(range(256)) * 3, False))
    path = tmp_path / samples_file(7)
    assert path.name == "000007.samples"
    write_samples(path, samples)
    assert read_samples(path) == samples
    assert read_samples(tmp_path / samples_file(8)) == ()  # a frame the codec emitted nothing with
    blob = path.read_bytes()
    for cut in (5, len(blob) - 1):
        (tmp_path / "cut.samples").write_bytes(blob[:cut])
        with pytest.raises(HarnessError, match="truncated"):
            read_samples(tmp_path / "cut.samples")
