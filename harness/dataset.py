"""`harness dataset`: a scenario's frames, stamps, IMU, calibration and ground truth as an offline
dataset (EuRoC, TUM or KITTI layout) that VO/SLAM tools read unchanged, plus the frame cache.

Frame cache: rendering is the expensive part, so ``FrameCache`` keeps the delivered images of a
scenario (as delivered, lossless PNG) under ``$VO_HARNESS_CACHE/frames/<key>`` (default
``~/.cache/vo-harness/frames``), the key a SHA-256 of what decides the pixels: the scenario's seed,
terrain, trajectory, camera, sensors and renderer sections, and the source of the modules that render
(harness/frame_source, renderer, tile_streamer, camera*, trajectory, missions, sensors, terrains/*).
An entry is rendered into a temporary folder and renamed into place when complete, under a lock file,
so a crash never leaves half an entry and two processes never render the same one at once.
``CachedFrameSource`` is a FrameSource whose frames come from the cache (rendered once on first use).

Layouts (docs/datasets.md has every file and column):

- euroc: ``mav0/cam0/data/<t_ns>.png`` + ``mav0/cam0/data.csv`` + ``sensor.yaml``,
  ``mav0/imu0/data.csv`` (``#timestamp [ns],w_RS_S_x..z [rad s^-1],a_RS_S_x..z [m s^-2]``, body FRD =
  the IMU), ``mav0/state_groundtruth_estimate0/data.csv`` (world ENU from body, ASL csv), and the
  ``timestamps.txt`` ORB-SLAM3's ``mono_euroc`` / ``mono_inertial_euroc`` take as their times file
  (one t_ns per line). Image names are the stamps in ns, as those examples build them.
- tum: ``rgb/<t_s>.png`` with ``rgb.txt`` (``# timestamp filename``, 3 comment lines, as mono_tum
  reads), ``groundtruth.txt`` (TUM ``t x y z qx qy qz qw``, world from body) and ``imu.txt``
  (``t gx gy gz ax ay az``).
- kitti: ``image_0/%06d.png``, ``times.txt`` (s), ``calib.txt`` (``P0:`` 3x4), ``poses.txt`` (KITTI
  ground truth: camera k in the first camera's frame, row-major 3x4), as mono_kitti reads a sequence.

Every layout also holds ``frames.csv`` (index, key ``000000.png`` as the harness names frames, the
file, t_ns, the reported stamp and the true exposure middle), ``calibration/`` (ORB-SLAM3 mono and
mono-inertial settings, Kalibr, OpenCV; harness.calibration_export), ``gt_body.tum`` (world ENU from
body with image keys, what the harness scores against) and ``dataset.json`` (the manifest: scenario,
cache key, counts, the ORB-SLAM3 example command lines). A dataset is written into a temporary folder
beside ``--out`` and renamed, so an interrupted export leaves no half dataset.
"""

from __future__ import annotations

import csv
import functools
import hashlib
import json
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import cv2
import numpy as np

from harness.cache_files import cache_root, file_lock
from harness.errors import HarnessError
from harness.frame_source import FrameSource, SimFrame
from harness.poses import StampedPoses
from harness.scenario import Scenario

DATASET_SCHEMA = "vo-harness.dataset/1"
#: the modules whose code decides the pixels (relative to the project root); terrains/ is added whole
_RENDER_SOURCES = ("harness/frame_source.py", "harness/renderer.py", "harness/tile_streamer.py", "harness/trajectory.py",
                   "harness/missions.py", "harness/sensors.py", "harness/camera_clock.py")
_ROOT = Path(__file__).resolve().parent.parent
IMU_HEADER = ("#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
              "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]")


# ----------------------------------------------------------------------------------- frame cache


@functools.lru_cache(maxsize=1)
def render_code_hash() -> str:
    """SHA-256 of the source files that decide a frame's pixels (see _RENDER_SOURCES), read once per
    process (the code this process renders with is the code it imported)."""
    h = hashlib.sha256()
    files = [_ROOT / p for p in _RENDER_SOURCES] + sorted((_ROOT / "harness").glob("camera*.py")) + \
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
    blob = json.dumps({"scenario": relevant, "code": render_code_hash()}, sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:20]


def _write_png(path: Path, image: np.ndarray) -> None:
    """(H, W, 3) RGB or (H, W) grey uint8 -> a lossless PNG (colour stored as RGB, as cv2 writes BGR)."""
    out = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    if not cv2.imwrite(str(path), out, [cv2.IMWRITE_PNG_COMPRESSION, 1]):
        raise HarnessError(f"{path}: cannot write the PNG")


