"""The frame cache: a scenario's delivered frames rendered once and kept, keyed by what decides the pixels.

Rendering is the expensive part, so ``FrameCache`` keeps the delivered images of a
scenario under ``$VO_HARNESS_CACHE/frames/<key>`` (default ``~/.cache/vo-harness/frames``), one
uncompressed NumPy file a frame (``000000.npy``: the (H, W, 3) RGB or (H, W) grey uint8 array as
delivered, bit for bit), so writing and reading one costs a file copy: a PNG's encode (~280 ms a
2028x1520 frame here) and decode (~100 ms) do not fit a 30 FPS frame's 33 ms (docs/scaling.md). PNG
stays the format of what is exported for other tools (harness.frames.dataset_writer: _write_png,
read_png). The key is a SHA-256 of what decides the pixels: the scenario's seed, terrain, trajectory,
camera, sensors and renderer sections, and the source of the modules that render
(harness/frames/source, harness/render/*, harness/camera/* (its codec settings and code included),
harness/flight/* (the vibration that shakes the camera included), the contract's lens distortion,
terrains/*), and of the entry format (CACHE_FORMAT, also in the manifest: an entry of
another format is never read).
With a stream codec on (camera.effects.compression h264 / h265) an entry also keeps the coded samples that
left the encoder with each frame (``000042.samples``, write_samples; the manifest says ``"samples": true``),
so a run from the cache hands the recording the camera's own stream, as a live run does; an entry written
before it kept them gives none, and the recording encodes the delivered frames itself (harness.report.recording).
An entry is rendered into a temporary folder and renamed into place when complete, under a lock file,
so a crash never leaves half an entry and two processes never render the same one at once.
``CachedFrameSource`` is a FrameSource whose frames come from the cache (rendered once on first use).
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import shutil
import struct
import time
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from harness.camera.video_codec import EncodedSample
from harness.core.cache_files import cache_root, file_lock
from harness.core.errors import HarnessError
from harness.frames.source import FrameSource, SimFrame
from harness.scenario import Scenario

#: the modules whose code decides the pixels (relative to the project root); harness/camera/ and
#: terrains/ are added whole. The IMU's module draws the airframe vibration's phases, which shake the
#: camera (harness/flight/vibration.py).
_RENDER_SOURCES = ("harness/frames/source.py", "harness/render/renderer.py", "harness/render/tiles.py",
                   "harness/flight/trajectory.py", "harness/flight/missions.py", "harness/flight/sensors.py",
                   "harness/flight/imu.py", "harness/flight/vibration.py", "nav_under_test/contract/distortion.py")
_ROOT = Path(__file__).resolve().parents[2]
#: the format of an entry's files, in the key and the manifest: "npy-1", one .npy a frame (before it,
#: unmarked entries of PNGs under other keys, never read)
CACHE_FORMAT = "npy-1"


@functools.lru_cache(maxsize=1)
def render_code_hash() -> str:
    """SHA-256 of the source files that decide a frame's pixels (see _RENDER_SOURCES), read once per
    process (the code this process renders with is the code it imported)."""
    h = hashlib.sha256()
    files = [_ROOT / p for p in _RENDER_SOURCES] + sorted((_ROOT / "harness" / "camera").glob("*.py")) + \
        sorted((_ROOT / "terrains").glob("*.py"))
    for path in files:
        if path.is_file():
            h.update(path.relative_to(_ROOT).as_posix().encode())
            h.update(path.read_bytes())
    return h.hexdigest()


def scenario_hash(scenario: Scenario) -> str:
    """The frame cache key of a scenario: 20 hex digits of SHA-256 over the pixel-deciding sections
    and render_code_hash()."""
    data = scenario.model_dump(mode="json")
    relevant = {k: data[k] for k in ("seed", "terrain", "trajectory", "camera", "sensors", "renderer")}
    blob = json.dumps({"scenario": relevant, "code": render_code_hash(), "format": CACHE_FORMAT},
                      sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:20]


def frame_file(index: int) -> str:
    """The file name of frame ``index`` in a cache entry ("000042.npy"; the frame's key stays
    FrameSource.frame_key's "000042.png", the name runs, datasets and ground truth use)."""
    return f"{index:06d}.npy"


def write_frame(path: Path, image: np.ndarray) -> None:
    """(H, W, 3) RGB or (H, W) grey uint8, as delivered -> an uncompressed .npy (a header and the bytes)."""
    if image.dtype != np.uint8 or image.ndim not in (2, 3):
        raise HarnessError(f"{path}: a cache frame is (H, W[, 3]) uint8, not {image.dtype} {image.shape}")
    with open(path, "wb") as f:
        np.save(f, np.ascontiguousarray(image), allow_pickle=False)


def read_frame(path: str | Path) -> np.ndarray:
    """A frame written by write_frame -> the array as delivered (read whole, not mapped: the navigator may
    keep it after the entry is replaced)."""
    try:
        image = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise HarnessError(f"{path}: cannot read the cached frame ({exc})") from exc
    if image.dtype != np.uint8 or image.ndim not in (2, 3):
        raise HarnessError(f"{path}: not a cached frame ({image.dtype} {image.shape})")
    return image


#: a sample's header in a .samples file: its frame index (int64), keyframe (uint8), length in bytes (uint32)
_SAMPLE_HEADER = struct.Struct("<qBI")


def samples_file(index: int) -> str:
    """The file of the coded samples that left the camera's encoder with frame ``index`` ("000042.samples")."""
    return f"{index:06d}.samples"


def write_samples(path: Path, samples) -> None:
    """A frame's coded samples (EncodedSample, in decode order) -> one file: per sample its header
    (_SAMPLE_HEADER) and its bytes."""
    with open(path, "wb") as f:
        for s in samples:
            f.write(_SAMPLE_HEADER.pack(int(s.index), int(bool(s.keyframe)), len(s.data)))
            f.write(bytes(s.data))


def read_samples(path: str | Path) -> tuple[EncodedSample, ...]:
    """A file written by write_samples -> its samples in order (a frame with none has no file: ())."""
    try:
        blob = Path(path).read_bytes()
    except FileNotFoundError:
        return ()
    except OSError as exc:
        raise HarnessError(f"{path}: cannot read the cached samples ({exc})") from exc
    out, at = [], 0
    while at < len(blob):
        if at + _SAMPLE_HEADER.size > len(blob):
            raise HarnessError(f"{path}: truncated sample header at byte {at}")
        index, key, n = _SAMPLE_HEADER.unpack_from(blob, at)
        at += _SAMPLE_HEADER.size
        if at + n > len(blob):
            raise HarnessError(f"{path}: sample of frame {index} truncated ({len(blob) - at} of {n} bytes)")
        out.append(EncodedSample(index, blob[at:at + n], bool(key)))
        at += n
    return tuple(out)


def write_delivered(folder: Path, sim: SimFrame) -> None:
    """One delivered frame into a cache entry's folder: its image (write_frame) and, when the camera's
    codec emitted samples with it, those (write_samples)."""
    write_frame(folder / frame_file(sim.frame.index), sim.frame.image)
    if sim.encoded:
        write_samples(folder / samples_file(sim.frame.index), sim.encoded)


def _write_png(path: Path, image: np.ndarray) -> None:
    """(H, W, 3) RGB or (H, W) grey uint8 -> a lossless PNG (colour stored as RGB, as cv2 writes BGR)."""
    out = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    if not cv2.imwrite(str(path), out, [cv2.IMWRITE_PNG_COMPRESSION, 1]):
        raise HarnessError(f"{path}: cannot write the PNG")


def read_png(path: str | Path) -> np.ndarray:
    """A PNG written by _write_png (the exported datasets) -> (H, W, 3) RGB or (H, W) grey uint8."""
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise HarnessError(f"{path}: cannot read the image")
    return image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


class FrameCache:
    """The delivered images of one scenario, rendered once (module docstring)."""

    def __init__(self, scenario: Scenario, root: Path | None = None):
        self.scenario = scenario
        self.key = scenario_hash(scenario)
        self.folder = (Path(root) if root else cache_root() / "frames") / self.key

    def manifest(self) -> dict | None:
        """The entry's manifest.json (how it was rendered), or None when there is none readable."""
        try:
            data = json.loads((self.folder / "manifest.json").read_text())
        except (OSError, ValueError):
            return None
        return data if isinstance(data, dict) else None

    def frames_cached(self) -> int:
        """How many leading frames the cache holds (0 when none, or when the entry is of another format)."""
        data = self.manifest() or {}
        try:
            return int(data["frames"]) if data.get("format") == CACHE_FORMAT else 0
        except (KeyError, TypeError, ValueError):
            return 0

    def image_path(self, index: int) -> Path:
        return self.folder / frame_file(index)

    def samples_path(self, index: int) -> Path:
        return self.folder / samples_file(index)

    def keeps_samples(self) -> bool:
        """True when the entry holds the camera codec's samples (its manifest says ``"samples": true``)."""
        return (self.manifest() or {}).get("samples") is True

    def ensure(self, n_frames: int, progress: bool = False, fill=None) -> Path:
        """Make the cache hold frames 0 .. n_frames - 1 (render them, if it does not, into a temporary
        folder renamed into place when complete, under the entry's lock).

        fill(folder, n_frames) -> dict renders the frames into ``folder`` and returns what the manifest
        records ("frames": how many it wrote, and any figures of its own); default: render them here, in
        order (render_serial). harness.frames.chunks renders them in parallel chunks instead."""
        if self.frames_cached() >= n_frames:
            return self.folder
        with file_lock(self.folder.parent / f".{self.key}.lock"):
            if self.frames_cached() >= n_frames:
                return self.folder
            self._remove_stale()
            tmp = self.folder.with_name(f"{self.key}.tmp-{os.getpid()}")
            shutil.rmtree(tmp, ignore_errors=True)
            tmp.mkdir(parents=True)
            try:
                t0 = time.perf_counter()
                filled = (fill or functools.partial(self.render_serial, progress=progress))(tmp, n_frames)
                # every fill writes a frame's samples beside it (write_delivered) when the camera streams
                manifest = {**filled, "samples": self.scenario.camera.effects.compression.streamed,
                            "scenario": self.scenario.name, "key": self.key, "format": CACHE_FORMAT,
                            "render_s": time.perf_counter() - t0}
                (tmp / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
                old = self.folder.with_name(f"{self.key}.old-{os.getpid()}")
                if self.folder.exists():
                    os.replace(self.folder, old)
                os.replace(tmp, self.folder)
                shutil.rmtree(old, ignore_errors=True)
            finally:
                shutil.rmtree(tmp, ignore_errors=True)
        return self.folder

    def render_serial(self, folder: Path, n_frames: int, progress: bool = False) -> dict:
        """Render frames 0 .. n_frames - 1 (at most the scenario's) in order into ``folder`` (write_delivered);
        {"frames": how many}."""
        source = FrameSource(self.scenario)
        try:
            n = min(n_frames, len(source))
            frames = source.frames(0, n)
            if progress:
                from tqdm import tqdm

                frames = tqdm(frames, total=n, unit="frame", desc=f"render {self.scenario.name}")
            for sim in frames:
                write_delivered(folder, sim)
        finally:
            source.close()
        return {"frames": n}

    def _remove_stale(self) -> None:
        """Delete what a killed render of this entry left (its process is gone): never a valid entry,
        only disk."""
        for tmp in self.folder.parent.glob(f"{self.key}.tmp-*"):
            try:
                os.kill(int(tmp.name.rsplit("-", 1)[1]), 0)
            except (ValueError, ProcessLookupError):
                shutil.rmtree(tmp, ignore_errors=True)
            except PermissionError:
                pass


class CachedFrameSource(FrameSource):
    """A FrameSource whose images come from the FrameCache (rendered into it once, on first use).
    Everything else (trajectory, sensors, ground truth, calibration) is computed as FrameSource does,
    so the frames and their sensors are exactly a run's."""

    def __init__(self, scenario: Scenario, max_frames: int | None = None, progress: bool = False,
                 cache_dir: Path | None = None, fill=None):
        super().__init__(scenario)
        self.cache = FrameCache(scenario, cache_dir)
        n_all = len(self.schedule)
        n = n_all if max_frames is None else min(n_all, int(max_frames))
        self._fill = fill
        self.cache.ensure(n, progress=progress, fill=fill)
        self.frames_available = self.cache.frames_cached()
        self.samples_kept = self.cache.keeps_samples()

    def origin(self) -> dict:
        """{"kind": "cache", "key", "folder", "manifest": how the entry was rendered (frames, mode, workers,
        render_s)}: the frames are read back from the frame cache, rendered before the run flew them."""
        return {"kind": "cache", "key": self.cache.key, "folder": str(self.cache.folder),
                "manifest": self.cache.manifest()}

    def _frames(self, start: int, stop: int | None, pipelined: bool = False) -> Iterator[SimFrame]:
        """FrameSource._frames with the images read from the cache (FrameSource.frames prefetches
        them on its worker thread as it does renders)."""
        from nav_under_test.contract.navigator import Frame

        sched = self.schedule
        stop = len(sched) if stop is None else min(stop, len(sched))
        if stop > self.frames_available:
            self.cache.ensure(stop, fill=self._fill)
            self.frames_available = self.cache.frames_cached()
            self.samples_kept = self.cache.keeps_samples()
        t_prev = sched.t_exposure_s[start - 1] if start > 0 else sched.t_exposure_s[0] - 1.0 / self.calibration.fps
        for i in range(start, stop):
            t_exp = float(sched.t_exposure_s[i])
            t0 = time.perf_counter()
            image = read_frame(self.cache.image_path(i))
            encoded = read_samples(self.cache.samples_path(i)) if self.samples_kept else ()
            read_ms = (time.perf_counter() - t0) * 1e3
            sensors = self.sensors.at_frame(float(t_prev), t_exp, t_exp + self.arrival_delay_s)
            frame = Frame(index=i, t_s=float(sched.t_stamp_s[i]), image=image, key=self.frame_key(i))
            wfb = self.world_from_body_at_frames(i, i + 1)[0]
            yield SimFrame(frame, t_exp, wfb, wfb @ self._body_from_cam, sensors, read_ms, encoded=encoded,
                           delivery_delay_s=self.codec_delay_s)
            t_prev = t_exp
