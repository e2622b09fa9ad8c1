"""The engine on real geometry: thin chains, slivers, any scale and position, back-to-back walls,
concave and twisted quads, zero-area faces. Every bake here also checks that no NaN, Inf or negative
value reaches a lightmap.

Truths used: a closed furnace (every surface emitting E and reflecting rho alike) has B = E / (1 - rho)
everywhere whatever its shape, and absorbs exactly what it emits; light reaches a closed room only
from inside it; a bake depends on neither the scene's units nor its position.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from radiosity_addon import scenes
from radiosity_addon.bake import bake
from radiosity_addon.elements.sampling import ElementSet, place_elements
from radiosity_addon.geometry import clip_polygons, triangle_normals
from radiosity_addon.lightmaps.atlas import cover_texels, parametrize
from radiosity_addon.preparation.checks import surface_area
from radiosity_addon.preparation.prepare import prepare
from radiosity_addon.scene import Scene, Surface
from radiosity_addon.settings import BakeSettings
from radiosity_addon.solvers.assembly import factor_matrix
from radiosity_addon.solvers.kernel import ShotKernel
from radiosity_addon.solvers.solver import solve
from radiosity_addon.solvers.stop import StopRule
from radiosity_addon.transport.form_factors import point_polygon
from radiosity_addon.transport.visibility import Visibility

RHO, E = 0.5, 1.0
FURNACE_B = E / (1.0 - RHO)
FURNACE_BOUND = 0.01  # the engine tests' furnace bound: every VPL within 1% of E / (1 - rho)

# ----------------------------------------------------------------------------------------------
# Helpers


def assert_clean(result) -> None:
    """No NaN, Inf or negative value in any lightmap or VPL radiosity."""
    for lightmap in result.lightmaps:
        if lightmap is not None:
            assert np.isfinite(lightmap.pixels).all() and (lightmap.pixels >= 0).all(), lightmap.name
    assert np.isfinite(result.element_radiosity).all() and (result.element_radiosity >= 0).all()


def moved(scene: Scene, scale: float = 1.0, offset=(0.0, 0.0, 0.0)) -> Scene:
    """The scene scaled about the origin, then moved by `offset` (float64, as a caller gives it)."""
    offset = np.asarray(offset, dtype=np.float64)
    return Scene([replace(s, positions=s.positions * scale + offset) for s in scene.surfaces], scene.lamps, scene.sky)


def furnace(extra: list[Surface], spacing: float | None = None, floor: Surface | None = None) -> Scene:
    """The unit furnace cube (xatlas UVs unless `spacing`), its floor optionally replaced, plus extra
    closed objects that emit and reflect like it."""
    cube = scenes.furnace_cube(RHO, E, spacing=spacing or 1 / 8, exact_uv=spacing is not None).surfaces
    if floor is not None:
        cube = cube[:4] + [floor] + cube[5:]
    return Scene(cube + extra)


def texel_exact_solve(scene: Scene, spacing: float, threshold: float = 1e-5):
    """The texel-exact solve of a scene as bake() runs it (one VPL per texel through each surface's
    atlas, every triangle an occluder), whatever the surfaces' patch counts: (VPLs, kernel, result)."""
    parts = []
    for index, surface in enumerate(scene.surfaces):
        if surface.lightmap_uv is None:
            uv, size = parametrize(surface, spacing, 2)
            surface = replace(surface, lightmap_uv=uv, lightmap_size=size)
        parts.append(place_elements(surface, index))
    elements = ElementSet.concatenate(parts)
    tris, patch, first = scene.triangles()
    kernel = ShotKernel(elements, Visibility(tris, None, patch), patch_ids=first[elements.surface] + elements.patch)
    result = solve(kernel, kernel.elements.reflectance, kernel.elements.emission, StopRule(power_threshold=threshold))
    return kernel.elements, kernel, result