def read_png(path: str | Path) -> np.ndarray:
    """A PNG written by this module -> (H, W, 3) RGB or (H, W) grey uint8."""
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

    def frames_cached(self) -> int:
        """How many leading frames the cache holds (0 when none)."""
        manifest = self.folder / "manifest.json"
        try:
            return int(json.loads(manifest.read_text())["frames"])
        except (OSError, ValueError, KeyError):
            return 0

    def image_path(self, index: int) -> Path:
        return self.folder / FrameSource.frame_key(index)

    def ensure(self, n_frames: int, progress: bool = False) -> Path:
        """Make the cache hold frames 0 .. n_frames - 1 (render them, in order, if it does not)."""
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
                source = FrameSource(self.scenario)
                try:
                    n = min(n_frames, len(source))
                    frames = source.frames(0, n)
                    if progress:
                        from tqdm import tqdm

                        frames = tqdm(frames, total=n, unit="frame", desc=f"render {self.scenario.name}")
                    for sim in frames:
                        _write_png(tmp / sim.frame.key, sim.frame.image)
                finally:
                    source.close()
                manifest = {"frames": n, "scenario": self.scenario.name, "key": self.key,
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
                 cache_dir: Path | None = None):
        super().__init__(scenario)
        self.cache = FrameCache(scenario, cache_dir)
        n_all = len(self.schedule)
        n = n_all if max_frames is None else min(n_all, int(max_frames))
        self.cache.ensure(n, progress=progress)
        self.frames_available = self.cache.frames_cached()

    def _frames(self, start: int, stop: int | None, pipelined: bool = False) -> Iterator[SimFrame]:
        """FrameSource._frames with the images read from the cache (FrameSource.frames prefetches
        them on its worker thread as it does renders)."""
        from nav_under_test.interface import Frame

        sched = self.schedule
        stop = len(sched) if stop is None else min(stop, len(sched))
        if stop > self.frames_available:
            self.cache.ensure(stop)
            self.frames_available = self.cache.frames_cached()
        t_prev = sched.t_exposure_s[start - 1] if start > 0 else sched.t_exposure_s[0] - 1.0 / self.calibration.fps
        for i in range(start, stop):
            t_exp = float(sched.t_exposure_s[i])
            t0 = time.perf_counter()
            image = read_png(self.cache.image_path(i))
            read_ms = (time.perf_counter() - t0) * 1e3
            sensors = self.sensors.at_frame(float(t_prev), t_exp)
            frame = Frame(index=i, t_s=float(sched.t_stamp_s[i]), image=image, key=self.frame_key(i))
            wfb = self._world_from_body[i]
            yield SimFrame(frame, t_exp, wfb, wfb @ self._body_from_cam, sensors, read_ms)
            t_prev = t_exp


# ----------------------------------------------------------------------------------- datasets


@dataclass(frozen=True)
class FrameRow:
    """One row of frames.csv: index, harness key (000000.png), file (relative to the dataset), t_ns
    (the file's stamp, ns), t_stamp_s (the stamp the navigator is given, s), t_exposure_s (true)."""

    index: int
    key: str
    file: str
    t_ns: int
    t_stamp_s: float
    t_exposure_s: float


FRAMES_CSV_HEADER = ("index", "key", "file", "t_ns", "t_stamp_s", "t_exposure_s")


def read_frames_csv(dataset_dir: str | Path) -> list[FrameRow]:
    """frames.csv of a dataset -> its rows; HarnessError naming the file when it is missing or bad."""
    path = Path(dataset_dir) / "frames.csv"
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
        return [FrameRow(int(r["index"]), r["key"], r["file"], int(r["t_ns"]), float(r["t_stamp_s"]),
                         float(r["t_exposure_s"])) for r in rows]
    except FileNotFoundError:
        raise HarnessError(f"{path}: no such file (not a `harness dataset` folder?)") from None
    except (KeyError, ValueError) as exc:
        raise HarnessError(f"{path}: malformed frames.csv ({exc})") from None


@dataclass
class _Writer:
    """What a layout writer gets: the target folder and the run's pieces."""

    root: Path
    source: FrameSource
    grey: bool

    def image(self, sim: SimFrame) -> np.ndarray:
        img = sim.frame.image
        if self.grey and img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
        return img


def _ns(t_s: float) -> int:
    return int(round(float(t_s) * 1e9))


