"""Lamps, sky and textures in the engine, against closed-form irradiance (no bpy)."""
from __future__ import annotations

import numpy as np
import pytest

from radiosity_addon import scenes
from radiosity_addon.bake import bake
from radiosity_addon.scene import Lamp, Scene
from radiosity_addon.settings import BakeInputError, BakeSettings
from radiosity_addon.transport.direct import area_lamp_polygon
from radiosity_addon.transport.form_factors import point_polygon

RHO = 0.5
SPACING = 1 / 16


def floor(size: float = 2.0, rho=RHO, **kwargs):
    h = size / 2
    return scenes.quad_surface("floor", [[-h, -h, 0], [h, -h, 0], [h, h, 0], [-h, h, 0]], rho, 0.0, SPACING, **kwargs)


def lit_floor(*lamps: Lamp, sky=(0, 0, 0), extra=()) -> tuple:
    result = bake(Scene([floor(), *extra], list(lamps), np.asarray(sky, float)), BakeSettings(spacing=SPACING))
    mine = result.element_surface == 0
    return result, result.element_positions[mine], result.element_radiosity[mine]


def test_point_lamp_gives_intensity_cos_over_d2():
    lamp = Lamp("bulb", "point", power=100.0, position=(0.2, -0.1, 1.0))
    result, points, radiosity = lit_floor(lamp)
    offset = lamp.position - points
    d2 = (offset**2).sum(axis=1)
    expected = RHO * 100.0 / (4 * np.pi) * offset[:, 2] / np.sqrt(d2) / d2
    # A lone plane sees nothing of itself: the first shot is the whole answer, exact to round-off.
    np.testing.assert_allclose(radiosity[:, 0], expected, rtol=1e-9)
    assert next(e for e in result.report.effects if e.name == "lamps").enabled


@pytest.mark.parametrize("soft_falloff", [False, True])
def test_lamp_with_a_radius_is_a_sphere_or_a_facing_disc(soft_falloff):
    """Above the horizon a uniform sphere lights like a point at its centre (Lambert); a Lambertian
    disc of radius r facing the receiver (Blender's soft falloff) gives I cos / (d^2 + r^2)."""
    lamp = Lamp("bulb", "point", power=100.0, position=(0.2, -0.1, 1.0), radius=0.3, soft_falloff=soft_falloff)
    _, points, radiosity = lit_floor(lamp)
    offset = lamp.position - points
    d2 = (offset**2).sum(axis=1)
    expected = RHO * 100.0 / (4 * np.pi) * offset[:, 2] / np.sqrt(d2) / (d2 + (0.09 if soft_falloff else 0.0))
    np.testing.assert_allclose(radiosity[:, 0], expected, rtol=1e-9)


def test_spot_lamp_is_a_point_lamp_inside_its_cone_and_dark_outside():
    lamp = Lamp("spot", "spot", power=100.0, position=(0, 0, 1.0), direction=(0, 0, -1), spot_size=np.radians(60))
    _, points, radiosity = lit_floor(lamp)
    angle = np.arctan2(np.linalg.norm(points[:, :2], axis=1), 1.0)
    inside = angle < np.radians(30) - 0.02
    outside = angle > np.radians(30) + 0.02
    d2 = (points[:, :2] ** 2).sum(axis=1) + 1.0
    expected = RHO * 100.0 / (4 * np.pi) / np.sqrt(d2) / d2
    np.testing.assert_allclose(radiosity[inside, 0], expected[inside], rtol=1e-9)
    assert np.all(radiosity[outside] == 0.0)


def test_sun_gives_strength_times_cosine():
    direction = np.array([0.3, 0.0, -1.0]) / np.linalg.norm([0.3, 0.0, -1.0])
    _, _, radiosity = lit_floor(Lamp("sun", "sun", power=3.0, direction=direction, colour=(1.0, 0.5, 0.25)))
    np.testing.assert_allclose(radiosity, np.broadcast_to(RHO * 3.0 * (-direction[2]) * np.array([1.0, 0.5, 0.25]), radiosity.shape), rtol=1e-12)


@pytest.mark.parametrize("shape, size", [("square", (0.5, 0.5)), ("rectangle", (0.8, 0.3)), ("disk", (0.6, 0.6)), ("ellipse", (0.8, 0.4))])
def test_area_lamp_gives_radiance_times_lamberts_factor(shape, size):
    lamp = Lamp("panel", "area", power=50.0, position=(0, 0, 0.8), direction=(0, 0, -1), shape=shape, size=size)
    _, points, radiosity = lit_floor(lamp)
    area = size[0] * size[1] * (np.pi / 4 if shape in ("disk", "ellipse") else 1.0)
    radiance = 50.0 / (np.pi * area)
    normals = np.tile([0.0, 0.0, 1.0], (len(points), 1))
    expected = RHO * np.pi * radiance * point_polygon(points, normals, area_lamp_polygon(lamp))
    np.testing.assert_allclose(radiosity[:, 0], expected, rtol=1e-9)
    # Total power reaching the (large) floor is below what the lamp emits, and most of it.
    if shape == "square":
        received = (expected / RHO).sum() * SPACING**2
        assert 0.5 * 50.0 < received < 50.0


def occluder(z: float = 0.5):
    return scenes.quad_surface("plate", [[-2, -2, z], [0, -2, z], [0, 2, z], [-2, 2, z]], 0.0, 0.0, SPACING * 4)