def torus(major: float, minor: float, centre, u, v, segments: int = 12, sides: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """Positions and outward quads of a torus about `centre` in the plane of unit axes u, v."""
    centre, u, v = (np.asarray(x, dtype=np.float64) for x in (centre, u, v))
    w = np.cross(u, v)
    a = 2 * np.pi * np.arange(segments) / segments
    b = 2 * np.pi * np.arange(sides) / sides
    ring = np.cos(a)[:, None] * u + np.sin(a)[:, None] * v
    positions = (centre + (major + minor * np.cos(b))[None, :, None] * ring[:, None, :]
                 + minor * np.sin(b)[None, :, None] * w).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(segments), np.arange(sides), indexing="ij")

    def k(i, j):
        return (i % segments) * sides + j % sides

    return positions, np.stack([k(i, j), k(i + 1, j), k(i + 1, j + 1), k(i, j + 1)], axis=-1).reshape(-1, 4)


def chain(links: int, major: float = 0.02, minor: float = 0.005, origin=(0.5, 0.5, 0.2)) -> Surface:
    """A hanging chain: tori along z, every other one turned 90 degrees, each through its neighbours'
    holes without touching them (pitch 1.8 (major - minor): 3 mm of clearance)."""
    pitch = 1.8 * (major - minor)
    positions, quads = [], []
    for n in range(links):
        centre = np.asarray(origin) + [0.0, 0.0, n * pitch]
        p, q = torus(major, minor, centre, (0, 0, 1), (1, 0, 0) if n % 2 == 0 else (0, 1, 0))
        quads.append(q + sum(len(x) for x in positions))
        positions.append(p)
    return Surface("chain", np.concatenate(positions), np.concatenate(quads), RHO, E)


def twisted_bar(turns: float, segments: int = 4, half: float = 0.1, length: float = 0.8, origin=(0.5, 0.5, 0.1)) -> Surface:
    """A closed square bar along z twisted by `turns` turns over `segments` rings (a twist modifier):
    its side quads fold along their diagonal."""
    square = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
    rings = []
    for z in np.linspace(0.0, length, segments + 1):
        a = 2 * np.pi * turns * z / length
        xy = square @ np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])
        rings.append(np.column_stack([xy + origin[:2], np.full(4, origin[2] + z)]))
    quads = [[i * 4 + k, i * 4 + (k + 1) % 4, i * 4 + (k + 1) % 4 + 4, i * 4 + k + 4] for i in range(segments) for k in range(4)]
    top = 4 * segments
    quads += [[3, 2, 1, 0], [top, top + 1, top + 2, top + 3]]
    return Surface("twisted bar", np.concatenate(rings), np.array(quads), RHO, E)


def fold_degrees(surface: Surface) -> float:
    """Largest angle between the two triangles' normals of any quad of the surface."""
    tris, _ = surface.triangles()
    normal, _ = triangle_normals(surface.positions[tris])
    count = surface.patch_count
    cos = np.einsum("td,td->t", normal[:count][surface.is_quad], normal[count:])
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))).max())


# ----------------------------------------------------------------------------------------------
# Thin chains and slivers


def test_clipping_and_factors_take_an_empty_batch():
    """No polygons in, no polygons out (the reshape of an empty batch used to fail)."""
    for dim in (2, 3):
        out, count = clip_polygons(np.zeros((0, 8, dim)), np.zeros(0, dtype=np.int64), np.zeros((0, 8)))
        assert out.shape == (0, 9, dim) and count.shape == (0,)
    assert point_polygon(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 4, 3))).shape == (0,)


def test_chain_of_links_smaller_than_a_texel_places_one_vpl_per_face():
    """A chain of 8 links 5 cm across at 12.5 cm texels: xatlas packs its 576 faces into charts no
    texel centre falls on (the case that crashed VPL placement). Every face with an area then gets
    one VPL at its centroid, and the VPLs stand for exactly the chain's area (regions are rescaled
    to their area: exact to rounding)."""
    links = chain(8)
    uv, size = parametrize(links, 1 / 8, 2)
    sampled = replace(links, lightmap_uv=uv, lightmap_size=size)
    assert len(cover_texels(sampled).texel) == 0
    elements = place_elements(sampled, 0)
    assert len(elements) == links.patch_count
    assert np.isfinite(elements.position).all() and np.isfinite(elements.footprint).all()
    assert elements.area.sum() == pytest.approx(surface_area(links).sum(), rel=1e-12)


