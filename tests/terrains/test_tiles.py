"""Every kind: tiles are deterministic bit for bit (across instances and processes), seamless at their
edges (equal heights and texels on shared samples), shaped as documented, and consistent with height_m."""

import json
import subprocess
import sys

import numpy as np
import pytest

from terrains.base import TileKey

KEYS = [TileKey(0, 3, -2), TileKey(0, 4, -2), TileKey(0, 3, -1)]


def _digests_in_subprocess(kinds: list[str]) -> dict:
    code = (
        "import json, sys\n"
        "sys.path.insert(0, 'tests/terrains')\n"
        "from conftest import build\n"
        "from terrains.base import TileKey\n"
        f"print(json.dumps({{k: build(k).tile(TileKey(0, 3, -2)).digest() for k in {kinds!r}}}))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=300)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_tiles_shapes_determinism_and_seams(kind, make):
    t = make(kind)
    a, east, north = (t.tile(k) for k in KEYS)
    n, m = t.tile_texels, t.tile_quads
    p = t.n_phases
    assert a.rgb.shape == (p, n + 1, n + 1, 3) and a.rgb.dtype == np.uint8
    assert a.heights_m.shape == (m + 1, m + 1) and a.heights_m.dtype == np.float32
    assert np.isfinite(a.heights_m).all()
    # determinism: the same tile again, and from a fresh instance
    assert t.tile(KEYS[0]).digest() == a.digest() == make(kind).tile(KEYS[0]).digest()
    assert make(kind, seed=6).tile(KEYS[0]).digest() != a.digest()
    # seams: the east edge of a is the west edge of its eastern neighbour, texels and heights alike
    assert np.array_equal(a.rgb[:, :, -1], east.rgb[:, :, 0])
    assert np.array_equal(a.heights_m[:, -1], east.heights_m[:, 0])
    assert np.array_equal(a.rgb[:, 0], north.rgb[:, -1])  # north-up: a's top row is the north tile's bottom
    assert np.array_equal(a.heights_m[0], north.heights_m[-1])
    # dynamic kinds change between phases; static ones have one
    if t.dynamic:
        assert p > 1 and not np.array_equal(a.rgb[0], a.rgb[1])
    else:
        assert p == 1


def test_coarse_levels_are_seamless(kind, make):
    t = make(kind)
    a, b = t.tile(TileKey(3, 0, 0)), t.tile(TileKey(3, 1, 0))
    assert np.array_equal(a.rgb[:, :, -1], b.rgb[:, :, 0]) and np.array_equal(a.heights_m[:, -1], b.heights_m[:, 0])


def test_height_m_is_vectorised_and_under_the_surface(kind, make):
    t = make(kind)
    h = t.height_m(np.linspace(0, 50, 7)[None, :], np.linspace(-30, 20, 4)[:, None])
    assert h.shape == (4, 7) and h.dtype == np.float64 and np.isfinite(h).all()
    assert np.ndim(t.height_m(1.0, 2.0)) == 0
    tile = t.tile(KEYS[0])
    m = t.tile_quads
    xs = tile.x0_m + np.arange(m + 1) * tile.size_m / m
    ys = tile.y0_m + tile.size_m - np.arange(m + 1) * tile.size_m / m
    ground = t.height_m(xs[None, :], ys[:, None])
    # the mesh surface is the bare ground plus canopy and roofs: never (much) below the ground
    assert (tile.heights_m >= ground - 0.05).all()
    lo, hi = t.height_bounds_m(tile.x0_m, tile.y0_m, tile.x0_m + tile.size_m, tile.y0_m + tile.size_m)
    assert lo <= tile.heights_m.min() and tile.heights_m.max() <= hi


def test_tiles_are_identical_across_processes(make):
    from terrains import TERRAIN_KINDS

    kinds = sorted(TERRAIN_KINDS)
    here = {k: make(k).tile(KEYS[0]).digest() for k in kinds}
    assert _digests_in_subprocess(kinds) == here


def test_phase_sequence_never_repeats_a_frame(make):
    t = make("water")
    phases = [t.phase_at(i / 30.0) for i in range(400)]
    assert all(a != b for a, b in zip(phases, phases[1:]))
    assert set(phases) == set(range(t.n_phases))
    assert phases[:8] != phases[8:16]  # not a short cycle
    assert make("boreal").phase_at(3.7) == 0


@pytest.mark.parametrize("level", [0, 2])
def test_sample_grid_upsampling_is_exact_for_linear_fields(level):
    from terrains.base import SampleGrid

    g = SampleGrid.block(-37, 100, 60, 45, 0.05 * 2 ** level)
    c = g.coarse(8)

    def plane(grid):
        return (grid.x_m[None, :] * 2 - grid.y_m[:, None] * 3 + 1).astype(np.float32)

    np.testing.assert_allclose(g.upsample(c, plane(c)), plane(g), atol=2e-4)
