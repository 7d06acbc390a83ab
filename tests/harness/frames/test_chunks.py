"""Frames rendered in parallel on a real local Ray are the serial render's, every cached frame file (.npy)
byte for byte: in "renders" mode (auto-exposure on: renders on the workers, the camera model in order here) and in
"chunks" mode (auto-exposure off: whole chunks on the workers, joined where the camera's state matches),
with the default effects (rolling shutter, blur, noise, vignetting) and an inter-frame codec."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from harness.frames.cache import FrameCache
from harness.frames.chunks import ChunkedRender, plan_chunks, plan_mode
from harness.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[3]
FRAMES = 40


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    yield
    import ray

    ray.shutdown()


def _scenario(**effects):
    return load_scenario(ROOT / "scenarios" / "demo.yaml", {"camera": {"render_scale": 0.125, "effects": effects}})


def _hashes(folder: Path, pattern: str = "*.npy") -> dict:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.glob(pattern))}


def test_chunks_cover_the_frames_in_order():
    assert plan_chunks(40, 2) == [(0, 20), (20, 40)]
    assert plan_chunks(100, 3) == [(0, 33), (33, 67), (67, 100)]
    assert plan_chunks(5, 8) == [(0, 1), (1, 2), (2, 3), (3, 4), (4, 5)]
    for n, workers in ((1000, 7), (31, 4), (2, 16)):
        chunks = plan_chunks(n, workers)
        assert chunks[0][0] == 0 and chunks[-1][1] == n and len(chunks) <= workers
        assert all(b > a for a, b in chunks)
        assert all(b == a2 for (_, b), (a2, _) in zip(chunks, chunks[1:]))


@pytest.mark.parametrize("effects, mode", [
    ({}, "renders"),  # the defaults: auto-exposure carries its state from frame to frame
    ({"exposure": {"auto": False}, "compression": {"codec": "jpeg"},
      "timing": {"drop_probability": 0.1, "stamp_jitter_s": 0.002}}, "chunks"),
    # an H.264 stream's encoder state is not carried: the camera model codes the frames in order
    ({"exposure": {"auto": False}, "compression": {"codec": "h264"}}, "renders"),
], ids=["auto-exposure", "fixed-exposure-jpeg", "fixed-exposure-h264"])
def test_a_parallel_render_is_the_serial_render_bit_for_bit(tmp_path, effects, mode):
    scenario = _scenario(**effects)
    assert plan_mode(scenario) == mode
    serial = FrameCache(scenario, tmp_path / "serial")
    serial.ensure(FRAMES)
    parallel = FrameCache(scenario, tmp_path / "parallel")
    parallel.ensure(FRAMES, fill=ChunkedRender(scenario, 2))
    manifest = json.loads((parallel.folder / "manifest.json").read_text())
    assert manifest["mode"] == mode and manifest["workers"] == 2 and manifest["frames"] == FRAMES
    if mode == "chunks":
        starts = [c["start"] for c in manifest["chunks"]]
        assert starts == [0, 20]
    a, b = _hashes(serial.folder), _hashes(parallel.folder)
    assert len(a) == FRAMES
    assert a == b
    # a stream codec's samples are kept beside the frames (the recording logs them), the same bytes either way
    streamed = scenario.camera.effects.compression.streamed
    assert manifest["samples"] is streamed
    sa, sb = _hashes(serial.folder, "*.samples"), _hashes(parallel.folder, "*.samples")
    assert sa == sb and len(sa) == (FRAMES if streamed else 0)
    assert not list(parallel.folder.parent.glob("*.tmp-*"))  # the entry was renamed into place whole


def test_several_renders_per_frame_render_serially(tmp_path):
    scenario = _scenario(sampling={"method": "multi_render", "renders": 3})
    assert plan_mode(scenario) == "serial"
    cache = FrameCache(scenario, tmp_path)
    cache.ensure(3, fill=ChunkedRender(scenario, 2))
    assert json.loads((cache.folder / "manifest.json").read_text())["mode"] == "serial"


def test_a_realtime_run_streams_the_frames_rendered_ahead_and_says_so(tmp_path):
    """`harness run --realtime --render-workers 2`: the frames rendered on two workers into the cache, then
    streamed from it at 30 fps; the report says where they came from and judges the stalls."""
    out = tmp_path / "run"
    env = {**os.environ, "VO_HARNESS_CACHE": str(tmp_path / "cache")}
    proc = subprocess.run([sys.executable, "-m", "harness", "run", "scenarios/demo.yaml", "--out", str(out),
                           "--frames", "30", "--render-scale", "0.1", "--no-recording", "--no-progress", "--realtime",
                           "--render-workers", "2"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode in (0, 1), proc.stderr
    report = json.loads((out / "report.json").read_text())
    origin, rt = report["run"]["frames_from"], report["run"]["realtime"]
    assert origin["kind"] == "cache" and origin["manifest"]["workers"] == 2 and origin["manifest"]["frames"] == 30
    assert Path(origin["folder"]).parent == tmp_path / "cache" / "frames"
    assert rt["frames_delivered"] + rt["frames_skipped_by_harness"] == 30
    stalls = next(c for c in report["gate"]["criteria"] if c["name"] == "realtime.render_stalls")
    assert stalls["verdict"] == ("pass" if rt["render_stalls"] == 0 else "fail")
    assert report["metrics"]["realtime_render_stalls"] == rt["render_stalls"]
    md = (out / "report.md").read_text()
    assert f"| frames from | read from the frame cache, entry {origin['key']}" in md
    assert f"{rt['render_stalls']} render stalls" in md


def test_the_papers_66_km_mission_renders_in_parallel_chunks_as_it_renders_serially(tmp_path):
    """The mission the issue names, scenarios/vtol_stepped_altitude_66km.yaml (its urban grid, its
    default effects with auto-exposure, so the "renders" mode), at an eighth of the resolution: 24 frames
    on two Ray workers against a serial render, file for file."""
    scenario = load_scenario(ROOT / "scenarios" / "vtol_stepped_altitude_66km.yaml", {"camera": {"render_scale": 0.125}})
    serial = FrameCache(scenario, tmp_path / "serial")
    serial.ensure(24)
    parallel = FrameCache(scenario, tmp_path / "parallel")
    parallel.ensure(24, fill=ChunkedRender(scenario, 2))
    assert json.loads((parallel.folder / "manifest.json").read_text())["workers"] == 2
    a, b = _hashes(serial.folder), _hashes(parallel.folder)
    assert len(a) == 24 and a == b