def test_chain_in_a_furnace():
    """Three interlocking links in the furnace (texel-aligned cube), solved texel-exact with one VPL
    per link face: the closed scene absorbs what it emits, and every VPL of the cube holds
    E / (1 - rho), within the furnace bound. (The links' own VPLs stand for whole curved faces of
    tori 5 cm across, 4-8% off: the sampling's resolution, not a robustness matter.)"""
    elements, _, result = texel_exact_solve(furnace([chain(3)], spacing=1 / 8), 1 / 8)
    assert np.isfinite(result.radiosity).all() and (result.radiosity >= 0).all()
    error = np.abs(result.radiosity[:, 0] / FURNACE_B - 1.0)
    assert error[elements.surface < 6].max() <= FURNACE_BOUND
    absorbed = float(elements.area @ ((1.0 - RHO) * result.radiosity[:, 0]))
    assert absorbed == pytest.approx(float(elements.area @ elements.emission[:, 0]), rel=FURNACE_BOUND)


def test_chain_hanging_in_the_cornell_box_bakes_cleanly():
    """The chain (links smaller than a texel) in the lit Cornell box, default settings: the bake
    converges and writes only finite, non-negative values."""
    chain_surface = replace(chain(8, origin=(0.0, 0.0, 1.0)), emission=np.zeros((1, 3)))
    scene = Scene(scenes.cornell_box().surfaces + [chain_surface])
    result = bake(scene, BakeSettings(spacing=0.34, threshold=1e-3))
    assert result.report.converged
    assert_clean(result)


def sliver_floor() -> Surface:
    """The unit floor (facing up) cut into slivers: a fan of 16 needles from corner (0, 0) to the far
    edge x = 1 (aspect up to 16), a strip 1e-5 wide along y = 1 as two needles (aspect 1e5), a strip
    1e-9 wide (under a millionth of a texel: left out of the atlas), a zero-area triangle and a
    quad with two equal corners; together they tile the floor exactly."""
    w5, w9 = 1e-5, 1e-9
    top = 1.0 - w5 - w9
    ys = np.linspace(0.0, top, 17)
    positions = [[0.0, 0.0, 0.0]] + [[1.0, y, 0.0] for y in ys]  # fan: 0, then 1..17 along x = 1
    corners = [[0, k, k + 1, -1] for k in range(1, 17)]
    base = len(positions)
    positions += [[0.0, top, 0.0], [1.0, top + w5, 0.0], [0.0, top + w5, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]]
    corners.append([0, 17, base, -1])  # closes the fan to the strip (a thin triangle along x = 0)
    corners += [[base, 17, base + 1, base + 2], [base + 2, base + 1, base + 3, base + 4]]
    positions += [[0.5, 0.5, 0.0]]
    corners.append([base + 5, base + 5, base + 5, -1])  # zero area
    corners.append([base + 2, base + 1, base + 1, base + 2])  # a quad with two equal corners: no area
    return Surface("sliver floor", np.array(positions), np.array(corners), RHO, E)


def test_slivers_furnace():
    """A furnace whose floor is all slivers (`sliver_floor`): bake() runs, every value is finite and
    non-negative, and every VPL holds E / (1 - rho) within the furnace bound, as on a floor of one
    quad: the slivers tile the floor, and their VPLs stand for exactly its area."""
    floor = sliver_floor()
    assert surface_area(floor).sum() == pytest.approx(1.0, rel=1e-12)
    result = bake(furnace([], floor=floor), BakeSettings(spacing=1 / 8, threshold=1e-5))
    assert not result.report.two_level  # texel-exact: the floor's 21 patches fit its 64 texels
    assert_clean(result)
    assert np.abs(result.element_radiosity / FURNACE_B - 1.0).max() <= FURNACE_BOUND


def test_an_object_under_a_millionth_of_a_texel_names_itself():
    """An object whose faces are all far below a texel (a 1e-10-wide sliver at 12.5 cm texels) has
    no lightmap to make: the error names it and the spacing."""
    thin = Surface("hair", np.array([[0.1, 0.5, 0.3], [0.9, 0.5, 0.3], [0.9, 0.5 + 1e-10, 0.3]]), [[0, 1, 2, -1]], RHO, 0.0)
    with pytest.raises(Exception, match="'hair'.*0.125"):
        parametrize(thin, 1 / 8, 2)


