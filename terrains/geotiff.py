"""Minimal GeoTIFF georeferencing with tifffile: write and read north-up rasters in a local metric frame.

Georeferencing uses the three GeoTIFF tags every GIS reads: ModelPixelScaleTag (33550),
ModelTiepointTag (33922, raster pixel (0, 0) corner -> world x, y) and GeoKeyDirectoryTag (34735).
The CRS is declared as user-defined projected, metres, PixelIsArea: the harness's world is a local
ENU tangent plane with no geodetic datum, and saying more would be a lie. The harness's own
metadata (terrain, seed, bbox) goes into ImageDescription as JSON.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

TAG_PIXEL_SCALE = 33550
TAG_TIEPOINT = 33922
TAG_GEOKEYS = 34735
TAG_GEOASCII = 34737

CITATION = "vo-harness local ENU (x east, y north, metres) tangent plane|"


@dataclass(frozen=True)
class GeoRef:
    """North-up raster georeferencing: the world (x, y) of the raster's top-left corner and the pixel
    size in metres. Pixel (row r, col c) covers x in [x_left + c*px, x_left + (c+1)*px) and
    y in (y_top - (r+1)*py, y_top - r*py]; its centre is at half-pixel offsets."""

    x_left_m: float
    y_top_m: float
    pixel_x_m: float
    pixel_y_m: float

    def pixel_centres(self, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """(ny, nx) -> x (nx,) and y (ny,) of pixel centres, metres (y decreasing)."""
        ny, nx = shape
        return (self.x_left_m + (np.arange(nx) + 0.5) * self.pixel_x_m,
                self.y_top_m - (np.arange(ny) + 0.5) * self.pixel_y_m)


def _geokeys() -> tuple[int, ...]:
    citation_len = len(CITATION)
    keys = [
        (1024, 0, 1, 1),        # GTModelTypeGeoKey = ModelTypeProjected
        (1025, 0, 1, 1),        # GTRasterTypeGeoKey = RasterPixelIsArea
        (1026, TAG_GEOASCII, citation_len, 0),  # GTCitationGeoKey
        (3072, 0, 1, 32767),    # ProjectedCSTypeGeoKey = user-defined
        (3076, 0, 1, 9001),     # ProjLinearUnitsGeoKey = metre
    ]
    out = [1, 1, 0, len(keys)]
    for k in keys:
        out.extend(k)
    return tuple(out)


def write_geotiff(path: str | os.PathLike, data: np.ndarray | Iterable[np.ndarray], shape: tuple[int, ...],
                  dtype, georef: GeoRef, metadata: dict | None = None, tile_px: int | None = None) -> Path:
    """Write a georeferenced raster; atomically (a temporary name, then a rename).

    data: the (ny, nx[, bands]) array, or an iterator of (tile_px, tile_px[, bands]) tiles in row-major
    order when ``tile_px`` is given (so a large orthophoto never sits in memory whole).
    """
    import tifffile

    path = Path(path)
    extratags = [
        (TAG_PIXEL_SCALE, "d", 3, (georef.pixel_x_m, georef.pixel_y_m, 0.0), False),
        (TAG_TIEPOINT, "d", 6, (0.0, 0.0, 0.0, georef.x_left_m, georef.y_top_m, 0.0), False),
        (TAG_GEOKEYS, "H", len(_geokeys()), _geokeys(), False),
        (TAG_GEOASCII, "s", 0, CITATION, False),
    ]
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent if str(path.parent) else ".")
    os.close(fd)
    try:
        photometric = "rgb" if len(shape) == 3 and shape[2] in (3, 4) else "minisblack"
        tifffile.imwrite(tmp, data, shape=shape, dtype=dtype, photometric=photometric,
                         tile=(tile_px, tile_px) if tile_px else None, compression="zlib",
                         description=json.dumps(metadata or {}, sort_keys=True), extratags=extratags,
                         metadata=None)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def read_geotiff(path: str | os.PathLike) -> tuple[np.ndarray, GeoRef | None, dict]:
    """-> (raster (ny, nx[, bands]), its GeoRef or None when untagged, the JSON description or {})."""
    import tifffile

    with tifffile.TiffFile(path) as tif:
        page = tif.pages[0]
        data = page.asarray()
        tags = page.tags
        georef = None
        if TAG_PIXEL_SCALE in tags and TAG_TIEPOINT in tags:
            sx, sy = tags[TAG_PIXEL_SCALE].value[:2]
            i, j, _, x, y, _ = tags[TAG_TIEPOINT].value[:6]
            georef = GeoRef(float(x) - float(i) * float(sx), float(y) + float(j) * float(sy), float(sx), float(sy))
        meta = {}
        desc = page.description
        if desc:
            try:
                meta = json.loads(desc)
            except ValueError:
                meta = {}
    return data, georef, meta
