"""Which side of each face is baked, and faces lying on one another, as real assets come: rooms
sharing a zero-thickness wall, closed solids, emitters laid flush on a ceiling, faces hidden inside
other geometry. Each test states the rule and derives its tolerance in its docstring."""
from __future__ import annotations

import numpy as np
import pytest

from radiosity_addon import scenes
from radiosity_addon.bake import bake
from radiosity_addon.lightmaps.receivers import texel_receivers
from radiosity_addon.preparation.prepare import REVERSED
from radiosity_addon.preparation.winding import wound_parts
from radiosity_addon.scene import Lamp, Scene, Surface
from radiosity_addon.settings import BakeSettings
from radiosity_addon.transport.visibility import RAY_OFFSET

GREY = (0.7, 0.7, 0.7)
LUMINANCE = np.array([0.2126, 0.7152, 0.0722])


def soup(name: str, quads: list, reflectance=GREY, emission=(0.0, 0.0, 0.0), sides: int = 1) -> Surface:
    surface = scenes._polygon_soup(name, [np.asarray(q, dtype=float) for q in quads], [reflectance] * len(quads),
                                   [emission] * len(quads))
    surface.emission_sides = sides
    return surface


def wound_the_other_way(surface: Surface) -> Surface:
    """The surface with every patch's winding reversed, corner 0 kept (as orientation turns one)."""
    corners = surface.patch_corners.copy()
    quad = corners[:, 3] >= 0
    corners[quad] = corners[quad][:, REVERSED[4]]
    corners[~quad] = corners[~quad][:, REVERSED[3]]
    return Surface(surface.name, surface.positions, corners, surface.reflectance, surface.emission,
                   emission_sides=surface.emission_sides)


def lit(lightmap) -> np.ndarray:
    """(n, 3) the lightmap's covered texels."""
    pixels = lightmap.pixels.reshape(-1, 4)
    return pixels[pixels[:, 3] > 0, :3]


def turned_notes(result) -> list[str]:
    return [note for note in result.report.notes if " turned" in note]


# ---------------------------------------------------------------- consistently wound parts


def test_parts_are_consistently_wound_and_closed_only_without_an_open_edge():
    """A box of six quads (corners repeated per face, as a polygon soup comes) is one closed part;
    without its top, one open part; with one face wound the other way, that face is a part of its own
    and neither part is closed; two rooms in one mesh whose shared wall is two back-to-back quads on the
    same corners (every edge of that wall used by four faces) are two closed parts, each with its own
    half of the wall."""
    box = scenes.box_faces((0, 0, 0), (1, 1, 1), inward=True)
    parts = wound_parts(soup("box", box))
    assert len(parts) == 1 and parts.closed.all()
    parts = wound_parts(soup("open box", box[:5]))
    assert len(parts) == 1 and not parts.closed.any()
    flipped = list(box)
    flipped[4] = flipped[4][::-1].copy()
    parts = wound_parts(soup("flipped floor", flipped))
    assert len(parts) == 2 and not parts.closed.any()
    assert parts.part[4] != parts.part[0] and len(set(parts.part[[0, 1, 2, 3, 5]])) == 1
    rooms = scenes.box_faces((-1, 0, 0), (0, 1, 1), inward=True) + scenes.box_faces((0, 0, 0), (1, 1, 1), inward=True)
    parts = wound_parts(soup("rooms", rooms))
    assert len(parts) == 2 and parts.closed.all()
    assert len(set(parts.part[:6])) == 1 and len(set(parts.part[6:])) == 1 and parts.part[0] != parts.part[6]


# ---------------------------------------------------------------- two rooms, one wall of two faces


def two_rooms(layout: str) -> Scene:
    """Room A (x in [-1, 0]) and room B (x in [0, 1]), unit boxes wound inwards, sharing the plane x = 0:
    A's wall faces -x, B's faces +x, back to back on the same corners. A point lamp lights A only.
    "two objects": each room its own surface; "one object": both in one mesh; "B open": B has no far
    wall (x = 1), so it is an open part."""
    a = scenes.box_faces((-1, 0, 0), (0, 1, 1), inward=True)
    b = scenes.box_faces((0, 0, 0), (1, 1, 1), inward=True)
    if layout == "B open":
        b = [face for k, face in enumerate(b) if k != 1]
    surfaces = [soup("rooms", a + b)] if layout == "one object" else [soup("room A", a), soup("room B", b)]
    return Scene(surfaces, [Lamp("bulb", "point", power=20.0, position=(-0.5, 0.5, 0.5))])


