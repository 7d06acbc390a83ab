"""`water`: open water whose surface moves, so features do not persist from frame to frame.

Wind ripples and specular sun glints are redrawn for every animation phase (the kind is
``dynamic``; consecutive frames at 30 FPS show consecutive phases), over a dark, nearly uniform
body of water. With ``shoreline: true`` a meandering shore runs east-west near ``shore_y_m`` with
boreal land (this project's ``boreal`` kind, same seed) to the north: the only persistent features.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from terrains import noise
from terrains.base import KindParams, Sample, SampleGrid, Terrain
from terrains.boreal import BorealParams, BorealTerrain
from terrains.shading import mix, rgb, to_uint8


class WaterParams(KindParams):
    """Parameters for ``kind: water``."""

    wind_mps: float = Field(4.0, ge=0.0, le=25.0, description="wind speed: ripple strength and glint count")
    glint_density: float = Field(0.5, ge=0.0, le=1.0, description="share of the possible sun glints shown")
    shoreline: bool = Field(False, description="a shore with boreal land to the north")
    shore_y_m: float = Field(250.0, description="mean northing of the shoreline, metres")


DEEP = rgb(0.06, 0.11, 0.14)
SKY = rgb(0.30, 0.36, 0.42)
BEACH = rgb(0.58, 0.54, 0.45)

S_SHORE, S_RIPPLE, S_GLINT, S_SWELL = range(1, 5)
SHORE_RAMP_M = 40.0


class WaterTerrain(Terrain):
    """Lake or sea surface at z = 0 (optionally with a shore); see the module docstring."""

    Params = WaterParams
    dynamic = True
    n_phases = 4

    def __init__(self, params: WaterParams | None = None, *, seed: int = 0, texel_m: float = 0.05) -> None:
        super().__init__(params, seed=seed, texel_m=texel_m)
        p = self.params
        self.land = BorealTerrain(BorealParams(lake_share=0.0, bog_share=0.02), seed=seed, texel_m=texel_m) \
            if p.shoreline else None
        self.max_object_height_m = self.land.max_object_height_m if self.land else 0.5
        self.relief_slack_m = 2.0 + (self.land.params.relief_m * 2.5 if self.land else 0.0)

    def shore_distance_m(self, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
        """Signed northing above the shoreline (positive on land), metres; broadcastable inputs."""
        x, y = np.broadcast_arrays(np.asarray(x_m, np.float64), np.asarray(y_m, np.float64))
        zero = np.zeros_like(x)
        meander = (np.float32(35.0) * noise.value_noise_points(x, zero, 180.0, self.seed, S_SHORE)
                   + np.float32(9.0) * noise.value_noise_points(x, zero, 37.0, self.seed, S_SHORE + 7))
        return y - (self.params.shore_y_m + meander.astype(np.float64))

    def _land_height(self, x, y, d):
        base = np.asarray(self.land.height_m(x, y), dtype=np.float64) + 2.5 * self.land.params.relief_m
        return 0.4 + np.clip(d / SHORE_RAMP_M, 0.0, 1.0) * np.maximum(base, 0.0)

    def height_m(self, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
        """0 over water; on land (shoreline only) the boreal ground raised above the shore."""
        x, y = np.broadcast_arrays(np.asarray(x_m, np.float64), np.asarray(y_m, np.float64))
        if self.land is None:
            return np.zeros(x.shape)
        d = self.shore_distance_m(x, y)
        return np.where(d > 0.0, self._land_height(x, y, d), 0.0)

    def sample(self, grid: SampleGrid) -> Sample:
        p = self.params
        s = grid.spacing_m
        ny, nx = grid.shape
        x, y = grid.x_m, grid.y_m
        # the water, one image per phase: wind ripples (elongated across the wind) and glints
        strength = np.float32(0.25 + 0.08 * min(p.wind_mps, 12.0))
        glint_p = np.float32(0.006 * p.glint_density * min(p.wind_mps / 4.0, 2.5))
        swell = noise.fbm_grid(x, y / 3.0, *noise.octaves(2.0, 16.0, 0.7), s, self.seed, S_SWELL)
        phases = np.empty((self.n_phases, ny, nx, 3), dtype=np.float32)
        for k in range(self.n_phases):
            ripple = noise.fbm_grid(x / 2.5, y, *noise.octaves(0.1, 1.6, 0.8), s / 2.5, self.seed, S_RIPPLE * 16 + k)
            facet = np.clip(np.float32(0.5) + strength * ripple + np.float32(0.15) * swell, 0.0, 1.0)
            colour = DEEP + SKY * (np.float32(0.12) + np.float32(0.35) * facet * facet)[..., None]
            u = noise.grain_grid(grid.gx, grid.gy, self.seed, S_GLINT * 1000 + k * 16 + grid.step)
            glint = (u * np.float32(0.5) + np.float32(0.5) < glint_p) & (ripple > np.float32(0.05))
            colour[glint] = np.float32(0.97)
            phases[k] = colour
        surface = np.zeros((ny, nx), dtype=np.float32)
        if self.land is not None:
            d = self.shore_distance_m(x[None, :], y[:, None])
            if np.any(d > -2.0):
                land = self.land.sample(grid)
                on_land = d > 0.0
                land_rgb = land.rgb[0].astype(np.float32) / np.float32(255.0)
                beach = noise.ramp(d.astype(np.float32), 0.0, 6.0)
                land_rgb = mix(BEACH, land_rgb, beach)
                phases[:, on_land] = land_rgb[on_land]
                raised = np.maximum(land.surface_m.astype(np.float64) + 2.5 * self.land.params.relief_m, 0.0)
                surface = np.where(on_land, 0.4 + np.clip(d / SHORE_RAMP_M, 0.0, 1.0) * raised, 0.0).astype(np.float32)
        return Sample(surface, to_uint8(phases))
