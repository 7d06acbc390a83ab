"""One scenario's frames rendered in parallel on Ray workers into the frame cache, bit for bit the frames a
serial render gives.

Rendering an open-loop flight is a function of the frame index except for what the camera carries from
frame to frame (harness.camera.model.CarriedState): auto-exposure's setting, which each frame's metering
moves a fraction of the way towards its target, and an H.264 / H.265 stream's encoder and decoder
(reference frames, rate control). Everything else is per frame: the pose (the trajectory
at the exposure's time), the tiles (chosen by the view; the renderer waits for a tile it lacks), the
noise (drawn from the seed and the frame index), rolling shutter and blur (poses within the frame's own
readout and exposure), timing faults (drawn for the whole schedule from the seed). So (``plan_mode``):

- "chunks", when auto-exposure is off (or there is no radiometry) and no stream codec codes the frames:
  contiguous chunks [start, stop), each rendered and captured whole by one worker. Each chunk reports the camera state it started from and the one it
  left; they are joined in order and every join is checked to be exact (every bit), so by induction every
  frame is the serial render's.
- "renders", when auto-exposure is on or a stream codec (h264 / h265) codes the frames: their state
  cannot be rebuilt mid-stream (an encoder's state is not carried at all). A warm-up (start a few lag
  times early, drop those frames) brings the setting within about 1e-8 of the serial one but never to the
  same bits: the meter reads a quantised image, so a difference that small still flips a few pixels'
  rounding and is fed again every frame (measured: 2.7e-9 relative after 24 frames of a 0.02 s lag). So
  the workers make only the renders (OpenGL, tiles: the bulk of a frame), frame i on worker i mod N, each
  in its own order, streamed back (a few frames ahead per worker); the camera model captures them here in
  order, through the same code as the frame source's own render thread (FrameSource.frames(renders=)).
  The camera model is then the serial part (docs/scaling.md).
- "serial", when the camera needs several renders per frame (sampling.method "multi_render"): rendered
  here, in order.

Chunk workers render without the frame source's render/camera pipelining threads (prefetch off): each is
a process on a core of its own, and the camera's state is read between frames. The frames (.npy) go into the
cache entry's temporary folder, which FrameCache.ensure renames into place once every frame is written,
under the entry's lock: on a cluster the cache folder must be one every node can write
($VO_HARNESS_CACHE on a shared file system). tests/harness/frames/test_chunks.py hashes every frame file of a
serial and of a parallel render, in both modes.
"""

from __future__ import annotations

import time
from pathlib import Path

from harness.core.ray_session import ray_session
from harness.frames.cache import CachedFrameSource, FrameCache, write_delivered
from harness.frames.source import FrameSource
from harness.scenario import Scenario, allow_plugins

#: seconds between looks at how many frames the chunks have written (the progress bar)
POLL_S = 0.5
#: renders a worker makes ahead of the camera model ("renders" mode; each a canvas's RGB and depth)
RENDERS_AHEAD = 4


def plan_mode(scenario: Scenario) -> str:
    """How the frames are split over workers: "chunks", "renders" or "serial" (module docstring)."""
    e = scenario.camera.effects
    moving = e.rolling_shutter.enabled or e.motion_blur.enabled
    if moving and e.sampling.method == "multi_render":
        return "serial"
    return "renders" if (e.exposure.auto and e.radiometric) or e.compression.streamed else "chunks"


def plan_chunks(n_frames: int, workers: int) -> list[tuple[int, int]]:
    """[start, stop) of at most ``workers`` chunks covering 0 .. n_frames - 1 in order, as even as can be."""
    bounds = sorted({0, n_frames, *(min(n_frames, round(k * n_frames / workers)) for k in range(1, workers))})
    return [(a, b) for a, b in zip(bounds, bounds[1:]) if b > a]


def render_chunk(payload: dict, start: int, stop: int) -> dict:
    """Render and capture frames start .. stop - 1 of payload["scenario"] into payload["folder"] (a Ray
    task, "chunks" mode; payload["plugins"]: the modules whose terrain kinds it may name). {"start",
    "stop", "entering": the camera's CarriedState it started ``start`` from, "end": the one after
    stop - 1, "render_s"}."""
    allow_plugins(payload["plugins"])
    scenario = payload["scenario"]
    folder = Path(payload["folder"])
    t0 = time.perf_counter()
    source = FrameSource(scenario)
    try:
        source.camera.resume(start)
        entering = source.camera.carried_state()
        for sim in source.frames(start, stop, prefetch=False):
            write_delivered(folder, sim)
        end = source.camera.carried_state()
    finally:
        source.close()
    return {"start": start, "stop": stop, "entering": entering, "end": end, "render_s": time.perf_counter() - t0}