# ----------------------------------------------------------------------------------------------
# Any size, anywhere


def texel_values(surface: Surface, lightmap) -> tuple:
    cover = cover_texels(replace(surface, lightmap_uv=lightmap.uv, lightmap_size=(lightmap.width, lightmap.height)))
    return cover, lightmap.pixels[..., :3].reshape(-1, 3)


def largest_texel_change(surfaces: list[Surface], reference: list, other: list) -> float:
    """Largest |difference| between the two bakes' texels at the same surface points, over the larger
    of the texel's value and its surface's mean (per channel): 0.1% is 0.1% of a texel, or of the
    surface's light where a texel is darker than that. Texels are matched through each bake's own
    atlas (the atlases may place charts differently), and every reference texel must match one."""
    worst = 0.0
    for surface, a, b in zip(surfaces, reference, other):
        if a is None:
            continue
        cover_a, rgb_a = texel_values(surface, a)
        cover_b, rgb_b = texel_values(surface, b)
        st = np.einsum("tk,tkd->td", cover_a.bary, cover_b.corner_st[cover_a.owner])
        x, y = np.rint(st[:, 0]).astype(np.int64), np.rint(st[:, 1]).astype(np.int64)
        assert np.abs(st - np.stack([x, y], axis=1)).max() < 0.05  # the same texel grid on the surface
        index = y * b.width + x
        assert np.isin(index, cover_b.texel).all()
        va, vb = rgb_a[cover_a.texel], rgb_b[index]
        floor = np.maximum(va, va.mean(axis=0))
        worst = max(worst, float((np.abs(va - vb) / floor).max()))
    return worst


def bake_scaled(kind: str, scale: float, offset: float, two_level: str):
    base = scenes.cornell_box() if kind == "cornell" else scenes.furnace_cube(RHO, E, spacing=1 / 4, exact_uv=False)
    scene = moved(base, scale, (offset, -0.5 * offset, 0.3 * offset))
    spacing = (0.34 if kind == "cornell" else 0.25) * scale
    return scene, bake(scene, BakeSettings(spacing=spacing, threshold=1e-5, two_level=two_level))


REFERENCES: dict = {}


def reference_bake(kind: str, two_level: str):
    if (kind, two_level) not in REFERENCES:
        REFERENCES[kind, two_level] = bake_scaled(kind, 1.0, 0.0, two_level)
    return REFERENCES[kind, two_level]


PATHS = [pytest.param("off", id="texel-exact"), pytest.param("on", id="two-level")]


@pytest.mark.parametrize("two_level", PATHS)
@pytest.mark.parametrize("scale, offset", [(1e-6, 0.0), (1e6, 1e7), (1.0, 1e7)], ids=["1e-6", "1e6 at 1e7", "1 at 1e7"])
def test_cornell_box_same_texels_at_any_size_and_position(scale, offset, two_level):
    """The Cornell box from 1e-6 to 1e6 in size, up to 1e7 from the origin (the furnace test adds
    1e-3 and 1e3): the same texels within 0.1% (`largest_texel_change`). Every engine tolerance is relative to the scene or the texel, and
    the scene is recentred in float64 before float32 code sees it, so only rounding differs: the
    converged solves (residual bound 1e-5) differ far below 0.1%. At 1e7 the positions themselves
    are rounded to 1.9e-9, a few 1e-10 of these scenes' size."""
    reference_scene, reference = reference_bake("cornell", two_level)
    scene, result = bake_scaled("cornell", scale, offset, two_level)
    assert_clean(result)
    assert largest_texel_change(reference_scene.surfaces, reference.lightmaps, result.lightmaps) <= 1e-3


