"""Shared fixtures of the terrain tests: every registered kind, buildable cheaply."""

from __future__ import annotations

import pytest

from terrains import TERRAIN_KINDS, TerrainSection, make_terrain

#: parameters a kind needs to be built in a test (dem needs a height map: matplotlib's USGS sample)
KIND_PARAMS = {"dem": {"heights": "mpl-sample:jacksboro_fault_dem.npz"}, "water": {"shoreline": True,
                                                                                    "shore_y_m": 10.0}}


def build(kind: str, seed: int = 5, texel_m: float = 0.05, **params):
    return make_terrain(TerrainSection(kind=kind, seed=seed, params={**KIND_PARAMS.get(kind, {}), **params}),
                        texel_m=texel_m)


@pytest.fixture(params=sorted(TERRAIN_KINDS))
def kind(request) -> str:
    return request.param


@pytest.fixture
def make():
    """make(kind, seed=5, texel_m=0.05, **params) -> Terrain, with the params the kind needs."""
    return build