def test_lamp_shadows_are_hard_for_a_point_and_soft_with_a_radius():
    hard = Lamp("bulb", "point", power=100.0, position=(0, 0, 1.0))
    soft = Lamp("bulb", "point", power=100.0, position=(0, 0, 1.0), radius=0.2)
    # The plate's edge at x = 0, z = 0.5 projects from (0, 0, 1) to x = 0 on the floor; from the
    # sphere of radius 0.2 (x in [-0.2, 0.2], z in [0.8, 1.2]) the penumbra spans |x| < 0.2 * 0.5 / 0.3.
    for lamp, penumbra, umbra_edge in ((hard, False, 0.05), (soft, True, 0.34)):
        _, points, radiosity = lit_floor(lamp, extra=(occluder(),))
        x = points[:, 0]
        assert np.all(radiosity[x < -umbra_edge, 0] == 0.0) and np.all(radiosity[x > umbra_edge, 0] > 0.0)
        band = radiosity[np.abs(x) < 0.05, 0]
        between = (band > 0) & (band < radiosity[:, 0].max())
        unlit_share = np.mean(radiosity[np.abs(x) < 0.05, 0] == 0.0)
        if penumbra:
            assert between.all()
        else:
            assert 0.2 < unlit_share < 0.8  # the hard edge runs through the band


def test_open_plane_under_a_uniform_sky_gets_pi_l():
    sky = np.array([0.2, 0.4, 0.8])
    result, _, radiosity = lit_floor(sky=sky)
    np.testing.assert_allclose(radiosity, np.broadcast_to(RHO * np.pi * sky, radiosity.shape), rtol=1e-12)
    assert next(e for e in result.report.effects if e.name == "sky").enabled


def test_closed_room_is_unaffected_by_the_sky():
    room = scenes.furnace_cube(0.5, 0.0, spacing=1 / 4)
    room.surfaces[5].emission[:] = 1.0  # a glowing ceiling keeps the scene lit
    dark_sky = bake(room, BakeSettings(spacing=1 / 4, visibility="on", threshold=1e-4))
    bright = Scene(room.surfaces, [], np.array([5.0, 5.0, 5.0]))
    with_sky = bake(bright, BakeSettings(spacing=1 / 4, visibility="on", threshold=1e-4))
    np.testing.assert_array_equal(with_sky.element_radiosity, dark_sky.element_radiosity)
    # The automatic decision skips rays between walls of this convex room, but not the sky's.
    auto = bake(bright, BakeSettings(spacing=1 / 4, threshold=1e-4))
    assert not next(e for e in auto.report.effects if e.name == "occlusion").enabled
    np.testing.assert_allclose(auto.element_radiosity, dark_sky.element_radiosity, rtol=1e-9, atol=1e-12)


def test_lamp_outside_a_closed_room_does_not_light_it():
    room = scenes.furnace_cube(0.5, 0.0, spacing=1 / 4)
    lamps = [Lamp("bulb", "point", power=1e3, position=(0.5, 0.5, 3.0)),
             Lamp("sun", "sun", power=5.0, direction=(0.3, 0.2, -1.0)),
             Lamp("panel", "area", power=1e3, position=(0.5, 0.5, 1.5), direction=(0, 0, -1))]
    result = bake(Scene(room.surfaces, lamps), BakeSettings(spacing=1 / 4))
    assert result.element_radiosity.max() == 0.0


def test_textured_reflectance_shows_its_pattern_under_a_sun():
    texture = np.zeros((2, 2, 3))
    texture[:, 0] = (0.8, 0.1, 0.1)  # left half red
    texture[:, 1] = (0.1, 0.1, 0.8)  # right half blue
    surface = floor(rho=1.0)  # flat 1 times the texture: the texture is the colour
    surface.textures = [np.repeat(np.repeat(texture, 16, axis=0), 16, axis=1)]
    surface.material_uv = np.array([[[0, 0], [1, 0], [1, 1], [0, 1]]], float)
    surface.reflectance_texture = np.array([0])
    result = bake(Scene([surface], [Lamp("sun", "sun", power=2.0, direction=(0, 0, -1))]), BakeSettings(spacing=SPACING))
    x = result.element_positions[:, 0]
    left, right = result.element_radiosity[x < -0.1], result.element_radiosity[x > 0.1]
    np.testing.assert_allclose(left, np.array([[1.6, 0.2, 0.2]]).repeat(len(left), 0), rtol=1e-9)
    np.testing.assert_allclose(right, np.array([[0.2, 0.2, 1.6]]).repeat(len(right), 0), rtol=1e-9)
    assert next(e for e in result.report.effects if e.name == "textures").enabled


def test_scene_lit_only_by_nothing_is_refused_and_bad_lamps_are_named():
    with pytest.raises(BakeInputError, match="no light"):
        bake(Scene([floor()]), BakeSettings(spacing=SPACING))
    with pytest.raises(BakeInputError, match="lamp 'bad'"):
        bake(Scene([floor()], [Lamp("bad", "point", power=float("nan"))]), BakeSettings(spacing=SPACING))
    with pytest.raises(BakeInputError, match="lamp 'odd'"):
        bake(Scene([floor()], [Lamp("odd", "laser", power=1.0)]), BakeSettings(spacing=SPACING))