@pytest.mark.parametrize("two_level", PATHS)
def test_a_small_scene_far_away_bakes_as_its_float64_positions_at_the_origin(two_level):
    """A 2 mm Cornell box 1e7 from the origin: float64 holds its positions only to 1.9e-9, a
    millionth of its size, which moves texel centres onto or off contact lines and grazing rays,
    so it is not the box at the origin to 0.1%. The engine adds nothing to that: it bakes the same
    texels, within 0.1%, as the same float64 positions moved back to the origin."""
    offset = np.array([1e7, -0.5e7, 0.3e7])
    far = moved(scenes.cornell_box(), 1e-3, offset)
    back = moved(far, 1.0, -offset)
    settings = BakeSettings(spacing=0.34e-3, threshold=1e-5, two_level=two_level)
    result, reference = bake(far, settings), bake(back, settings)
    assert_clean(result)
    assert largest_texel_change(back.surfaces, reference.lightmaps, result.lightmaps) <= 1e-3


@pytest.mark.parametrize("two_level", ["off", "on"], ids=["texel-exact", "two-level"])
def test_furnace_same_texels_at_any_size_and_position(two_level):
    """The furnace cube (xatlas UVs) at 1e-6, 1e-3, 1e3 and 1e6, at the origin and 1e7 away: the same
    texels as at size 1 within 0.1% (`largest_texel_change`), finite and non-negative; texel-exact,
    every VPL also within the furnace bound of E / (1 - rho)."""
    reference_scene, reference = reference_bake("furnace", two_level)
    for scale, offset in [(1e-6, 0.0), (1e-3, 1e7), (1e3, 0.0), (1e6, 1e7)]:
        _, result = bake_scaled("furnace", scale, offset, two_level)
        assert_clean(result)
        assert largest_texel_change(reference_scene.surfaces, reference.lightmaps, result.lightmaps) <= 1e-3
        if two_level == "off":
            assert np.abs(result.element_radiosity / FURNACE_B - 1.0).max() <= FURNACE_BOUND


# ----------------------------------------------------------------------------------------------
# Back-to-back walls


def split_room(x: float = 0.53, right_lamp: float = 0.0, left_lamp: float = 10.0) -> Scene:
    """A closed unit room split at `x` by a zero-thickness wall of two coincident faces with opposite
    normals (one object), a light panel under the ceiling of the left half, optionally one in the
    right half. xatlas UVs: x = 0.53 puts the wall off the texel grid (no texel centre on it)."""
    walls = [scenes.quad_surface(f"wall{k}", f, RHO, 0.0) for k, f in enumerate(scenes.box_faces((0, 0, 0), (1, 1, 1)))]
    lit_side = np.array([[x, 0, 0], [x, 0, 1], [x, 1, 1], [x, 1, 0]], dtype=np.float64)  # faces -x
    split = Surface("split", np.concatenate([lit_side, lit_side[::-1]]), [[0, 1, 2, 3], [4, 5, 6, 7]], RHO, 0.0)
    lamps = [scenes.quad_surface("left lamp", [[0.125, 0.375, 0.99], [0.125, 0.625, 0.99], [0.375, 0.625, 0.99], [0.375, 0.375, 0.99]],
                                 0.0, left_lamp)]
    lamps.append(scenes.quad_surface("right lamp", [[0.7, 0.375, 0.99], [0.7, 0.625, 0.99], [0.9, 0.625, 0.99], [0.9, 0.375, 0.99]],
                                     0.0, right_lamp))
    return Scene(walls + [split] + lamps)