@pytest.mark.parametrize("layout", ["two objects", "one object", "B open"])
@pytest.mark.parametrize("two_level", ["off", "on"])
def test_no_light_leaks_into_the_unlit_room_behind_a_wall_of_two_faces(layout, two_level):
    """No path carries light from A into B: the wall is opaque (each half blocks rays from both sides)
    and B holds no light. Orientation keeps B (closed and consistently wound, or open with its only
    lit side the back of its wall, which lies against A's wall and takes none of A's light), and no
    texel of B lying on the contact line with the wall takes A's light. Any leak path shows at the
    size of A's light (turned inside out, B showed 1.11 of A's mean); 1e-3 of A's mean is far above
    float rounding. Texel-exact and two-level (texels finer than the spacing) alike."""
    scene = two_rooms(layout)
    settings = BakeSettings(spacing=0.1, two_level=two_level, texel_size=0.05 if two_level == "on" else None)
    result = bake(scene, settings)
    assert not turned_notes(result), result.report.notes
    if layout == "one object":
        surface, lightmap = scene.surfaces[0], result.lightmaps[0]
        receivers = texel_receivers(Surface(surface.name, surface.positions, surface.patch_corners, surface.reflectance,
                                            surface.emission, lightmap_uv=lightmap.uv,
                                            lightmap_size=(lightmap.width, lightmap.height)), 0)
        value = lightmap.pixels.reshape(-1, 4)[receivers.texel, :3] @ LUMINANCE
        in_b = receivers.patch >= 6
        mean_a, mean_b = value[~in_b].mean(), value[in_b].mean()
    else:
        mean_a, mean_b = ((lit(lightmap) @ LUMINANCE).mean() for lightmap in result.lightmaps)
    assert mean_a > 0
    assert mean_b <= 1e-3 * mean_a, (mean_b / mean_a, result.report.notes)


# ---------------------------------------------------------------- closed parts


def test_a_closed_room_wound_outwards_with_its_lamp_inside_is_turned_and_bakes_as_the_inward_one():
    """A closed box wound outwards (every normal out, as the default cube scaled into a room) with a
    lamp inside and nothing outside: no light reaches the side its normals face and light reaches
    the back of every face, so the part is inside out beyond doubt and is turned, as the report says,
    naming its faces. Turned, each face takes the inward box's corners in the same order, so the bake
    is the inward box's, texel for texel (bit-identical inputs give bit-identical outputs)."""
    lamp = Lamp("bulb", "point", power=20.0, position=(0.4, 0.55, 0.6))
    inward = soup("room", scenes.box_faces((0, 0, 0), (1, 1, 1), inward=True))
    settings = BakeSettings(spacing=0.125)
    expected = bake(Scene([inward], [lamp]), settings)
    got = bake(Scene([wound_the_other_way(inward)], [lamp]), settings)
    assert not turned_notes(expected)
    assert got.report.notes[0] == ("object 'room': faces 0-5 (6 of 6) turned: a closed part wound inside out "
                                   "(no light reaches its front, light reaches its back)")
    np.testing.assert_array_equal(expected.lightmaps[0].pixels, got.lightmaps[0].pixels)


def test_the_tracer_after_orientation_meets_a_turned_face_on_its_baked_side():
    """A closed room wound outwards with its lamp inside is turned (above). The tracer the bake's
    gathering rays use (prepare's) is built from the turned faces: a ray from inside meets every
    wall on its front, the side baked, and its side normal faces into the room. (Built from the
    artist's winding it would report the back of every wall, and rays would land by the side not
    baked.)"""
    from radiosity_addon.preparation.prepare import prepare

    lamp = Lamp("bulb", "point", power=20.0, position=(0.4, 0.55, 0.6))
    room = wound_the_other_way(soup("room", scenes.box_faces((0, 0, 0), (1, 1, 1), inward=True)))
    prepared, notes, tracer = prepare(Scene([room], [lamp]))
    assert any("turned" in note for note in notes)
    directions = np.vstack([np.eye(3), -np.eye(3)])
    origins = np.zeros((6, 3))  # the room's centre: prepare recentres the scene on its box
    prim, front, _ = tracer.first_hits(origins, directions, directions)
    assert (prim >= 0).all() and front.all()
    np.testing.assert_allclose(tracer.side_normals(prim, front), -directions, atol=1e-12)


