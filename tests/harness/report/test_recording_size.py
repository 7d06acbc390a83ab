"""The recording is at least 5x smaller per frame than the JPEG frames it replaced (issue 15's Done when):
benchmarks/recording_size.py run as docs/recording.md runs it, on real rendered demo frames (a quarter of the
resolution, 30 frames), each variant an .rrd with only the camera, bytes per frame net of the empty file."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]


def test_the_h264_recording_costs_at_least_5x_less_per_frame_than_jpeg(tmp_path):
    proc = subprocess.run([sys.executable, "benchmarks/recording_size.py", "--json", "--frames", "30",
                           "--render-scale", "0.25"], cwd=ROOT, capture_output=True, text=True, timeout=600,
                          env={**os.environ, "VO_HARNESS_CACHE": str(tmp_path / "cache")})
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["frames"] == 30 and out["h264"]["bytes_per_frame"] > 0
    assert out["ratio_jpeg_over_h264"] >= 5.0, out