def _sensor_yaml_cam(c) -> str:
    rows = ",\n         ".join(", ".join(f"{float(v):.17g}" for v in row) for row in np.asarray(c.body_from_cam))
    model = "equidistant" if c.distortion_model == "kannala_brandt" else "radial-tangential"
    coeffs = list(c.distortion)[:4] if c.distortion else [0.0, 0.0, 0.0, 0.0]
    return ("# General sensor definitions (vo-harness, EuRoC layout).\nsensor_type: camera\ncomment: vo-harness IMX477 model\n\n"
            "# Sensor extrinsics wrt. the body-frame (body FRD = the IMU).\nT_BS:\n  cols: 4\n  rows: 4\n"
            f"  data: [{rows}]\n\n# Camera specific definitions.\nrate_hz: {c.fps:g}\n"
            f"resolution: [{c.width_px}, {c.height_px}]\ncamera_model: pinhole\n"
            f"intrinsics: [{c.fx_px:.17g}, {c.fy_px:.17g}, {c.cx_px:.17g}, {c.cy_px:.17g}]\n"
            f"distortion_model: {model}\ndistortion_coefficients: [{', '.join(f'{float(v):.17g}' for v in coeffs)}]\n")


def _sensor_yaml_imu(imu) -> str:
    return ("# General sensor definitions (vo-harness, EuRoC layout).\nsensor_type: imu\ncomment: vo-harness IMU (body FRD)\n\n"
            "T_BS:\n  cols: 4\n  rows: 4\n  data: [1.0, 0.0, 0.0, 0.0,\n         0.0, 1.0, 0.0, 0.0,\n"
            "         0.0, 0.0, 1.0, 0.0,\n         0.0, 0.0, 0.0, 1.0]\n"
            f"rate_hz: {imu.rate_hz:g}\n\n# inertial sensor noise model parameters (static)\n"
            f"gyroscope_noise_density: {imu.gyroscope_noise_density:.17g}\n"
            f"gyroscope_random_walk: {imu.gyroscope_random_walk:.17g}\n"
            f"accelerometer_noise_density: {imu.accelerometer_noise_density:.17g}\n"
            f"accelerometer_random_walk: {imu.accelerometer_random_walk:.17g}\n")


def _imu_rows(source: FrameSource, rows: list) -> np.ndarray:
    """(K, 7) every IMU sample from one frame period before the first frame to the last frame
    (t_s, gyro rad/s, specific force m/s^2, body FRD); (0, 7) without an IMU."""
    if not source.scenario.sensors.imu.enabled:
        return np.zeros((0, 7))
    return source.sensors.imu_samples(rows[0].t_stamp_s - 1.0 / source.calibration.fps, rows[-1].t_stamp_s)


def _euroc_names(w: _Writer, sim: SimFrame) -> str:
    return f"mav0/cam0/data/{_ns(sim.frame.t_s)}.png"


def _euroc_finish(w: _Writer, rows: list[FrameRow], gt: StampedPoses) -> dict:
    from harness.trajectory_files import write_euroc

    root, src = w.root, w.source
    (root / "mav0/cam0/data.csv").write_text("#timestamp [ns],filename\n" + "".join(
        f"{r.t_ns},{Path(r.file).name}\n" for r in rows))
    (root / "mav0/cam0/sensor.yaml").write_text(_sensor_yaml_cam(src.calibration))
    (root / "timestamps.txt").write_text("".join(f"{r.t_ns}\n" for r in rows))
    imu_cfg = src.scenario.sensors.imu
    imu = _imu_rows(src, rows)
    (root / "mav0/imu0").mkdir(parents=True, exist_ok=True)
    (root / "mav0/imu0/data.csv").write_text(IMU_HEADER + "\n" + "".join(
        f"{_ns(r[0])}," + ",".join(f"{v:.17g}" for v in r[1:]) + "\n" for r in imu))
    (root / "mav0/imu0/sensor.yaml").write_text(_sensor_yaml_imu(imu_cfg))
    (root / "mav0/state_groundtruth_estimate0").mkdir(parents=True, exist_ok=True)
    write_euroc(root / "mav0/state_groundtruth_estimate0/data.csv", gt)
    return {"times_file": "timestamps.txt", "imu_samples": int(len(imu)),
            "commands": {"mono_euroc": "./Examples/Monocular/mono_euroc VOCABULARY {d}/calibration/orbslam3_mono.yaml "
                                       "{d} {d}/timestamps.txt dataset",
                         "mono_inertial_euroc": "./Examples/Monocular-Inertial/mono_inertial_euroc VOCABULARY "
                                                "{d}/calibration/orbslam3_mono_inertial.yaml {d} {d}/timestamps.txt dataset"}}


