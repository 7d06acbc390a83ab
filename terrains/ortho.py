"""True orthophotos of a terrain: the shaded colour straight from above, no perspective, no relief
displacement, georeferenced in the world ENU frame. For terrain-matching navigators and the rerun view.

The pixel grid is the terrain's own sample lattice at the requested GSD: pixel centres at
((g + 0.5) * gsd) for integer g, so the bbox is snapped outwards to whole pixels. Generation runs
block by block, so an orthophoto of a whole mission corridor never sits in memory at once.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from terrains.base import SampleGrid, Terrain
from terrains.geotiff import GeoRef, write_geotiff

BLOCK_PX = 512


def ortho_georef(bbox_m: tuple[float, float, float, float], gsd_m: float) -> tuple[GeoRef, tuple[int, int], int, int]:
    """bbox (x_min, y_min, x_max, y_max) metres, GSD metres -> (GeoRef, (ny, nx), gx0, gy_top).

    gx0, gy_top: global lattice indices of the north-west pixel."""
    x0, y0, x1, y1 = (float(v) for v in bbox_m)
    if not (x1 > x0 and y1 > y0):
        raise ValueError(f"bbox must have x_max > x_min and y_max > y_min, got {bbox_m}")
    if not gsd_m > 0:
        raise ValueError(f"gsd must be positive, got {gsd_m}")
    gx0, gx1 = math.floor(x0 / gsd_m), math.ceil(x1 / gsd_m)
    gy0, gy1 = math.floor(y0 / gsd_m), math.ceil(y1 / gsd_m)
    georef = GeoRef(gx0 * gsd_m, gy1 * gsd_m, gsd_m, gsd_m)
    return georef, (gy1 - gy0, gx1 - gx0), gx0, gy1 - 1


def iter_ortho_blocks(terrain: Terrain, bbox_m, gsd_m: float, t_s: float = 0.0,
                      block_px: int = BLOCK_PX) -> Iterator[np.ndarray]:
    """(block_px, block_px, 3) uint8 blocks of the orthophoto in row-major order (edge blocks zero-padded)."""
    _, (ny, nx), gx0, gy_top = ortho_georef(bbox_m, gsd_m)
    phase = terrain.phase_at(t_s)
    for r0 in range(0, ny, block_px):
        for c0 in range(0, nx, block_px):
            h, w = min(block_px, ny - r0), min(block_px, nx - c0)
            grid = SampleGrid.block(gx0 + c0, gy_top - r0, w, h, gsd_m, offset=0.5)
            rgb = terrain.sample(grid).rgb[phase]
            if (h, w) != (block_px, block_px):
                pad = np.zeros((block_px, block_px, 3), dtype=np.uint8)
                pad[:h, :w] = rgb
                rgb = pad
            yield rgb


def ortho_image(terrain: Terrain, bbox_m, gsd_m: float, t_s: float = 0.0) -> tuple[np.ndarray, GeoRef]:
    """A small orthophoto in memory -> ((ny, nx, 3) uint8 north-up, GeoRef)."""
    georef, (ny, nx), _, _ = ortho_georef(bbox_m, gsd_m)
    out = np.zeros((ny, nx, 3), dtype=np.uint8)
    blocks = iter_ortho_blocks(terrain, bbox_m, gsd_m, t_s)
    for r0 in range(0, ny, BLOCK_PX):
        for c0 in range(0, nx, BLOCK_PX):
            blk = next(blocks)
            h, w = min(BLOCK_PX, ny - r0), min(BLOCK_PX, nx - c0)
            out[r0:r0 + h, c0:c0 + w] = blk[:h, :w]
    return out, georef


def write_ortho(terrain: Terrain, bbox_m, gsd_m: float, path: str | os.PathLike, t_s: float = 0.0,
                metadata: dict | None = None, progress=None) -> tuple[Path, GeoRef, tuple[int, int]]:
    """Write a tiled, zlib-compressed GeoTIFF orthophoto -> (path, GeoRef, (ny, nx)).

    ``progress``: optional callable(n_blocks_done, n_blocks_total)."""
    georef, shape, _, _ = ortho_georef(bbox_m, gsd_m)
    total = math.ceil(shape[0] / BLOCK_PX) * math.ceil(shape[1] / BLOCK_PX)

    def blocks():
        for k, blk in enumerate(iter_ortho_blocks(terrain, bbox_m, gsd_m, t_s), start=1):
            yield blk
            if progress is not None:
                progress(k, total)

    meta = {"producer": "vo-harness terrain ortho", "frame": "world ENU, metres", "gsd_m": gsd_m,
            "bbox_m": [float(v) for v in bbox_m], "t_s": t_s, **(metadata or {})}
    out = write_geotiff(path, blocks(), (shape[0], shape[1], 3), np.uint8, georef, meta, tile_px=BLOCK_PX)
    return out, georef, shape


#: a PNG orthophoto is assembled in memory; beyond this many pixels use GeoTIFF
PNG_MAX_PIXELS = 64_000_000


def write_ortho_png(terrain: Terrain, bbox_m, gsd_m: float, path: str | os.PathLike, t_s: float = 0.0,
                    metadata: dict | None = None) -> tuple[Path, GeoRef, tuple[int, int]]:
    """A PNG orthophoto with an ESRI world file (.pgw, pixel-centre convention) and a JSON sidecar.

    For small areas and tools that do not read GeoTIFF; the image is built in memory."""
    import json
    import tempfile

    from PIL import Image

    georef, shape, _, _ = ortho_georef(bbox_m, gsd_m)
    if shape[0] * shape[1] > PNG_MAX_PIXELS:
        raise ValueError(f"a {shape[1]} x {shape[0]} px PNG is too large to build in memory; write a .tif")
    img, georef = ortho_image(terrain, bbox_m, gsd_m, t_s)
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".png", dir=path.parent if str(path.parent) else ".")
    os.close(fd)
    try:
        Image.fromarray(img).save(tmp, format="PNG")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    x_c, y_c = georef.x_left_m + gsd_m / 2, georef.y_top_m - gsd_m / 2  # world files give pixel centres
    path.with_suffix(".pgw").write_text(f"{gsd_m!r}\n0.0\n0.0\n{-gsd_m!r}\n{x_c!r}\n{y_c!r}\n")
    side = {"frame": "world ENU, metres", "x_left_m": georef.x_left_m, "y_top_m": georef.y_top_m,
            "pixel_m": gsd_m, "width_px": shape[1], "height_px": shape[0], "bbox_m": [float(v) for v in bbox_m],
            "t_s": t_s, **(metadata or {})}
    path.with_suffix(".json").write_text(json.dumps(side, indent=2, sort_keys=True) + "\n")
    return path, georef, shape
