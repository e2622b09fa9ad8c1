"""The lightmap's resolution apart from the solve's spacing: what a texel holds, how many texels a
surface gets, and each object's lightmap scale."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from radiosity_addon import scenes
from radiosity_addon.bake import bake
from radiosity_addon.lightmaps.atlas import parametrize
from radiosity_addon.lightmaps.receivers import texel_receivers
from radiosity_addon.preparation.checks import surface_area
from radiosity_addon.scene import NO_CORNER, Lamp, Scene, Surface
from radiosity_addon.settings import BakeInputError, BakeSettings

HALF, GAP = 0.25, 0.02  # the demo box's light: 0.5 wide, 2 cm below the ceiling, glowing on both sides
EXITANCE = np.pi * np.array([40.0, 34.0, 26.0])


def panel_room() -> tuple[Scene, np.ndarray]:
    """A closed 2 x 2 x 2 room whose light panel hangs GAP below the ceiling, emitting from both
    faces (as Blender's mesh emission does); the panel's corners."""
    left, right, front, back, floor, ceiling = scenes.box_faces((-1, -1, 0), (1, 1, 2), inward=True)
    z = 2.0 - GAP
    panel = np.array([[-HALF, -HALF, z], [-HALF, HALF, z], [HALF, HALF, z], [HALF, -HALF, z]])
    room = scenes._polygon_soup("room", [left, right, front, back, floor, ceiling], [(0.73,) * 3] * 6, [(0.0,) * 3] * 6)
    light = scenes._polygon_soup("light", [panel], [(0.78,) * 3], [tuple(EXITANCE)])
    return Scene([room, replace(light, emission_sides=2)]), panel


def brute_force_factor(point: np.ndarray, normal: np.ndarray, polygon: np.ndarray, cells: int = 400) -> float:
    """Lambert's point-to-rectangle factor by the midpoint rule over cells x cells pieces, independent
    of the engine's contour integral: cos_r cos_e / (pi d^2) dA, the emitter's cosine taken from
    its plane's normal."""
    origin, u, v = polygon[0], polygon[1] - polygon[0], polygon[3] - polygon[0]
    t = (np.arange(cells) + 0.5) / cells
    a, b = np.meshgrid(t, t)
    pieces = origin + a.reshape(-1, 1) * u + b.reshape(-1, 1) * v
    offset = pieces - point
    d2 = (offset**2).sum(axis=1)
    emitter_normal = np.cross(u, v) / np.linalg.norm(np.cross(u, v))
    cos_r = np.clip(offset @ normal, 0.0, None) / np.sqrt(d2)
    cos_e = np.abs(offset @ emitter_normal) / np.sqrt(d2)
    return float((cos_r * cos_e / (np.pi * d2)).sum() * np.linalg.norm(np.cross(u, v)) / cells**2)


def test_a_texel_holds_the_light_at_its_centre_even_at_a_sharp_edge():
    """The ceiling over the panel: its light falls from full to almost nothing within a texel of the
    panel's footprint. Each texel holds the direct light at its centre, so the texels at the
    footprint's corners and just outside it read what that point receives (a brute-force
    quadrature of the panel, 400 x 400 pieces: under 0.1% error at 1 cm from it), never the
    mean of a larger piece of ceiling."""
    scene, panel = panel_room()
    settings = BakeSettings(spacing=0.2, texel_size=0.02, interreflection="off", store="irradiance")
    lightmap = bake(scene, settings).lightmaps[0]
    ceiling = scene.surfaces[0]
    patch = 5
    corners = ceiling.positions[ceiling.patch_corners[patch]]
    uv = lightmap.uv[patch]
    # texel centres of the ceiling near the footprint's corner (x, y in [0.15, 0.35])
    size = np.array([lightmap.width, lightmap.height])
    checked = 0
    for x in np.arange(0.15, 0.35, 0.011):
        for y in np.arange(0.15, 0.35, 0.013):
            s, t = (x - corners[0, 0]) / (corners[1, 0] - corners[0, 0]), (y - corners[0, 1]) / (corners[3, 1] - corners[0, 1])
            st = (uv[0] + s * (uv[1] - uv[0]) + t * (uv[3] - uv[0])) * size - 0.5
            ix, iy = np.rint(st).astype(int)
            centre_uv = (np.array([ix, iy]) + 0.5) / size
            s, t = np.linalg.solve(np.stack([uv[1] - uv[0], uv[3] - uv[0]], axis=1), centre_uv - uv[0])
            point = corners[0] + s * (corners[1] - corners[0]) + t * (corners[3] - corners[0])
            if abs(abs(point[0]) - HALF) < 0.005 or abs(abs(point[1]) - HALF) < 0.005:
                continue  # a centre on the footprint's edge line, where the quadrature is slowest
            exact = brute_force_factor(point, np.array([0.0, 0.0, -1.0]), panel) * EXITANCE
            got = np.pi * lightmap.pixels[iy, ix, :3]
            np.testing.assert_allclose(got, exact, rtol=2e-3, atol=1e-6 * EXITANCE.max())
            checked += 1
    assert checked > 100


def soup(name: str, triangles: np.ndarray) -> Surface:
    corners = np.concatenate([np.arange(3 * len(triangles)).reshape(-1, 3), np.full((len(triangles), 1), NO_CORNER)], axis=1)
    return Surface(name, triangles.reshape(-1, 3), corners, 0.5, 0.0)


def chips(count: int, size: float, seed: int = 0) -> Surface:
    """`count` separate little triangles (a decimated scan's soup: every one its own chart)."""
    rng = np.random.default_rng(seed)
    centres = rng.uniform(-5, 5, (count, 3))
    shape = rng.normal(size=(count, 3, 3)) * size
    return soup("chips", centres[:, None, :] + shape)


@pytest.mark.parametrize("texel", [0.05, 0.2])
def test_a_surface_of_many_small_charts_gets_texels_for_its_area(texel):
    """3,000 separate chips, each a few texels or less: xatlas stretches every chart to whole texels
    (a chip a tenth of a texel wide becomes a texel wide), which gave such a surface 1.5 times the
    texels its area needs; shrunk back, it holds its area over the texel size squared plus one
    texel for each chart too small to hold a texel centre of its own."""
    surface = chips(3000, 0.08)
    uv, size = parametrize(surface, texel, 2)
    texels = len(texel_receivers(replace(surface, lightmap_uv=uv, lightmap_size=size), 0))
    by_area = float(surface_area(surface).sum()) / texel**2
    subtexel = int((surface_area(surface) < texel**2).sum())
    assert by_area <= texels <= 1.2 * by_area + subtexel


def test_the_lightmap_scale_multiplies_an_objects_density():
    """A floor at lightmap scale 2 gets four times the texels of one at scale 1 (within the chart
    borders' row and column), and the bake reports each atlas."""
    floor = scenes.quad_surface("floor", [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], 0.5, 0.0)
    sun = Lamp("sun", "sun", power=3.0, direction=np.array([0.3, 0.1, -1.0]) / np.sqrt(1.1))
    settings = BakeSettings(spacing=0.5, texel_size=0.05)
    plain = bake(Scene([floor], [sun]), settings).report
    hero = bake(Scene([replace(floor, lightmap_scale=2.0)], [sun]), settings).report
    assert plain.atlases[0]["texel_size"] == pytest.approx(0.05) and hero.atlases[0]["texel_size"] == pytest.approx(0.025)
    assert hero.texel_count == pytest.approx(4 * plain.texel_count, rel=0.05)
    for report in (plain, hero):
        atlas = report.atlases[0]
        assert atlas["width"] * atlas["height"] >= atlas["texels"] >= atlas["texels_by_area"]
        assert report.texel_size == pytest.approx(0.05)


@pytest.mark.parametrize("scale", [0.0, -1.0, float("nan")])
def test_a_bad_lightmap_scale_is_refused_naming_the_object(scale):
    floor = scenes.quad_surface("floor", [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], 0.5, 0.0)
    scene = Scene([replace(floor, lightmap_scale=scale)], [Lamp("sun", "sun", power=3.0, direction=(0, 0, -1.0))])
    with pytest.raises(BakeInputError, match="object 'floor'.*lightmap scale"):
        bake(scene, BakeSettings(spacing=0.5, texel_size=0.05))


@pytest.mark.parametrize("sided", [False, True])
@pytest.mark.parametrize("lattice", [False, True])
def test_gathering_rays_land_on_the_nearest_element_facing_back(lattice, sided):
    """Where a gathering texel's ray lands, it takes the element nearest the landing point among
    those within the radius that face back along the ray, the lowest-numbered of equals (a regular
    lattice makes many equal); given the side each ray meets, the nearest of those facing within
    ~45 degrees of that side's normal if there is one, else the nearest of the rest: the grid search
    agrees with every pair measured."""
    from types import SimpleNamespace

    from radiosity_addon.lightmaps.texel_light import NORMAL_COS, nearest_facing_back

    class Elements(SimpleNamespace):
        def __len__(self) -> int:
            return len(self.position)

    rng = np.random.default_rng(3)
    if lattice:  # elements and landing points on one grid: distances tie exactly
        grid = np.stack(np.meshgrid(*[np.arange(6.0)] * 3, indexing="ij"), axis=-1).reshape(-1, 3) * 0.5
        position, points = grid, grid[rng.integers(0, len(grid), 400)] + 0.25
    else:
        position, points = rng.uniform(0, 4, (600, 3)), rng.uniform(-0.5, 4.5, (3000, 3))
    normal = rng.normal(size=(len(position), 3))
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    directions = rng.normal(size=(len(points), 3))
    radius = 0.7
    sides = None
    if sided:
        sides = rng.normal(size=(len(points), 3))
        sides /= np.linalg.norm(sides, axis=1, keepdims=True)
    ray, cols = nearest_facing_back(points, directions, Elements(position=position, normal=normal), radius, sides)
    distance2 = np.sum((points[:, None] - position[None]) ** 2, axis=2)
    allowed = (directions @ normal.T < 0) & (distance2 < radius * radius)
    if sided:  # those facing the side's way, where a ray has any
        facing = allowed & (sides @ normal.T > NORMAL_COS)
        allowed = np.where(facing.any(axis=1, keepdims=True), facing, allowed)
        assert 0.05 * len(points) < facing.any(axis=1).sum() < 0.95 * allowed.any(axis=1).sum()
    expected = {i: int(np.flatnonzero(allowed[i] & (distance2[i] == distance2[i][allowed[i]].min()))[0])
                for i in range(len(points)) if allowed[i].any()}
    assert len(expected) > 0.5 * len(points)
    assert dict(zip(ray.tolist(), cols.tolist())) == expected and len(ray) == len(expected)