def _tum_names(w: _Writer, sim: SimFrame) -> str:
    return f"rgb/{sim.frame.t_s:.6f}.png"


def _tum_finish(w: _Writer, rows: list[FrameRow], gt: StampedPoses) -> dict:
    from harness.trajectory_files import write_tum

    root, src = w.root, w.source
    (root / "rgb.txt").write_text("# color images\n# file: vo-harness dataset\n# timestamp filename\n" + "".join(
        f"{r.t_stamp_s:.6f} {r.file}\n" for r in rows))
    write_tum(root / "groundtruth.txt", gt)
    imu = _imu_rows(src, rows)
    (root / "imu.txt").write_text("# t_s gx gy gz [rad/s] ax ay az [m/s^2], body FRD\n" + "".join(
        " ".join(f"{v:.9f}" if i == 0 else f"{v:.17g}" for i, v in enumerate(r)) + "\n" for r in imu))
    return {"times_file": "rgb.txt", "imu_samples": int(len(imu)),
            "commands": {"mono_tum": "./Examples/Monocular/mono_tum VOCABULARY {d}/calibration/orbslam3_mono.yaml {d}"}}


def _kitti_names(w: _Writer, sim: SimFrame) -> str:
    return f"image_0/{sim.frame.index:06d}.png"


def _kitti_finish(w: _Writer, rows: list[FrameRow], gt: StampedPoses) -> dict:
    from harness.geometry import se3_inverse

    root, src = w.root, w.source
    c = src.calibration
    (root / "times.txt").write_text("".join(f"{r.t_stamp_s:.6e}\n" for r in rows))
    p0 = np.array([[c.fx_px, 0.0, c.cx_px, 0.0], [0.0, c.fy_px, c.cy_px, 0.0], [0.0, 0.0, 1.0, 0.0]])
    (root / "calib.txt").write_text("P0: " + " ".join(f"{v:.12e}" for v in p0.ravel()) + "\n")
    world_from_cam = gt.matrices @ np.asarray(c.body_from_cam, dtype=float)
    cam0_from_cam = se3_inverse(world_from_cam[0]) @ world_from_cam
    (root / "poses.txt").write_text("".join(" ".join(f"{v:.12e}" for v in m[:3].ravel()) + "\n" for m in cam0_from_cam))
    return {"times_file": "times.txt", "imu_samples": 0,
            "commands": {"mono_kitti": "./Examples/Monocular/mono_kitti VOCABULARY {d}/calibration/orbslam3_mono.yaml {d}"}}


#: format -> (image path of a frame, relative; finish(writer, rows, gt) -> manifest extras)
LAYOUTS: dict[str, tuple[Callable, Callable]] = {
    "euroc": (_euroc_names, _euroc_finish),
    "tum": (_tum_names, _tum_finish),
    "kitti": (_kitti_names, _kitti_finish),
}


@dataclass(frozen=True)
class DatasetInfo:
    """What write_dataset wrote: the folder, its format, frame count, and the manifest (dataset.json)."""

    path: Path
    format: str
    frames: int
    manifest: dict