def test_a_closed_part_lit_on_its_front_keeps_its_winding_whatever_its_back_gets():
    """A closed box wound outwards standing on a floor, lit by a lamp outside it and holding a lamp
    inside it too: its front is lit, so its winding is the artist's and nothing turns, though its
    back gets more light than its front."""
    floor = soup("floor", [[[-3, -3, 0], [3, -3, 0], [3, 3, 0], [-3, 3, 0]]])
    box = soup("box", scenes.box_faces((-0.5, -0.5, 0.0), (0.5, 0.5, 1.0), inward=False))
    lamps = [Lamp("outside", "point", power=10.0, position=(1.5, -1.0, 2.0)), Lamp("inside", "point", power=100.0, position=(0, 0, 0.5))]
    result = bake(Scene([floor, box], lamps), BakeSettings(spacing=0.25))
    assert not turned_notes(result), result.report.notes


# ---------------------------------------------------------------- an empty convex furnace


@pytest.mark.parametrize("objects", [1, 6])
def test_an_empty_convex_furnace_needs_no_occlusion_and_gets_no_back_sheets(objects):
    """A closed unit box lit by its own walls, every face emitting E from both sides (as Blender's
    mesh emission does) and reflecting rho = 0.5, as one mesh or as six: the backs of its walls look
    at nothing, so no light reaches them and their emission from there goes nowhere: no face gets a
    back sheet, and the scene stays a convex enclosure with nothing inside, where no ray can be
    blocked (occlusion off). B = E / (1 - rho) at every texel, within the 1% the furnace test asks
    (converged to a residual bound of 1e-4)."""
    rho, emission = 0.5, 1.0
    faces = scenes.box_faces((0, 0, 0), (1, 1, 1), inward=True)
    groups = [faces] if objects == 1 else [[face] for face in faces]
    surfaces = [soup(f"wall {k}", group, (rho,) * 3, (emission,) * 3, sides=2) for k, group in enumerate(groups)]
    result = bake(Scene(surfaces), BakeSettings(spacing=1 / 8, threshold=1e-4))
    occlusion = next(e for e in result.report.effects if e.name == "occlusion")
    assert not occlusion.enabled and "convex enclosure" in occlusion.reason, occlusion
    assert not any("other side" in note for note in result.report.notes), result.report.notes
    for lightmap in result.lightmaps:  # a texel holds radiance: B / pi
        np.testing.assert_allclose(np.pi * lit(lightmap), emission / (1 - rho), rtol=0.01)


# ---------------------------------------------------------------- an emitter flush with the ceiling


def flush_cornell(drop: float = 0.0) -> Scene:
    """A Cornell box as Blender's glTF exporter writes one: walls and floor of single quads, the ceiling
    a closed slab 0.1 thick over the room (z in [2, 2.1]), and the light a quad lying on the slab's
    lower face (z = 2 - drop) facing down, emitting from both sides, as Cycles' mesh lights do."""
    white, red, green = (0.73, 0.73, 0.73), (0.63, 0.065, 0.05), (0.14, 0.45, 0.09)
    left, right, _, back, floor, _ = scenes.box_faces((-1, -1, 0), (1, 1, 2), inward=True)
    half, z = 0.25, 2.0 - drop
    surfaces = [soup("left", [left], red), soup("right", [right], green), soup("back", [back], white), soup("floor", [floor], white),
                soup("ceiling", scenes.box_faces((-1, -1, 2), (1, 1, 2.1), inward=False), white),
                soup("light", [[[-half, -half, z], [-half, half, z], [half, half, z], [half, -half, z]]], (0.78,) * 3, (40.0, 34.0, 26.0), 2)]
    for name, (low, high) in scenes.CORNELL_BLOCKS.items():
        surfaces.append(soup(name, [f for k, f in enumerate(scenes.box_faces(low, high, inward=False)) if k != 4], white))
    return Scene(surfaces)