@pytest.mark.parametrize("occlusion", [True, False], ids=["rays", "no rays"])
def test_back_to_back_faces_exchange_nothing(occlusion):
    """The two faces of a zero-thickness wall lie in one plane, facing away from each other. With
    visibility rays every factor between a VPL of one and a VPL of the other is exactly 0, and so
    is every factor between VPLs on the two sides of the wall (the wall blocks every ray across
    it). Without rays each face still sees the other edge-on: its factors are cosines of rounding
    size (1e-16) times a footprint's, at most 1e-12 (they were up to 0.5 when a footprint lying in
    the other's plane counted as covering its whole hemisphere)."""
    scene = split_room()
    parts = []
    for index, surface in enumerate(scene.surfaces):
        uv, size = parametrize(surface, 1 / 8, 2)
        parts.append(place_elements(replace(surface, lightmap_uv=uv, lightmap_size=size), index))
    elements = ElementSet.concatenate(parts)
    tris, patch, first = scene.triangles()
    visibility = Visibility(tris, None, patch) if occlusion else None
    kernel = ShotKernel(elements, visibility, patch_ids=first[elements.surface] + elements.patch)
    matrix = factor_matrix(kernel)
    v = kernel.elements
    wall = np.flatnonzero(v.surface == 6)
    lit, dark = wall[v.normal[wall, 0] < 0], wall[v.normal[wall, 0] > 0]
    assert len(lit) and len(dark)
    between = np.concatenate([matrix[np.ix_(dark, lit)].ravel(), matrix[np.ix_(lit, dark)].ravel()])
    assert between.max() <= (0.0 if occlusion else 1e-12)
    if occlusion:
        left = np.flatnonzero((v.position[:, 0] < 0.53 - 1e-9) & (v.surface != 6))
        right = np.flatnonzero((v.position[:, 0] > 0.53 + 1e-9) & (v.surface != 6))
        assert not matrix[np.ix_(right, np.concatenate([left, lit]))].any()
        assert not matrix[np.ix_(np.concatenate([left, lit]), np.concatenate([right, dark]))].any()


@pytest.mark.parametrize("two_level", ["off", "on"], ids=["texel-exact", "two-level"])
def test_light_behind_a_back_to_back_wall_comes_from_its_own_side_only(two_level):
    """Both halves of the split room have a lamp; the left one is doubled. Light is linear in the
    emission, and only the right lamp reaches the right half, so the right half's texels (its side
    of the wall included) must not change. Each bake stops once the light it can still miss is under
    1e-6 of what was emitted, so the right half's power may differ by at most that much of the
    total: the tolerance on its summed texels is 2e-6 of the whole room's, and every texel must
    agree within 0.1%, far above that."""
    settings = BakeSettings(spacing=1 / 8, threshold=1e-6, two_level=two_level)
    results = [bake(split_room(right_lamp=1.0, left_lamp=left), settings) for left in (10.0, 20.0)]
    for result in results:
        assert_clean(result)
    halves = []
    for result in results:
        values, sides = [], []
        for surface, lightmap in zip(split_room().surfaces, result.lightmaps):
            cover, rgb = texel_values(surface, lightmap)
            point = np.einsum("tk,tkd->td", cover.bary, cover.corner_xyz[cover.owner])
            on_right = point[:, 0] > 0.53 + 1e-6
            if surface.name == "split":
                on_right = cover.patch_of_tri[cover.owner] == 1  # the face facing +x
            values.append(rgb[cover.texel])
            sides.append(on_right)
        halves.append((np.concatenate(values), np.concatenate(sides)))
    (a, right), (b, _) = halves
    assert right.sum() > 50
    assert abs(float(a[right].sum() - b[right].sum())) <= 2e-6 * float(max(a.sum(), b.sum()))
    assert (np.abs(a[right] - b[right]) <= 1e-3 * np.maximum(a[right], a[right].mean(axis=0))).all()


# ----------------------------------------------------------------------------------------------
# Concave and twisted quads


def dart_floor(concave_corner: int) -> Surface:
    """The unit floor as a concave dart (0, 0), (1, 0), (0.3, 0.3), (0, 1), its reflex corner at
    slot `concave_corner`, and the convex quad filling the rest."""
    positions = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.3, 0.3, 0]], dtype=np.float64)
    dart = np.roll([0, 1, 4, 3], concave_corner - 2)
    return Surface(f"dart floor ({concave_corner})", positions, [list(dart), [1, 2, 3, 4]], RHO, E)