def write_dataset(scenario: Scenario, out_dir: str | Path, fmt: str = "euroc", *, max_frames: int | None = None,
                  grey: bool = False, progress: bool = False, use_cache: bool = True,
                  scenario_path: str | Path | None = None) -> DatasetInfo:
    """Export ``scenario`` as a ``fmt`` dataset into ``out_dir`` (module docstring). The folder is
    built beside it under a temporary name and renamed; an existing ``out_dir`` is replaced only if
    it is empty or an earlier dataset (it holds dataset.json)."""
    from harness.calibration_export import write_calibration_files

    if fmt not in LAYOUTS:
        raise HarnessError(f"dataset format {fmt!r}: expected one of {', '.join(LAYOUTS)}")
    out = Path(out_dir)
    if out.exists() and (not out.is_dir() or (any(out.iterdir()) and not (out / "dataset.json").is_file())):
        raise HarnessError(f"{out}: exists and is not an earlier dataset (no dataset.json); choose an empty --out")
    t0 = time.perf_counter()
    source = CachedFrameSource(scenario, max_frames=max_frames, progress=progress) if use_cache else FrameSource(scenario)
    tmp = out.with_name(f".{out.name}.tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        n = len(source) if max_frames is None else min(len(source), int(max_frames))
        name_of, finish = LAYOUTS[fmt]
        writer = _Writer(tmp, source, grey)
        rows: list[FrameRow] = []
        frames = source.frames(0, n)
        if progress and not use_cache:
            from tqdm import tqdm

            frames = tqdm(frames, total=n, unit="frame", desc=f"dataset {scenario.name}")
        for sim in frames:
            rel = name_of(writer, sim)
            (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
            _write_png(tmp / rel, writer.image(sim))
            rows.append(FrameRow(sim.frame.index, sim.frame.key, rel, _ns(sim.frame.t_s), float(sim.frame.t_s),
                                 float(sim.t_exposure_s)))
        if len(rows) < 2:
            raise HarnessError(f"scenario {scenario.name!r}: {len(rows)} frame(s); a dataset needs at least 2")
        gt_all = source.ground_truth()
        gt = gt_all.subset(np.arange(len(rows)))
        with open(tmp / "frames.csv", "w", newline="") as f:
            wr = csv.writer(f)
            wr.writerow(FRAMES_CSV_HEADER)
            for r in rows:
                wr.writerow([r.index, r.key, r.file, r.t_ns, repr(r.t_stamp_s), repr(r.t_exposure_s)])
        from harness.trajectory_files import write_tum

        write_tum(tmp / "gt_body.tum", gt, with_keys=True)
        imu = scenario.sensors.imu
        calib = write_calibration_files(tmp / "calibration", source.calibration, imu if imu.enabled else None)
        extras = finish(writer, rows, gt)
        extras["commands"] = {k: v.format(d=str(out.resolve())) for k, v in extras["commands"].items()}
        manifest = {
            "schema": DATASET_SCHEMA, "format": fmt, "scenario": scenario.name,
            "scenario_file": str(scenario_path) if scenario_path else None, "frame_cache_key": scenario_hash(scenario),
            "frames": len(rows), "frames_scheduled": len(source), "grey": bool(grey),
            "image_size": [source.calibration.width_px, source.calibration.height_px], "fps": source.calibration.fps,
            "calibration": sorted(p.name for p in calib.paths.values()), "seconds": time.perf_counter() - t0,
            "frames_csv": "frames.csv", "ground_truth": "gt_body.tum (world ENU from body, with image keys)", **extras,
        }
        (tmp / "dataset.json").write_text(json.dumps(manifest, indent=2) + "\n")
        old = out.with_name(f".{out.name}.old-{os.getpid()}")
        if out.exists():
            os.replace(out, old)
        os.replace(tmp, out)
        shutil.rmtree(old, ignore_errors=True)
    finally:
        source.close()
        shutil.rmtree(tmp, ignore_errors=True)
    return DatasetInfo(out, fmt, len(rows), manifest)


# ----------------------------------------------------------------------------------- reading back


@dataclass(frozen=True)
class EurocDataset:
    """A EuRoC dataset read back. t_ns: (N,) image stamps, ns; image_paths: N files (sorted by stamp);
    imu: (K, 7) t_s, gyro xyz rad/s, accel xyz m/s^2 (body FRD); gt: world ENU from body."""

    t_ns: np.ndarray
    image_paths: tuple[Path, ...]
    imu: np.ndarray
    gt: StampedPoses


def read_euroc_dataset(dataset_dir: str | Path) -> EurocDataset:
    """Read a EuRoC layout as ORB-SLAM3's examples do: the times file names the images
    (mav0/cam0/data/<t_ns>.png), mav0/imu0/data.csv holds the IMU (ns, gyro, accel)."""
    from harness.trajectory_files import read_euroc

    root = Path(dataset_dir)
    times = root / "timestamps.txt"
    try:
        t_ns = np.array([int(line) for line in times.read_text().split()], dtype=np.int64)
    except (OSError, ValueError) as exc:
        raise HarnessError(f"{times}: cannot read the times file ({exc})") from None
    paths = tuple(root / "mav0/cam0/data" / f"{t}.png" for t in t_ns)
    missing = [p for p in paths if not p.is_file()]
    if missing:
        raise HarnessError(f"{missing[0]}: listed in {times.name} but missing ({len(missing)} images missing)")
    imu_path = root / "mav0/imu0/data.csv"
    lines = [ln for ln in imu_path.read_text().splitlines() if ln and not ln.startswith("#")]
    imu = np.array([[float(v) for v in ln.split(",")] for ln in lines]).reshape(-1, 7) if lines else np.zeros((0, 7))
    if len(imu):
        imu[:, 0] *= 1e-9
    return EurocDataset(t_ns, paths, imu, read_euroc(root / "mav0/state_groundtruth_estimate0/data.csv"))