def ceiling_lower_face(scene: Scene, result) -> tuple[np.ndarray, np.ndarray]:
    """The receivers' positions and luminances of the ceiling slab's lower face's texels."""
    index = [s.name for s in scene.surfaces].index("ceiling")
    surface, lightmap = scene.surfaces[index], result.lightmaps[index]
    receivers = texel_receivers(Surface(surface.name, surface.positions, surface.patch_corners, surface.reflectance, surface.emission,
                                        lightmap_uv=lightmap.uv, lightmap_size=(lightmap.width, lightmap.height)), index)
    value = lightmap.pixels.reshape(-1, 4)[receivers.texel, :3] @ LUMINANCE
    lower = receivers.patch == 4
    return receivers.position[lower], value[lower]


@pytest.mark.parametrize("two_level", ["off", "on"])
def test_a_panel_flush_with_the_ceiling_gives_it_no_direct_light(two_level):
    """The light lies in the plane of the ceiling's lower face, facing down: Lambert's factor from a
    point of that plane to a polygon in it is exactly 0 (cos = 0 at both ends), so Cycles gives the
    ceiling round the panel no direct light at all. With the bounce off, every texel of the lower
    face holds exactly 0: as irradiance where texels take their direct light themselves (two-level;
    texel-exact irradiance gathers the walls' first bounce too), as radiosity in the solve's first
    shot (texel-exact). The slab is closed and consistently wound, so it is not turned (turned,
    its lower face showed the inside of the slab lit by the panel's back: a halo, the render 1.39x
    Cycles' mean), the panel is not turned either (its back lies on the slab), and no face gets a
    back sheet (the slab's inside gets no light: the panel's back lies against its lower face)."""
    scene = flush_cornell()
    store = "irradiance" if two_level == "on" else "radiosity"
    result = bake(scene, BakeSettings(spacing=0.1, two_level=two_level, store=store, interreflection="off"))
    assert not turned_notes(result), result.report.notes
    assert not any("other side" in note for note in result.report.notes), result.report.notes
    _, value = ceiling_lower_face(scene, result)
    assert len(value) > 300
    np.testing.assert_array_equal(value, 0.0)


@pytest.mark.parametrize("sign", [1.0, -1.0], ids=["below", "inside"])
def test_a_panel_within_a_ray_offset_of_the_ceiling_lights_as_a_flush_one(sign):
    """The panel half a ray offset below the ceiling's lower face, or half an offset inside the slab:
    layers that close are one place, as rays cannot tell them apart, so it bakes as the flush panel
    does (two-level, bounce off, where each texel's direct light is Lambert's exact factor times its
    shadow rays' share): the ceiling's lower face holds exactly 0 (not the panel's back light from
    half an offset away, nor a panel hidden by the slab from rays at a grazing angle), and every
    other texel differs from the flush bake by no more than moving the panel by h = half an offset
    changes Lambert's factor. The panel's cosine at a texel a height d below its plane is d / r, so
    the factor moves by h / d of itself to first order; the nearest texel centres lie a quarter
    texel below the ceiling (d = 0.025; h = 1.7e-5): 7e-4, so 1e-3 bounds it."""
    settings = BakeSettings(spacing=0.1, two_level="on", store="irradiance", interreflection="off")
    flush = bake(flush_cornell(), settings)
    diagonal = float(np.linalg.norm([2.0, 2.0, 2.1]))
    scene = flush_cornell(sign * 0.5 * RAY_OFFSET * diagonal)
    result = bake(scene, settings)
    assert not turned_notes(result), result.report.notes
    _, value = ceiling_lower_face(scene, result)
    np.testing.assert_array_equal(value, 0.0)
    for name, a, b in zip((s.name for s in scene.surfaces), flush.lightmaps, result.lightmaps):
        if name != "light":
            np.testing.assert_allclose(b.pixels, a.pixels, rtol=1e-3, atol=1e-9, err_msg=name)


# ---------------------------------------------------------------- faces hidden inside other geometry