def render_strided(payload: dict, first: int, stride: int, stop: int):
    """Yield the renders of frames first, first + stride, ... below ``stop`` of payload["scenario"]
    (FrameSource.render_frame: (t_s, render, timing)); a Ray streaming task, "renders" mode."""
    allow_plugins(payload["plugins"])
    source = FrameSource(payload["scenario"])
    try:
        for index in range(first, stop, stride):
            yield source.render_frame(index)
    finally:
        source.close()


class ChunkedRender:
    """A FrameCache fill (FrameCache.ensure's ``fill``): the frames in ``workers`` chunks on Ray (module
    docstring). address: a Ray cluster (None: the local Ray of harness.core.ray_session)."""

    def __init__(self, scenario: Scenario, workers: int, *, plugins: tuple[str, ...] = (),
                 address: str | None = None, progress: bool = False):
        self.scenario = scenario
        self.workers = int(workers)
        self.plugins = tuple(plugins)
        self.address = address
        self.progress = progress

    def __call__(self, folder: Path, n_frames: int) -> dict:
        mode = plan_mode(self.scenario)
        if mode == "serial":
            return {**FrameCache(self.scenario).render_serial(folder, n_frames, self.progress), "mode": mode,
                    "workers": 1}
        ray = ray_session(self.address)
        options = {"num_cpus": 1, "num_gpus": 1 if self.scenario.renderer.backend == "egl" else 0}
        payload = {"scenario": self.scenario, "plugins": list(self.plugins), "folder": str(folder)}
        if mode == "renders":
            return self._renders(ray, options, payload, folder, n_frames)
        chunks = plan_chunks(n_frames, self.workers)
        refs = [ray.remote(render_chunk).options(**options).remote(payload, a, b) for a, b in chunks]
        self._wait(ray, refs, folder, n_frames)
        results = ray.get(refs)
        for before, after in zip(results, results[1:]):
            if after["entering"] != before["end"]:
                raise RuntimeError(f"frame {after['start']}: the chunk from it did not start from the camera state "
                                   "the chunk before left (a state the camera carries that harness.camera.model."
                                   "CarriedState does not hold)")
        return {"frames": n_frames, "mode": mode, "workers": len(chunks),
                "chunks": [{k: r[k] for k in ("start", "stop", "render_s")} for r in results]}

    def _renders(self, ray, options: dict, payload: dict, folder: Path, n_frames: int) -> dict:
        """ "renders" mode: renders on the workers, the camera model here, in order (module docstring)."""
        workers = min(self.workers, n_frames)
        task = ray.remote(render_strided).options(_generator_backpressure_num_objects=RENDERS_AHEAD, **options)
        streams = [iter(task.remote(payload, k, workers, n_frames)) for k in range(workers)]

        def renders():
            for index in range(n_frames):
                yield ray.get(next(streams[index % workers]))

        source = FrameSource(self.scenario)
        frames = source.frames(0, n_frames, renders=renders())
        if self.progress:
            from tqdm import tqdm

            frames = tqdm(frames, total=n_frames, unit="frame", desc=f"render {self.scenario.name} ({workers} workers)")
        render_ms = camera_ms = 0.0
        try:
            for sim in frames:
                write_delivered(folder, sim)
                render_ms += sim.timing.get("render_ms") or 0.0
                camera_ms += sim.timing.get("camera_ms") or 0.0
        finally:
            source.close()
        return {"frames": n_frames, "mode": "renders", "workers": workers,
                "render_ms_mean": render_ms / max(n_frames, 1), "camera_ms_mean": camera_ms / max(n_frames, 1)}

    def _wait(self, ray, refs: list, folder: Path, n_frames: int) -> None:
        """Until every chunk is done, with a bar of the frames written so far when ``progress``."""
        bar = None
        if self.progress:
            from tqdm import tqdm

            bar = tqdm(total=n_frames, unit="frame", desc=f"render {self.scenario.name} ({len(refs)} chunks)")
        try:
            remaining = list(refs)
            while remaining:
                _, remaining = ray.wait(remaining, num_returns=len(remaining), timeout=POLL_S)
                if bar is not None:
                    bar.update(sum(1 for _ in folder.glob("*.npy")) - bar.n)
        finally:
            if bar is not None:
                bar.close()


def chunked_source_factory(workers: int, max_frames: int | None = None, *, plugins: tuple[str, ...] = (),
                           address: str | None = None, progress: bool = False):
    """A run's source_factory (harness.run.runner.run_scenario): the scenario's first ``max_frames`` frames
    (all by default) rendered into the frame cache in ``workers`` chunks (1: here, in order), or found there,
    then read back in order (CachedFrameSource)."""
    def factory(scenario: Scenario) -> CachedFrameSource:
        fill = (ChunkedRender(scenario, workers, plugins=plugins, address=address, progress=progress)
                if workers > 1 else None)
        return CachedFrameSource(scenario, max_frames=max_frames, progress=progress, fill=fill)
    return factory