@pytest.mark.parametrize("concave_corner", [0, 1, 2, 3])
def test_concave_quads_furnace(concave_corner):
    """A furnace whose floor is a planar concave quad and a convex one: the atlas takes it (no
    "non-planar" refusal), the VPL footprints tile the floor (their areas sum to it, within float32
    UV rounding, 1e-6), and every VPL is within the furnace bound. Clipped to the half-planes of
    the dart's edges, the footprints covered 80% of the floor and VPLs were 38% off."""
    floor = dart_floor(concave_corner)
    prepared = prepare(Scene([floor]))[0].scene.surfaces[0]
    uv, size = parametrize(prepared, 1 / 8, 2)
    elements = place_elements(replace(prepared, lightmap_uv=uv, lightmap_size=size), 0)
    footprint_area = 0.5 * np.linalg.norm(np.cross(elements.footprint, np.roll(elements.footprint, -1, axis=1)).sum(axis=1), axis=1)
    assert footprint_area.sum() == pytest.approx(1.0, abs=1e-6)
    result = bake(furnace([], floor=floor), BakeSettings(spacing=1 / 8, threshold=1e-5))
    assert_clean(result)
    assert np.abs(result.element_radiosity / FURNACE_B - 1.0).max() <= FURNACE_BOUND


def twisted_strip(turns: float, along: int = 12, across: int = 3, length: float = 2.0, width: float = 0.5) -> Surface:
    """A strip along x twisted about its axis by `turns` turns: nearly square quads, folded along
    their diagonal by about 2 pi turns / along."""
    xs, ts = np.linspace(0.0, length, along + 1), np.linspace(-width / 2, width / 2, across + 1)
    positions = np.array([[x, t * np.cos(2 * np.pi * turns * x / length), t * np.sin(2 * np.pi * turns * x / length)] for x in xs for t in ts])

    def k(i, j):
        return i * (across + 1) + j

    quads = [[k(i, j), k(i + 1, j), k(i + 1, j + 1), k(i, j + 1)] for i in range(along) for j in range(across)]
    return Surface("twisted strip", positions, np.array(quads), RHO, 0.0)


@pytest.mark.parametrize("turns", [1.0, 2.0])
def test_twisted_quads_get_one_chart_each(turns):
    """A strip twisted 1 or 2 turns over 12 quads (30 or 60 degrees a quad): xatlas cuts some quads'
    triangles into different charts, and those quads are laid flat in charts of their own. Each
    quad then holds one UV per corner with both triangles mapped without mirroring, and every
    triangle keeps at least the texel density asked for: xatlas only ever stretches a chart to a
    whole number of texels, so its texel-space area is at least (0.999 / spacing)^2 times its area
    (to float32 rounding)."""
    strip = twisted_strip(turns)
    spacing = 0.05
    uv, size = parametrize(strip, spacing, 2)
    tris, patch_of_tri = strip.triangles()
    st = uv[patch_of_tri[:, None], strip.triangle_corner_slots()] * np.array(size)
    signed = 0.5 * ((st[:, 1, 0] - st[:, 0, 0]) * (st[:, 2, 1] - st[:, 0, 1]) - (st[:, 2, 0] - st[:, 0, 0]) * (st[:, 1, 1] - st[:, 0, 1]))
    count = strip.patch_count
    assert (np.sign(signed[:count][strip.is_quad]) == np.sign(signed[count:])).all()
    _, area = triangle_normals(strip.positions[tris])
    assert (np.abs(signed) >= (0.999 / spacing) ** 2 * area * (1 - 1e-4)).all()


@pytest.mark.parametrize("turns", [1 / 3, 1 / 2])
def test_twisted_bar_furnace_balances(turns):
    """A closed bar twisted 1/3 or 1/2 turn over four rings, its side quads folded 46 or 69 degrees
    (xatlas cuts them apart), in the furnace: it bakes, every value finite, and the closed scene
    absorbs what it emits within the furnace bound. Footprints lying flat across such folds hung
    inside the bar: VPLs there received nothing (B = E, 50% off) and the room lost 2% of its power."""
    bar = twisted_bar(turns)
    assert fold_degrees(bar) > 40
    elements, _, result = texel_exact_solve(furnace([bar]), 1 / 8)
    assert np.isfinite(result.radiosity).all() and (result.radiosity >= 0).all()
    absorbed = float(elements.area @ ((1.0 - RHO) * result.radiosity[:, 0]))
    assert absorbed == pytest.approx(float(elements.area @ elements.emission[:, 0]), rel=FURNACE_BOUND)