def test_a_lit_face_outvotes_the_faces_of_its_part_hidden_under_a_plate():
    """A low box (0.6 x 0.6 x 0.1) standing on a floor, without a bottom, whose top (0.36 m^2) and
    front (0.06 m^2) are one consistently wound part, facing up and out, its other sides another
    object; a plate lies 1 cm above the top, facing up, so the top's front looks at the plate's back
    and its back at the floor's front (as if wound against them), and the top is dark on both sides;
    a lamp in front, above the plate. The front is lit where it faces and dark behind: its light
    decides, the faces in the dark outvoted whatever their area, and the part keeps its winding. (By
    area alone, the top's vote turned the part and the lit front baked black, as a box in the Viking
    room did.)"""
    floor = soup("floor", [[[-2, -2, 0], [2, -2, 0], [2, 2, 0], [-2, 2, 0]]])
    box = scenes.box_faces((-0.3, -0.3, 0.0), (0.3, 0.3, 0.1), inward=False)  # -x, +x, -y, +y, bottom, top
    pedestal = soup("pedestal", [box[5], box[1]])
    sides = soup("sides", [box[0], box[2], box[3]])
    plate = soup("plate", [[[-0.4, -0.4, 0.11], [0.4, -0.4, 0.11], [0.4, 0.4, 0.11], [-0.4, 0.4, 0.11]]])
    scene = Scene([floor, pedestal, sides, plate], [Lamp("bulb", "point", power=20.0, position=(1.5, 0.1, 0.8))])
    assert len(wound_parts(pedestal)) == 1
    result = bake(scene, BakeSettings(spacing=0.05))
    assert not any("'pedestal'" in note and " turned" in note for note in result.report.notes), result.report.notes
    assert (lit(result.lightmaps[1]) @ LUMINANCE).max() > 0.1 * (lit(result.lightmaps[0]) @ LUMINANCE).max()


def test_a_floor_wound_downwards_under_a_room_bakes_its_top():
    """A 4 x 4 m floor wound downwards (its front looks into the void below), under an open-bottom
    room of walls and a ceiling facing in, a 10 W lamp in the room, and a uniform sky of radiance 1.
    The sky lights the floor's underside from the whole lower hemisphere: ρ x 1 = 0.7 exactly, more
    than anything reaches its top (the lamp's irradiance there is at most 10 / (4π 1.5²) = 0.35, its
    bounces in a room of 48 m² at ρ 0.7 about 10 x 0.7 / (48 x 0.3) = 0.49, so the top's radiance is
    about ρ (0.35 + 0.49) / π = 0.19 at most). Nobody sees the side that looks into the void: the
    top, which sees the room, is baked (turned, and said), and the floor's texels hold its light,
    under half the underside's 0.7. (A rule that baked the brighter side showed the sky's light from
    below on top of the floor: Sponza's courtyard in full sun.)"""
    room = scenes.box_faces((-2, -2, 0), (2, 2, 2), inward=True)  # -x, +x, -y, +y, floor, ceiling
    floor = soup("floor", [scenes.box_faces((-2, -2, 0), (2, 2, 2), inward=False)[4]])
    walls = soup("walls", [room[0], room[1], room[2], room[3], room[5]])
    scene = Scene([floor, walls], [Lamp("bulb", "point", power=10.0, position=(0.0, 0.0, 1.5))], sky=(1.0, 1.0, 1.0))
    result = bake(scene, BakeSettings(spacing=0.25))
    assert any("'floor'" in note and " turned" in note for note in result.report.notes), result.report.notes
    top = lit(result.lightmaps[0]) @ LUMINANCE
    assert top.mean() < 0.5 * GREY[0], top.mean()


