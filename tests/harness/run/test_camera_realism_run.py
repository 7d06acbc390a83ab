"""A run with the real codec and a calibration error, end to end: the navigator is told the perturbed
calibration and report.json says so beside the truth, and the recording holds the camera's own H.264
samples, byte for byte (no second encoding), live and from the frame cache (`harness run --render-workers`, a
cached re-run); from a cache entry that kept no samples the recording encodes the delivered frames itself."""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from harness.frames.cache import CachedFrameSource, read_frame
from harness.frames.source import FrameSource
from harness.report.rrd_contents import column, read_contents, video_samples
from harness.report.video import decode_samples
from harness.run.runner import run_scenario
from harness.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[3]
FRAMES = 12


def _scenario(**recording):
    return load_scenario(ROOT / "scenarios" / "demo.yaml", {
        "camera": {"render_scale": 0.15, "effects": {"compression": {"codec": "h264", "bitrate_kbps": 1500}},
                   "calibration_error": {"focal_pct": 0.5, "principal_point_px": 4.0, "seed": 2}},
        "recording": {"image_scale": 1.0, **recording}})


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("codec_run")
    run_scenario(_scenario(), out, max_frames=FRAMES, progress=False)
    return out


def test_the_report_holds_the_calibration_given_and_the_truth(run):
    report = json.loads((run / "report.json").read_text())
    given, truth = report["calibration"], report["calibration_truth"]
    assert abs(given["fx_px"] / truth["fx_px"] - 1) == pytest.approx(0.005)
    assert ((given["cx_px"] - truth["cx_px"]) ** 2 + (given["cy_px"] - truth["cy_px"]) ** 2) ** 0.5 == \
        pytest.approx(4.0 * 0.15, rel=0.02)   # 4 px at full resolution, 304 of 2028 columns
    assert given["distortion"] == truth["distortion"]       # distortion_pct 0


def test_the_recording_logs_the_cameras_own_stream(run):
    source = FrameSource(_scenario())
    try:
        own = [s.data for sim in source.frames(0, FRAMES, prefetch=False) for s in sim.encoded]
    finally:
        source.close()
    logged = [data for _, data, _ in video_samples(run / "recording.rrd")]
    assert len(own) == FRAMES and logged == own


@pytest.fixture(scope="module")
def cached_runs(tmp_path_factory):
    """The same scenario flown twice from one frame cache entry: as rendered (its samples kept), then with the
    entry's manifest saying it kept none (an entry written before the cache kept them), lossless frames and
    the ground-truth landmarks on."""
    root = tmp_path_factory.mktemp("cached_codec_run")
    cache_dir = root / "cache"
    run_scenario(_scenario(), root / "with_samples", max_frames=FRAMES, progress=False,
                 source_factory=lambda s: CachedFrameSource(s, max_frames=FRAMES, cache_dir=cache_dir))
    source = CachedFrameSource(_scenario(), max_frames=FRAMES, cache_dir=cache_dir)
    folder = source.cache.folder
    source.close()
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["samples"] is True and len(list(folder.glob("*.samples"))) == FRAMES
    del manifest["samples"]
    (folder / "manifest.json").write_text(json.dumps(manifest))
    run_scenario(_scenario(lossless_frames=2, gt_landmarks=True), root / "without_samples", max_frames=FRAMES,
                 progress=False,
                 source_factory=lambda s: CachedFrameSource(s, max_frames=FRAMES, cache_dir=cache_dir))
    return root, folder


def test_a_run_from_the_frame_cache_logs_the_cameras_own_stream(run, cached_runs):
    root, _ = cached_runs
    live = [data for _, data, _ in video_samples(run / "recording.rrd")]
    cached = video_samples(root / "with_samples" / "recording.rrd")
    assert [f for f, _, _ in cached] == list(range(FRAMES))
    assert [data for _, data, _ in cached] == live  # the camera's samples, not a second encoding


def test_a_cache_entry_without_samples_still_gives_the_recording_the_frames_as_video(cached_runs):
    root, folder = cached_runs
    rrd = root / "without_samples" / "recording.rrd"
    samples = video_samples(rrd)
    assert [f for f, _, _ in samples] == list(range(FRAMES)) and samples[0][2]  # every frame, from a keyframe
    camera = [data for _, data, _ in video_samples(root / "with_samples" / "recording.rrd")]
    assert [data for _, data, _ in samples] != camera  # encoded for the recording
    delivered = [read_frame(folder / f"{i:06d}.npy") for i in range(FRAMES)]
    decoded = decode_samples([data for _, data, _ in samples])
    assert len(decoded) == FRAMES and decoded[0].shape == delivered[0].shape
    for i, (image, seen) in enumerate(zip(decoded, delivered)):
        assert np.abs(image.astype(int) - seen).mean() < 8.0, f"frame {i} is not the frame the navigator saw"
    # the scenario's lossless switch keeps the delivered frames themselves around the largest online error
    kept = column(rrd, "/lossless/image", "EncodedImage:blob")
    assert kept
    for f, blob in kept:
        png = cv2.imdecode(np.asarray(np.ravel(blob), dtype=np.uint8), cv2.IMREAD_COLOR)
        assert np.array_equal(cv2.cvtColor(png, cv2.COLOR_BGR2RGB), delivered[f]), f"frame {f} is not lossless"


def test_the_scenarios_landmark_switch_reprojects_ground_truth_into_every_frame(cached_runs):
    root, _ = cached_runs
    c = read_contents(root / "without_samples" / "recording.rrd")
    assert c.rows[("/world/landmarks", True)] == 1
    points = column(root / "without_samples" / "recording.rrd", "/world/drone/camera/image/features/landmarks_gt",
                    "Points2D:positions")
    assert [f for f, _ in points] == list(range(FRAMES)) and all(len(p) > 0 for _, p in points)
    assert not read_contents(root / "with_samples" / "recording.rrd").entities("/world/landmarks")
