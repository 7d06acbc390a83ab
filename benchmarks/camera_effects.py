"""Cost of each camera effect per frame at the mode's resolution (2028x1520 by default), printed as JSON.

Each configuration turns on one effect over the ideal camera (plus the default set, and the default
set without reprojection, i.e. with multi-render), captures frames of a synthetic textured scene
moving like a nadir camera at 25 m/s, 120 m AGL, and reports the median wall time of
CameraModel.capture_stream minus the time spent in render_at (the renderer's cost is not the camera's);
the H.264 / H.265 rows (encode and decode of every frame) add the coded kB per frame and the codec's delay.

``--stages`` adds, for the default set (reprojection), wall and CPU ms per frame of each stage of the
camera model (the functions STAGES names, wrapped with timers; a name the code does not have is left
out, so that the same script measures an older tree copied beside it).

    .venv/bin/python benchmarks/camera_effects.py --json [--scale 1.0] [--frames 8] [--stages]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time

import cv2
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from harness.camera import CameraModel, CameraSection  # noqa: E402

IDEAL = {"distortion": {"enabled": False}, "rolling_shutter": {"enabled": False}, "motion_blur": {"enabled": False},
         "exposure": {"auto": False}, "noise": {"enabled": False}, "vignetting": {"enabled": False}}

CONFIGS = {
    "ideal": {},
    "distortion": {"distortion": {"enabled": True}},
    "rolling_shutter": {"rolling_shutter": {"enabled": True}},
    "motion_blur_2ms": {"motion_blur": {"enabled": True}, "exposure": {"exposure_s": 0.002}},
    "motion_blur_8ms": {"motion_blur": {"enabled": True}, "exposure": {"exposure_s": 0.008}},
    "noise_bayer": {"noise": {"enabled": True}},
    "noise_rgb_no_bayer": {"noise": {"enabled": True, "bayer": False}},
    "noise_fresh_draws": {"noise": {"enabled": True, "sampling": "fresh"}},
    "vignetting": {"vignetting": {"enabled": True}},
    "auto_exposure": {"exposure": {"auto": True}},
    "jpeg_q90": {"compression": {"codec": "jpeg", "quality": 90}},
    # the real encoders (libx264 / libx265, encode + decode of every frame, one thread: deterministic bits)
    "h264_crf23_superfast": {"compression": {"codec": "h264"}},
    "h264_crf23_ultrafast": {"compression": {"codec": "h264", "preset": "ultrafast"}},
    "h264_8mbps_superfast": {"compression": {"codec": "h264", "bitrate_kbps": 8000}},
    "h264_crf23_2_threads": {"compression": {"codec": "h264", "threads": 2}},
    "h264_bframes2_lookahead": {"compression": {"codec": "h264", "bframes": 2, "tune": "none"}},
    "h265_crf28_ultrafast": {"compression": {"codec": "h265", "crf": 28, "preset": "ultrafast"}},
}
SPEED_MPS, AGL_M = 25.0, 120.0

#: (module or class path, function, stage) timed by --stages; nested stages are also in their parent's
#: time (the bracketed ones are totals). Old names (_planes, lattice_maps, remap_mosaic) stay so that
#: the script measures the code before the plane strip too.
STAGES = (
    ("harness.camera.model:CameraModel", "_predicted_mean", "auto-exposure converge (frame 0 only)"),
    ("harness.camera.shutter:Reprojector", "grid_inverse_depth", "grid inverse depth"),
    ("harness.camera.shutter:Reprojector", "grid_maps", "grid poses -> canvas maps"),
    ("harness.camera.model:CameraModel", "_planes", "colour planes (4 lattices)"),
    ("harness.camera.model:CameraModel", "_strip_planes", "colour planes (plane strip)"),
    ("harness.camera.shutter:Reprojector", "lattice_maps", "full-size maps (4 lattices)"),
    ("harness.camera.shutter:Reprojector", "full_map", "full-size maps"),
    ("harness.camera.effects", "remap_mosaic", "remap -> mosaic (4 lattices)"),
    ("harness.camera.effects:PlaneStrip", "mosaic", "remap -> mosaic (plane strip)"),
    ("harness.camera.effects", "linearise", "linearise (sRGB LUT)"),
    ("harness.camera.model:CameraModel", "_reprojected", "[geometry total: reprojection, blur]"),
    ("harness.camera.effects:NoisePool", "draw", "noise draw"),
    ("harness.camera.effects:SensorNoise", "expose", "shot + read noise, ADC"),
    ("harness.camera.effects", "normalised_mean", "auto-exposure meter"),
    ("harness.camera.effects", "apply_isp", "ISP table (12-bit -> sRGB)"),
    ("harness.camera.effects", "demosaic", "demosaic"),
    ("harness.camera.model:CameraModel", "_sensor", "[sensor total: vignetting, noise, ADC, ISP]"),
)


def _stage_timers() -> tuple[dict, callable]:
    """Wrap STAGES with wall / CPU timers: (totals by stage: [wall s, cpu s, calls], undo)."""
    import functools
    import importlib

    totals: dict = {}
    undo = []
    for target, name, label in STAGES:
        module_name, _, attr = target.partition(":")
        owner = importlib.import_module(module_name)
        if attr:
            owner = getattr(owner, attr, None)
        f = getattr(owner, name, None) if owner is not None else None
        if f is None:
            continue

        def timed(*args, _f=f, _label=label, **kwargs):
            w, c = time.perf_counter(), time.process_time()
            try:
                return _f(*args, **kwargs)
            finally:
                r = totals.setdefault(_label, [0.0, 0.0, 0])
                r[0] += time.perf_counter() - w
                r[1] += time.process_time() - c
                r[2] += 1

        setattr(owner, name, functools.wraps(f)(timed))
        undo.append((owner, name, f))
    return totals, lambda: [setattr(o, n, f) for o, n, f in undo]


def stages(scale: float, frames: int) -> dict:
    """Wall and CPU ms per frame of each stage, default effects with reprojection, frames 2.. (the
    first two, one-time setup and AE convergence, are left out)."""
    totals, undo = _stage_timers()
    try:
        camera = CameraModel(CameraSection.model_validate({"render_scale": scale}), seed=0)
        render_at, _, poses, spent = _scene(camera)
        wall = cpu = 0.0
        for i in range(frames + 2):
            if i == 2:
                totals.clear()
            spent["s"] = 0.0
            t, c = time.perf_counter(), time.process_time()
            camera.capture_stream(i, i / 30.0, render_at, poses)
            if i >= 2:
                wall += time.perf_counter() - t - spent["s"]
                cpu += time.process_time() - c - spent["s"]
    finally:
        undo()
    out = {label: {"wall_ms": round(r[0] / frames * 1e3, 2), "cpu_ms": round(r[1] / frames * 1e3, 2),
                   "calls_per_frame": round(r[2] / frames, 2)} for label, r in totals.items()}
    out["capture minus render_at"] = {"wall_ms": round(wall / frames * 1e3, 2), "cpu_ms": round(cpu / frames * 1e3, 2)}
    return out


def _merge(base: dict, top: dict) -> dict:
    out = {k: dict(v) for k, v in base.items()}
    for key, value in top.items():
        out[key] = {**out.get(key, {}), **value}
    return out


def _scene(camera: CameraModel):
    """A render_at that pans a 1.5x canvas-size texture like ground seen from AGL_M at SPEED_MPS."""
    w, h, fx, *_ = camera.render_canvas()
    rng = np.random.default_rng(0)
    base = (rng.random((h // 8 + 1, (3 * w) // 16 + 1, 3)) * 255).astype(np.uint8)
    texture = cv2.resize(base, ((3 * w) // 2, h), interpolation=cv2.INTER_CUBIC)
    texture = cv2.addWeighted(texture, 0.7, (rng.random(texture.shape) * 255).astype(np.uint8), 0.3, 0)
    px_per_s = SPEED_MPS * fx / AGL_M
    spent = {"s": 0.0, "calls": 0}

    def render_at(t):
        t0 = time.perf_counter()
        x = int(round(t * px_per_s)) % (w // 2)
        rgb = np.ascontiguousarray(texture[:, x:x + w])
        depth = np.full((h, w), AGL_M, np.float32)
        spent["s"] += time.perf_counter() - t0
        spent["calls"] += 1
        return rgb, depth

    def rgb_only(t):
        return render_at(t)[0]

    def poses(ts):
        ts = np.atleast_1d(ts)
        out = np.tile(np.eye(4), (len(ts), 1, 1))
        out[:, 0, 3] = -ts * SPEED_MPS   # the texture moves to +x in the image: the camera moves to -x
        return out

    return render_at, rgb_only, poses, spent


def bench(name: str, effects: dict, scale: float, frames: int, with_depth: bool = True) -> dict:
    section = CameraSection.model_validate({"render_scale": scale, "effects": effects})
    t0 = time.perf_counter()
    camera = CameraModel(section, seed=0)
    w, h, *_ = camera.render_canvas()
    render_at, rgb_only, poses, spent = _scene(camera)
    times, cpu, samples, coded_bytes = [], [], [], []
    for i in range(frames + 2):
        spent["s"] = 0.0
        spent["calls"] = 0
        t, c = time.perf_counter(), time.process_time()
        if with_depth:
            out = camera.capture_stream(i, i / 30.0, render_at, poses)
        else:
            out = camera.capture_stream(i, i / 30.0, rgb_only)
        elapsed = time.perf_counter() - t - spent["s"]
        cpu_s = time.process_time() - c - spent["s"]
        if i == 0:
            setup_ms = (time.perf_counter() - t0 - spent["s"]) * 1e3
        if i >= 2:
            times.append(elapsed * 1e3)
            cpu.append(cpu_s * 1e3)
            samples.append(camera.last_capture["time_samples"])
            coded_bytes.append(sum(len(x.data) for d in out for x in d.samples))
    camera.flush_stream()
    codec = {"kB_per_frame": round(statistics.mean(coded_bytes) / 1e3, 1),
             "codec_delay_frames": camera.codec_delay_frames} if section.effects.compression.streamed else {}
    return {"name": name, "ms_min": round(min(times), 2), "ms_median": round(statistics.median(times), 2),
            "cpu_ms_median": round(statistics.median(cpu), 2), "renders_per_frame": spent["calls"],
            "time_samples": int(statistics.median(samples)), "first_frame_setup_ms": round(setup_ms, 1),
            "canvas": [w, h], "image": [camera.width_px, camera.height_px], **codec}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print JSON (the default output is a table)")
    parser.add_argument("--scale", type=float, default=1.0, help="render_scale (1.0: 2028x1520)")
    parser.add_argument("--frames", type=int, default=8, help="timed frames per configuration")
    parser.add_argument("--configs", help="comma-separated configuration names (default: all; 'ideal' is "
                                          "always measured, as the baseline)")
    parser.add_argument("--stages", action="store_true", help="also time each stage of the default set")
    args = parser.parse_args(argv)
    wanted = None if not args.configs else {"ideal", *args.configs.split(",")}
    results = []
    for name, overlay in CONFIGS.items():
        if wanted is None or name in wanted:
            results.append(bench(name, _merge(IDEAL, overlay), args.scale, args.frames))
    if wanted is None or "default_effects_reproject" in wanted:
        results.append(bench("default_effects_reproject", {}, args.scale, args.frames))
    if wanted is None or "default_effects_multi_render_3" in wanted:
        results.append(bench("default_effects_multi_render_3", {}, args.scale, args.frames, with_depth=False))
    baseline = results[0]["ms_min"]
    for r in results:
        r["ms_over_ideal"] = round(r["ms_min"] - baseline, 2)
    out = {"benchmark": "camera_effects", "mode": "2028x1520", "render_scale": args.scale,
           "frames": args.frames, "scene": f"synthetic texture, {SPEED_MPS} m/s at {AGL_M} m AGL",
           "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "opencv": cv2.__version__,
                       "numpy": np.__version__, "load_avg_1min": round(os.getloadavg()[0], 2)},
           "note": ("wall ms exclude render_at (min and median over the frames; the min is the cost on an "
                    "unloaded machine, the median includes other processes' load); cpu_ms counts every thread; "
                    "multi-render also multiplies the renderer's own cost by renders_per_frame"),
           "results": results}
    if args.stages:
        out["stages_default_effects_reproject"] = stages(args.scale, args.frames)
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(f"{'configuration':34s} {'min ms':>8s} {'median':>8s} {'cpu ms':>8s} {'renders':>8s} {'samples':>8s}")
        for r in results:
            print(f"{r['name']:34s} {r['ms_min']:8.1f} {r['ms_median']:8.1f} {r['cpu_ms_median']:8.1f} "
                  f"{r['renders_per_frame']:8d} {r['time_samples']:8d}")
        for label, r in out.get("stages_default_effects_reproject", {}).items():
            print(f"  {label:44s} wall {r['wall_ms']:7.2f} ms  cpu {r['cpu_ms']:7.2f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