def test_a_courtyard_wound_outwards_its_floor_facing_the_void_is_turned_whole():
    """An open 4 x 4 m courtyard with 0.8 m walls, floor and walls one part wound outwards (the
    floor's front looks into the void below, the walls' fronts out into the open), under a uniform
    sky of radiance 1 and a sun through its open top. Most of the part's area faces down into the
    void (the floor's 16 of 28.8 m^2), so the part is turned whole, whatever the sunlit outsides of
    its walls vote: it bakes the sides the courtyard's inside shows, as the courtyard wound inwards
    does. Both bakes place the same elements and trace the same rays from them, so each element's
    light agrees but for rounding (the order of sums, a ray grazing an edge): within 1e-5 of the
    brightest (2.8e-6 seen)."""
    faces = scenes.box_faces((-2, -2, 0), (2, 2, 0.8), inward=False)  # -x, +x, -y, +y, floor, ceiling
    inward = scenes.box_faces((-2, -2, 0), (2, 2, 0.8), inward=True)
    sun = Lamp("sun", "sun", power=3.0, direction=(0.3, 0.2, -1.0))
    results = []
    for quads in ([faces[k] for k in range(5)], [inward[k] for k in range(5)]):
        courtyard = soup("courtyard", quads)
        results.append(bake(Scene([courtyard], [sun], sky=(1.0, 1.0, 1.0)), BakeSettings(spacing=0.2)))
    outwards, inwards = results
    assert any("'courtyard'" in note and " turned" in note for note in outwards.report.notes), outwards.report.notes
    assert not turned_notes(inwards), inwards.report.notes
    def by_place(result):  # the elements' radiosity, in the order of their places
        order = np.lexsort(np.round(result.element_positions, 6).T)
        return result.element_radiosity[order] @ LUMINANCE

    a, b = by_place(outwards), by_place(inwards)
    assert len(a) == len(b)
    assert a == pytest.approx(b, abs=1e-5 * b.max())


@pytest.mark.parametrize("viewpoint", [None, (3.0, 0.0, 1.0), (-3.0, 0.0, 1.0)])
def test_a_sheet_lit_on_both_sides_bakes_the_side_the_camera_sees(viewpoint):
    """A 2 x 2 m sheet standing on a 10 x 10 m floor, its front facing +x, a sun of 10 W/m^2
    travelling along (1, 0, -1) onto its back and the floor, a faint sky of 0.05. Both sides see the
    floor alike, so without a viewpoint, or with one in front, the sheet keeps its front (a viewer
    most likely faces it): there the sun never shines, and the texels hold the sky (at most 0.05 of
    irradiance over pi) and the floor's light (a sunlit floor of reflectance 0.7 gives at most
    0.7 x 10 x cos 45 / pi = 1.58 of radiance over the half of the front's hemisphere it fills),
    under 0.9. From a viewpoint behind it, the camera sees the back: the back is baked (and said),
    and its texels hold at least the sun's own irradiance, 10 cos 45 / pi = 2.25."""
    floor = soup("floor", [[(-5, -5, 0), (5, -5, 0), (5, 5, 0), (-5, 5, 0)]])
    sheet = soup("sheet", [[(0, -1, 0), (0, 1, 0), (0, 1, 2), (0, -1, 2)]])
    sun = Lamp("sun", "sun", power=10.0, direction=(1.0, 0.0, -1.0))
    scene = Scene([floor, sheet], [sun], sky=(0.05, 0.05, 0.05), viewpoint=viewpoint)
    result = bake(scene, BakeSettings(spacing=0.25, store="irradiance"))
    texels = lit(result.lightmaps[1]) @ LUMINANCE
    seen = [note for note in result.report.notes if "'sheet'" in note and "seen from the camera" in note]
    if viewpoint is not None and viewpoint[0] < 0:
        assert seen, result.report.notes
        assert texels.min() >= 10.0 * np.sqrt(0.5) / np.pi * (1 - 1e-6), texels.min()
    else:
        assert not seen, result.report.notes
        assert texels.max() < 0.9, texels.max()


def test_a_sheet_whose_back_the_sun_lights_bakes_the_dark_side_the_camera_sees():
    """A 2 x 2 m sheet at the edge of a 10 x 5 m floor, its front facing +x, out over nothing; a sun
    of 10 W/m^2 travelling along (1, 0, -1) onto its back and the floor behind it, and no sky. No light
    reaches the front: nothing lies before it. Without a camera the sheet bakes its lit back (it sees
    the floor, the front sees nothing), its texels at least the sun's 10 cos 45 / pi = 2.25. With a
    camera in front, the camera sees the front: the front is baked (and said), and its lightmap holds
    no light at all (no light can reach it: it gets no points), as Cycles shows it from there. Its back still reflects the sun onto the floor (a back
    sheet), so the floor's light is the same either way, to the solve's stop rule (1e-3)."""
    floor = soup("floor", [[(-5, -5, 0), (0, -5, 0), (0, 5, 0), (-5, 5, 0)]])
    sheet = soup("sheet", [[(0, -1, 0), (0, 1, 0), (0, 1, 2), (0, -1, 2)]])
    sun = Lamp("sun", "sun", power=10.0, direction=(1.0, 0.0, -1.0))
    results = [bake(Scene([floor, sheet], [sun], sky=(0.0, 0.0, 0.0), viewpoint=(3.0, 0.0, 1.0) if seen else None),
                    BakeSettings(spacing=0.25, store="irradiance")) for seen in (False, True)]
    unseen, viewed = results
    said = [[note for note in r.report.notes if "'sheet'" in note and "seen from the camera" in note] for r in results]
    assert not said[0], unseen.report.notes
    texels = lit(unseen.lightmaps[1]) @ LUMINANCE
    assert texels.min() >= 10.0 * np.sqrt(0.5) / np.pi * (1 - 1e-6), texels.min()
    assert said[1], viewed.report.notes
    assert viewed.lightmaps[1].pixels[..., :3].max() == 0.0
    floors = [lit(r.lightmaps[0]) @ LUMINANCE for r in results]
    assert floors[1].mean() == pytest.approx(floors[0].mean(), rel=1e-3)


