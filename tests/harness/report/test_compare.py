"""Two real short runs of the demo (seeds 1 and 2, a tenth of the resolution) compared as an engineer would after
a CI job failed: `harness compare A B`, `harness run --baseline A` with a criterion relative to the baseline, the
joint recording read back with rerun's API, report.html opened offline, `harness open` at a bookmark."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import pytest

from harness.report.rrd_contents import read_contents, text_rows, video_samples

ROOT = Path(__file__).resolve().parents[3]
FRAMES = 45


def _run(out: Path, seed: int, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "harness", "run", "scenarios/demo.yaml", "--out", str(out), "--frames",
                           str(FRAMES), "--render-scale", "0.2", "--seed", str(seed), "--no-progress", *extra],
                          cwd=ROOT, capture_output=True, text=True, timeout=900)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("compare")
    gate = root / "relative.yaml"
    gate.write_text("name: no_worse\ncriteria:\n  - ate_rmse_m <= baseline + 1000%\n  - rot_rmse_deg <= baseline - 100%\n")
    a = _run(root / "a", 1)
    b = _run(root / "b", 2, "--baseline", str(root / "a"), "--gate", str(gate))
    assert "Traceback" not in a.stderr + b.stderr, a.stderr + b.stderr
    return root, a, b


def test_compare_writes_the_table_the_plot_and_the_joint_recording(runs):
    root, _, _ = runs
    proc = subprocess.run([sys.executable, "-m", "harness", "compare", str(root / "a"), str(root / "b"), "--out",
                           str(root / "cmp"), "--threshold", "0.5"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert f"rerun {root / 'cmp'}/comparison.rrd" in proc.stdout
    c = json.loads((root / "cmp" / "comparison.json").read_text())
    assert c["schema"] == "vo-harness.compare/1"
    assert {"path": "seed", "a": 1, "b": 2} in c["scenario_diff"] and c["seed_diff"] == [1, 2]
    rows = {m["name"]: m for m in c["metrics"]}
    ate = rows["ate_rmse_m"]
    assert ate["change"] == pytest.approx(ate["b"] - ate["a"]) and ate["sense"] == "lower"
    assert ate["verdict"] == ("worse" if ate["change"] > 0 else "better")
    assert rows["coverage"]["sense"] == "higher"
    d = c["divergence"]
    assert d["threshold_m"] == 0.5 and d["frames"] > FRAMES // 2
    if d["frame"] is not None:
        assert d["distance_m"] > 0.5
    md = (root / "cmp" / "comparison.md").read_text()
    assert "| `ate_rmse_m` |" in md and "![position error over time](error_over_time.png)" in md
    assert (root / "cmp" / "error_over_time.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    joint = read_contents(root / "cmp" / "comparison.rrd")
    assert joint.n_recordings == 1 and joint.n_blueprints == 1
    a_rows = read_contents(root / "a" / "recording.rrd").rows
    for prefix, run in (("/a", "a"), ("/b", "b")):
        assert joint.rows[(f"{prefix}/world/drone/camera/image", False)] == FRAMES
        assert len(video_samples(root / "cmp" / "comparison.rrd", f"{prefix}/world/drone/camera/image")) == FRAMES
        assert joint.rows[(f"/compare/position_m/{run}", False)] > FRAMES // 2
    assert joint.rows[("/a/world/gt/trajectory", True)] == a_rows[("/world/gt/trajectory", True)] == 1
    assert {"/a/world", "/b/world"} <= joint.view_origins("3D")
    assert "/compare/position_m" in joint.view_origins("TimeSeries")
    assert any("largest error" in t for _, _, t in text_rows(root / "cmp" / "comparison.rrd", "/compare/log"))


def test_run_with_a_baseline_compares_and_gates_against_it(runs):
    root, _, b = runs
    report = json.loads((root / "b" / "report.json").read_text())
    base = report["baseline"]
    assert base["baseline_dir"] == str(root / "a") and base["comparison_dir"] == "baseline"
    assert (root / "b" / "baseline" / "comparison.rrd").is_file()
    assert {m["name"] for m in base["metrics"]} >= {"ate_rmse_m", "coverage"}
    crit = {c["name"]: c for c in report["gate"]["criteria"]}
    a_metrics = json.loads((root / "a" / "report.json").read_text())["metrics"]
    loose, impossible = crit["ate_rmse_m <= baseline + 1000%"], crit["rot_rmse_deg <= baseline - 100%"]
    assert loose["verdict"] == "pass" and loose["threshold"] == pytest.approx(11 * a_metrics["ate_rmse_m"])
    assert impossible["verdict"] == "fail" and impossible["threshold"] == pytest.approx(0.0, abs=1e-12)
    assert b.returncode == 1 and "rot_rmse_deg <= baseline - 100%" in b.stdout
    md = (root / "b" / "report.md").read_text()
    assert f"## Against the baseline `{root / 'a'}`" in md


class _Page(HTMLParser):
    def __init__(self):
        super().__init__()
        self.refs, self.tags, self.images = [], [], 0

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        for name, value in attrs:
            if name in ("src", "href") and value:
                self.refs.append(value)
                self.images += tag == "img" and value.startswith("data:image/png;base64,")


def test_report_html_is_self_contained_and_lists_the_bookmarks(runs):
    root, _, _ = runs
    page = _Page()
    text = (root / "b" / "report.html").read_text()
    page.feed(text)
    assert "script" not in page.tags and "link" not in page.tags
    remote = [r for r in page.refs if r.startswith(("http:", "https:", "//"))]
    assert remote == [], "report.html must open offline"
    plots = json.loads((root / "b" / "report.json").read_text())["outputs"]["plots"]
    assert page.images >= len(plots) + 1  # every plot and the baseline's error plot, inlined
    assert all(r.startswith(("data:", "recording.rrd#when=frame@")) or (root / "b" / r).exists() for r in page.refs)
    marks = json.loads((root / "b" / "report.json").read_text())["bookmarks"]
    assert marks and all(f"recording.rrd#when=frame@{m['frame']}" in text for m in marks)
    assert f"harness open {root / 'b'} --bookmark 1" in text
    assert "mavlink." in text and "Against the baseline" in text


def test_harness_open_puts_the_viewer_at_a_bookmark(runs):
    if not list(Path("/usr/share/vulkan/icd.d").glob("lvp_icd*.json")):
        pytest.skip("rerun's viewer needs a Vulkan driver (Debian: mesa-vulkan-drivers, the CPU lavapipe)")
    from harness.cli.open import bookmark_frame
    from harness.report.viewer import open_at

    root, _, _ = runs
    frame, label = bookmark_frame(root / "b" / "report.json", "worst_error")
    client = open_at(root / "b" / "recording.rrd", frame, headless=True, wait_s=0.5)
    try:
        state = client.get_state().recordings[0]
        assert (state.current_timeline, state.current_time) == ("frame", frame)
    finally:
        client.quit()
    with pytest.raises(Exception, match="no bookmark 99"):
        bookmark_frame(root / "b" / "report.json", "99")


def test_the_docs_screenshot_script_shoots_the_recording_in_the_real_viewer(runs, tmp_path):
    # scripts/recording_screenshots.py as docs/recording.md runs it: Xvfb for --screenshot-to, the headless
    # viewer at the bookmark; skipped where its Debian packages are missing (the script would install them)
    import shutil

    if not (shutil.which("xvfb-run") and shutil.which("ffmpeg") and
            Path("/usr/share/vulkan/icd.d/lvp_icd.x86_64.json").exists()):
        pytest.skip("needs xvfb, ffmpeg and mesa-vulkan-drivers (docs/recording.md, Screenshots)")
    import cv2

    root, _, _ = runs
    proc = subprocess.run([sys.executable, "scripts/recording_screenshots.py", str(root / "b"), "--out",
                           str(tmp_path / "shots"), "--settle-s", "4"], cwd=ROOT, capture_output=True, text=True,
                          timeout=400)
    assert proc.returncode == 0, proc.stderr[-2000:]
    shown = json.loads(proc.stdout)
    worst = next(b for b in json.loads((root / "b" / "report.json").read_text())["bookmarks"]
                 if b["kind"] == "worst_error")
    assert shown["frame"] == shown["viewer_time"] == worst["frame"]
    names = {Path(f).name for f in shown["files"]}
    # the whole window as it opens, and every shot docs/recording.md shows (the comparison's aside): a view
    # renamed or gone would leave the docs' screenshot stale
    shown_in_docs = set(re.findall(r"images/recording/([a-z0-9_]+\.png)", (ROOT / "docs" / "recording.md").read_text()))
    assert "overview.png" in names and shown_in_docs - {"compare.png"} <= names, shown_in_docs - names
    for f in shown["files"]:
        image = cv2.imread(f)
        assert image is not None and image.shape[1] > 100 and image.std() > 5.0, f"{f} is blank"


def test_compare_refuses_a_folder_that_is_not_a_run(runs, tmp_path):
    root, _, _ = runs
    proc = subprocess.run([sys.executable, "-m", "harness", "compare", str(tmp_path), str(root / "b")], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stderr.strip() == \
        f"harness: error: {tmp_path / 'report.json'}: no such file (is {tmp_path} a folder `harness run` wrote?)"
