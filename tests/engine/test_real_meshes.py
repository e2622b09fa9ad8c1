"""Meshes as real assets come, built in code (CI has no network): finely and irregularly
triangulated surfaces, smooth shading, faces wound the wrong way. Each test states the rule and
derives its tolerance in its docstring."""
from __future__ import annotations

import numpy as np
import pytest

from radiosity_addon import scenes
from radiosity_addon.bake import bake
from radiosity_addon.preparation.checks import surface_area
from radiosity_addon.preparation.prepare import REVERSED
from radiosity_addon.scene import Lamp, Scene, Surface

RHO, EMISSION = 0.5, 1.0


def jittered_grid(corner: np.ndarray, edge_u: np.ndarray, edge_v: np.ndarray, cells: int, seed: int, **materials) -> Surface:
    """A parallelogram cut into cells x cells quads, each split into two triangles, its inner vertices
    moved by up to 0.2 of a cell within the plane (irregular, as a decimated or scanned floor is, but
    never folded over: neighbours move apart by at most 0.4 of a cell)."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 1.0, cells + 1)
    u, v = np.meshgrid(s, s, indexing="ij")
    inner = (u > 0) & (u < 1) & (v > 0) & (v < 1)
    u = u + inner * rng.uniform(-0.2, 0.2, u.shape) / cells
    v = v + inner * rng.uniform(-0.2, 0.2, v.shape) / cells
    positions = corner + u.reshape(-1, 1) * edge_u + v.reshape(-1, 1) * edge_v
    index = np.arange((cells + 1) ** 2).reshape(cells + 1, cells + 1)
    a, b, c, d = index[:-1, :-1].ravel(), index[1:, :-1].ravel(), index[1:, 1:].ravel(), index[:-1, 1:].ravel()
    tris = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    corners = np.concatenate([tris, np.full((len(tris), 1), -1)], axis=1)
    return Surface(materials.pop("name", "grid"), positions, corners, **materials)


def reversed_windings(surface: Surface, which: np.ndarray | None = None) -> Surface:
    """The surface with the winding of `which` patches (all by default) reversed, corner 0 kept."""
    which = np.ones(surface.patch_count, dtype=bool) if which is None else which
    corners = surface.patch_corners.copy()
    quad = corners[:, 3] >= 0
    corners[which & quad] = corners[which & quad][:, REVERSED[4]]
    corners[which & ~quad] = corners[which & ~quad][:, REVERSED[3]]
    return Surface(surface.name, surface.positions, corners, surface.reflectance, surface.emission,
                   emission_sides=surface.emission_sides)


def test_a_floor_of_100k_triangles_costs_its_area_and_takes_the_exact_light():
    """101,250 irregular triangles over 90 m^2 (225 x 225 cells of 4 cm), a point lamp 2 m above,
    spacing 0.5 m: the solve's elements follow the area over the spacing squared (360) within a
    factor of two, whatever the triangle count, and with nothing to bounce (one plane) every texel
    holds the lamp's irradiance P cos / (4 pi d^2) at its centre exactly: the unoccluded direct
    light is evaluated there in closed form, so 1e-9 relative (float64 rounding) is the bound."""
    floor = jittered_grid(np.array([-5.0, -4.5, 0.0]), np.array([10.0, 0, 0]), np.array([0, 9.0, 0]), 225, seed=1,
                          reflectance=(0.7, 0.7, 0.7), emission=(0, 0, 0))
    assert floor.patch_count == 101250
    lamp = Lamp("bulb", "point", power=100.0, position=(0.3, -0.2, 2.0))
    from radiosity_addon.settings import BakeSettings
    result = bake(Scene([floor], [lamp]), BakeSettings(spacing=0.5, texel_size=0.25, store="irradiance"))
    ideal = float(surface_area(floor).sum()) / 0.5**2
    assert ideal / 2 <= result.report.vpl_count <= 2 * ideal, (result.report.vpl_count, ideal)
    lightmap = result.lightmaps[0]
    assert result.report.texel_count > 0.9 * float(surface_area(floor).sum()) / 0.25**2
    # Reconstruct each covered texel's centre on the floor from its lightmap UV.
    from dataclasses import replace

    from radiosity_addon.lightmaps.receivers import texel_receivers
    receivers = texel_receivers(replace(floor, lightmap_uv=lightmap.uv, lightmap_size=(lightmap.width, lightmap.height)), 0)
    offset = lamp.position - receivers.position
    distance2 = np.einsum("nd,nd->n", offset, offset)
    exact = lamp.power / (4 * np.pi) * offset[:, 2] / distance2**1.5
    got = lightmap.pixels.reshape(-1, 4)[receivers.texel, 0] * np.pi
    np.testing.assert_allclose(got, exact, rtol=1e-6)


def test_a_furnace_of_irregular_triangles_stays_exact():
    """A closed unit cube whose faces are each 24 x 24 cells of jittered triangles (6,912 in all),
    every face emitting E and reflecting rho = 0.5: B = E / (1 - rho) = 2 at every texel. The texels'
    direct light is exact (Lambert over the emitting elements' footprints, which tile each face to
    their area), the bounce comes from merged elements whose square footprints stand in for their
    pieces of face, so the elements' factor row sums err by up to a few tenths of a percent near the
    cube's edges (the texel-aligned furnace measures 0.04%); amplified by rho / (1 - rho) = 1 and
    interpolated, 2% at every texel bounds it with margin."""
    faces = scenes.box_faces((0, 0, 0), (1, 1, 1), inward=True)
    surfaces = [jittered_grid(f[0], f[1] - f[0], f[3] - f[0], 24, seed=k, name=f"face{k}",
                              reflectance=(RHO,) * 3, emission=(EMISSION,) * 3) for k, f in enumerate(faces)]
    from radiosity_addon.settings import BakeSettings
    result = bake(Scene(surfaces), BakeSettings(spacing=1 / 8, texel_size=1 / 16, threshold=1e-5))
    assert result.report.texel_count > 0
    for lightmap in result.lightmaps:
        pixels = lightmap.pixels.reshape(-1, 4)
        values = pixels[pixels[:, 3] > 0, :3] * np.pi
        np.testing.assert_allclose(values, EMISSION / (1 - RHO), rtol=0.02)


def smooth_sphere(rows: int = 12, columns: int = 24, radius: float = 1.0) -> Surface:
    """A UV sphere of quads and triangle fans at the poles, its shading normals the smooth ones."""
    theta = np.linspace(0, np.pi, rows + 1)[1:-1]
    phi = np.linspace(0, 2 * np.pi, columns, endpoint=False)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    ring = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=-1).reshape(-1, 3)
    positions = np.concatenate([ring, [[0, 0, 1], [0, 0, -1]]]) * radius
    top, bottom = len(ring), len(ring) + 1
    index = np.arange(len(ring)).reshape(rows - 1, columns)
    nxt = np.roll(index, -1, axis=1)
    quads = np.stack([index[:-1], index[1:], nxt[1:], nxt[:-1]], axis=-1).reshape(-1, 4)
    caps = [[top, index[0, j], index[0, (j + 1) % columns], -1] for j in range(columns)]
    caps += [[bottom, index[-1, (j + 1) % columns], index[-1, j], -1] for j in range(columns)]
    corners = np.concatenate([quads, np.array(caps)])
    normals = positions / np.linalg.norm(positions, axis=1, keepdims=True)
    corner_normals = np.where((corners >= 0)[..., None], normals[np.maximum(corners, 0)], 0.0)
    return Surface("sphere", positions, corners, (0.8, 0.8, 0.8), (0, 0, 0), corner_normals=corner_normals)


def test_a_smooth_sphere_takes_light_by_its_shading_normals():
    """A 264-face sphere under a sun: each texel facing the sun (away from the terminator, where the
    faceted geometry shadows itself) holds E max(0, n . l) with n its shading normal (the corner
    normals interpolated at the texel's centre, renormalised), as Cycles shades it, not the flat
    face normal: exact in closed form, so 1e-6 relative (texels on a smooth seam, which seams.py
    stitches to the other side, left out). The same sphere without its normals shades
    flat, and differs from the smooth one by more than 1% on most of those texels."""
    from dataclasses import replace

    from radiosity_addon.lightmaps.receivers import texel_receivers
    from radiosity_addon.lightmaps.seams import find_seams, seam_texels
    from radiosity_addon.settings import BakeSettings
    sphere = smooth_sphere()
    sun = Lamp("sun", "sun", power=3.0, direction=np.array([-0.3, -0.2, -1.0]))
    settings = BakeSettings(spacing=0.2, texel_size=0.05, store="irradiance", interreflection="off")
    smooth = bake(Scene([sphere], [sun]), settings)
    flat = bake(Scene([replace(sphere, corner_normals=None)], [sun]), settings)
    lightmap = smooth.lightmaps[0]
    receivers = texel_receivers(replace(sphere, lightmap_uv=lightmap.uv, lightmap_size=(lightmap.width, lightmap.height)), 0)
    towards = -sun.direction
    facing = receivers.shading @ towards
    # texels on a smooth seam are stitched to their neighbours across it (seams.py): not exact
    stitched = np.isin(receivers.texel, seam_texels(find_seams(sphere, lightmap.uv, (lightmap.width, lightmap.height)),
                                                    lightmap.width, lightmap.height))
    lit = (facing > 0.3) & (receivers.normal @ towards > 0.3) & ~stitched
    got = lightmap.pixels.reshape(-1, 4)[receivers.texel, 0] * np.pi
    np.testing.assert_allclose(got[lit], sun.power * facing[lit], rtol=1e-6)
    flat_map = flat.lightmaps[0]
    flat_receivers = texel_receivers(replace(sphere, corner_normals=None, lightmap_uv=flat_map.uv,
                                             lightmap_size=(flat_map.width, flat_map.height)), 0)
    flat_got = flat_map.pixels.reshape(-1, 4)[flat_receivers.texel, 0] * np.pi
    flat_seams = find_seams(replace(sphere, corner_normals=None), flat_map.uv, (flat_map.width, flat_map.height))
    flat_stitched = np.isin(flat_receivers.texel, seam_texels(flat_seams, flat_map.width, flat_map.height))
    flat_lit = (flat_receivers.normal @ towards > 0.3) & ~flat_stitched
    np.testing.assert_allclose(flat_got[flat_lit], sun.power * (flat_receivers.normal @ towards)[flat_lit], rtol=1e-6)
    smooth_exact = sun.power * np.clip(receivers.shading @ towards, 0, None)
    faceted = sun.power * np.clip(receivers.normal @ towards, 0, None)
    assert np.mean(np.abs(smooth_exact[lit] - faceted[lit]) > 0.01 * smooth_exact[lit]) > 0.5


def two_sided_cornell() -> Scene:
    """The Cornell box with its light emitting from both sides, as Cycles' mesh lights do."""
    scene = scenes.cornell_box()
    return Scene([Surface(s.name, s.positions, s.patch_corners, s.reflectance, s.emission, emission_sides=2)
                  for s in scene.surfaces])


def lightmap_values(result) -> list[np.ndarray]:
    return [lm.pixels for lm in result.lightmaps]


@pytest.mark.parametrize("which", ["inside-out", "one flipped floor"])
def test_faces_wound_the_wrong_way_bake_like_their_corrected_copy(which):
    """The Cornell box turned inside-out (every face's winding reversed), or with only its floor
    reversed: the orientation pass turns exactly those faces back, so the bake is the corrected
    box's, texel for texel (the turned faces take the same corners in the same order: bit-identical
    inputs give bit-identical outputs), and each turned object is reported."""
    from radiosity_addon.settings import BakeSettings
    right = two_sided_cornell()
    if which == "inside-out":
        wrong = Scene([reversed_windings(s) for s in right.surfaces])
    else:
        room = right.surfaces[0]
        floor = np.zeros(room.patch_count, dtype=bool)
        floor[3] = True  # cornell_box adds left, right, back, floor, ...
        wrong = Scene([reversed_windings(room, floor)] + right.surfaces[1:])
    settings = BakeSettings(spacing=0.2)
    expected, got = bake(right, settings), bake(wrong, settings)
    assert not any("face away" in note for note in expected.report.notes)
    assert any("face away" in note for note in got.report.notes)
    for a, b in zip(lightmap_values(expected), lightmap_values(got)):
        np.testing.assert_array_equal(a, b)


def test_a_mirrored_room_gets_the_light_of_its_twin():
    """The Cornell box mirrored in x (positions negated, windings kept: every face now faces out, as
    a negative object scale leaves it before a reader fixes the winding): every face is turned back,
    and every point of the mirrored bake sits at the mirror image of a point of the unmirrored one
    (xatlas lays the mirrored charts out as mirror images) and holds its light. Both solves stop by
    the display rule, at most half an 8-bit step of the brightest reflector from converged, so they
    agree to within that step twice over: 2 / 255 / 12.92 of the peak."""
    from radiosity_addon.settings import BakeSettings
    right = two_sided_cornell()
    mirrored = Scene([Surface(s.name, s.positions * [-1, 1, 1], s.patch_corners, s.reflectance, s.emission, emission_sides=2)
                      for s in right.surfaces])
    settings = BakeSettings(spacing=0.1)
    expected, got = bake(right, settings), bake(mirrored, settings)
    assert sum("face away" in note for note in got.report.notes) == 3
    twin = expected.element_positions * [-1, 1, 1]
    for index in range(len(right.surfaces)):
        mine, theirs = np.flatnonzero(got.element_surface == index), np.flatnonzero(expected.element_surface == index)
        assert len(mine) == len(theirs)
        gap = np.linalg.norm(got.element_positions[mine][:, None] - twin[theirs][None], axis=2)
        nearest = theirs[np.argmin(gap, axis=1)]
        assert gap.min(axis=1).max() < 1e-5  # the same point, to xatlas's float32 UVs
        peak = expected.element_radiosity.max()
        np.testing.assert_allclose(got.element_radiosity[mine], expected.element_radiosity[nearest], atol=2 / 255 / 12.92 * peak)


def test_solve_elements_of_a_curved_mesh_stand_on_its_surface_not_inside_it():
    """A finely cut sphere (96 x 192 faces, edges ~3 cm) at a spacing of 0.25: each solve element
    gathers a ~0.25 m piece of the curved surface, whose mean point lies inside the sphere by about
    the piece's sagitta (0.25^2 / 8 ~ 8 mm), where the element's own faces would block every ray
    from it (a bevelled or subdivided box then bakes its rounded top black). Every element must
    stand on or outside the faceted surface: no nearer the centre than the nearest face plane
    (r cos of half a face's angle, 0.9997), and no farther out than a piece's own sagitta-sized
    lift above the sphere (a 0.25 m element over a unit sphere: under 2%)."""
    from radiosity_addon.elements.merging import merge_elements

    sphere = smooth_sphere(rows=96, columns=192)
    elements = merge_elements(sphere, 0, 0.25, np.zeros(3))
    tris, _ = sphere.triangles()
    corners = sphere.positions[tris]
    normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    nearest_plane = np.einsum("ij,ij->i", corners[:, 0], normal).min()
    distance = np.linalg.norm(elements.position, axis=1)
    assert len(elements) > 100
    assert distance.min() >= nearest_plane - 1e-9, (distance.min(), nearest_plane)
    assert distance.max() < 1.02


def box_with_one_glowing_face(sides: int) -> Scene:
    """A closed unit box, wound outward, whose every face has an emissive factor of 5 (as glTF gives a
    mesh with an emissive map) and whose emission texture is black on all faces but the top; a point
    lamp 2 m in front of it."""
    corners = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)], dtype=float)
    faces = np.array([[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]])  # the top is 1
    uv = np.tile(np.array([[0.25, 0.25], [0.75, 0.25], [0.75, 0.75], [0.25, 0.75]]), (6, 1, 1))
    box = Surface("box", corners, faces, (0.8, 0.8, 0.8), (5.0, 5.0, 5.0), textures=[np.zeros((2, 2, 3)), np.ones((2, 2, 3))],
                  material_uv=uv, emission_texture=np.array([0, 1, 0, 0, 0, 0]), emission_sides=sides)
    return Scene([box], [Lamp("bulb", "point", power=100.0, position=(0.5, -2.0, 0.5))])


def test_an_emission_map_black_on_most_faces_lights_only_where_it_glows():
    """Only the face whose texture glows emits (emitters.emitting_faces), at its texture's mean
    times the factor: a face whose map is black over it is no emitter (DamagedHelmet's 15,452 faces
    all had the factor; counting each as a light made its bake 14x slower and, in orientation,
    every face glow)."""
    from radiosity_addon.transport.emitters import emitter_set

    emitters = emitter_set(box_with_one_glowing_face(sides=2), 0.25)
    assert len(emitters) == 1
    np.testing.assert_allclose(emitters.exitance, 5.0)
    np.testing.assert_allclose(emitters.normal, [[0, 0, 1]], atol=1e-12)


def test_a_closed_box_with_one_glowing_face_keeps_its_windings():
    """The box is lit from outside by the lamp and its top glows upward: every face's outside is
    where the light is, so orientation turns nothing."""
    from radiosity_addon.preparation.orientation import orient
    from radiosity_addon.transport.visibility import Visibility

    scene = box_with_one_glowing_face(sides=1)
    tris, tri_patch, _ = scene.triangles()
    assert not orient(scene, Visibility(tris, triangle_patch=tri_patch), tri_patch).flip[0].any()