@pytest.mark.parametrize("camera", [False, True])
def test_a_shade_lit_from_inside_and_seen_from_outside_bakes_its_outside(camera):
    """An open-ended 1 m square tube of four walls facing in (a lamp shade), a 100 W lamp at its
    centre, a floor 1 m below it and a faint sky. Every point of the walls' inside gets at least the
    lamp's irradiance at a wall's corner, 100 cos / (4 pi d^2) with d^2 = 0.75 and cos = 0.5 / 0.866,
    over pi: 1.96. The +x wall's outside sees the sky (0.05) and the floor, whose irradiance is at
    most 100 / (4 pi 1.5^2) = 3.5 under the tube, so of radiance at most 0.7 x 3.5 / pi = 0.78 over
    at most half its hemisphere: under 0.5 in all. Without a camera the walls bake their fronts, the
    inside; with a camera outside facing the +x wall, that wall bakes the outside it shows."""
    walls = {"+x": [(0.5, -0.5, 0), (0.5, -0.5, 1), (0.5, 0.5, 1), (0.5, 0.5, 0)],
             "-x": [(-0.5, -0.5, 0), (-0.5, 0.5, 0), (-0.5, 0.5, 1), (-0.5, -0.5, 1)],
             "+y": [(-0.5, 0.5, 0), (0.5, 0.5, 0), (0.5, 0.5, 1), (-0.5, 0.5, 1)],
             "-y": [(-0.5, -0.5, 0), (-0.5, -0.5, 1), (0.5, -0.5, 1), (0.5, -0.5, 0)]}
    surfaces = [soup(f"wall {name}", [quad]) for name, quad in walls.items()]
    for surface in surfaces:  # each faces the tube's axis
        centre = surface.positions.mean(axis=0)
        corners = surface.positions[surface.patch_corners[0]]
        assert np.cross(corners[1] - corners[0], corners[2] - corners[0]) @ (centre * (-1.0, -1.0, 0.0)) > 0
    floor = soup("floor", [[(-4, -4, -1), (4, -4, -1), (4, 4, -1), (-4, 4, -1)]])
    lamp = Lamp("bulb", "point", power=100.0, position=(0.0, 0.0, 0.5))
    scene = Scene(surfaces + [floor], [lamp], sky=(0.05, 0.05, 0.05), viewpoint=(3.0, 0.0, 0.5) if camera else None)
    result = bake(scene, BakeSettings(spacing=0.1, store="irradiance"))
    facing_camera = lit(result.lightmaps[0]) @ LUMINANCE
    if camera:
        assert any("'wall +x'" in note and "seen from the camera" in note for note in result.report.notes), result.report.notes
        assert facing_camera.max() < 0.5, facing_camera.max()
    else:
        assert facing_camera.min() >= 100 * (0.5 / np.sqrt(0.75)) / (4 * np.pi * 0.75) / np.pi * (1 - 1e-6), facing_camera.min()
    others = np.concatenate([lit(lightmap) @ LUMINANCE for lightmap in result.lightmaps[1:4]])
    assert others.min() >= 100 * (0.5 / np.sqrt(0.75)) / (4 * np.pi * 0.75) / np.pi * (1 - 1e-6), others.min()
