"""Each effect is simulated only when the scene calls for it: for every effect a scene that needs it
(auto turns it on) and one that does not (auto turns it off, and the result equals forced-on)."""
from __future__ import annotations

import numpy as np
import pytest

from radiosity_addon import scenes
from radiosity_addon.bake import bake
from radiosity_addon.scene import Lamp, Scene
from radiosity_addon.settings import BakeSettings
from radiosity_addon.solvers.stop import HALF_DISPLAY_STEP


def decision(result, name: str):
    return next(e for e in result.report.effects if e.name == name)


def test_occlusion_off_in_a_convex_room_and_equal_to_tracing():
    spacing = 1 / 8
    scene = scenes.furnace_cube(0.5, 1.0, spacing=spacing)
    auto = bake(scene, BakeSettings(spacing=spacing, threshold=1e-3))
    traced = bake(scene, BakeSettings(spacing=spacing, threshold=1e-3, visibility="on"))
    assert not decision(auto, "occlusion").enabled and "convex" in decision(auto, "occlusion").reason
    assert auto.report.rays_cast == 0 and traced.report.rays_cast > 0
    # Inside a convex room every ray is unblocked, so tracing changes nothing.
    np.testing.assert_array_equal(auto.element_radiosity, traced.element_radiosity)


def test_occlusion_on_with_blocks_traces_only_what_can_block():
    spacing = 0.2
    auto = bake(scenes.cornell_box(), BakeSettings(spacing=spacing, threshold=1e-3))
    traced = bake(scenes.cornell_box(), BakeSettings(spacing=spacing, threshold=1e-3, visibility="on"))
    assert decision(auto, "occlusion").enabled and not decision(auto, "occlusion").forced
    # The walls have nothing behind them and are left out of the ray tracer: only the blocks' 20
    # triangles (5 faces each, no bottoms) and the light's 2 (the ceiling lies behind it) are traced.
    assert decision(auto, "occlusion").reason.startswith("22 of 38 triangles")
    assert auto.report.rays_cast == traced.report.rays_cast > 0
    # Same answer: walls that cannot block only differ through float32 grazing hits along them,
    # bounded here by 0.1% of the brightest reflector.
    peak = traced.element_radiosity[scenes_reflectors(traced)].max()
    assert np.abs(auto.element_radiosity - traced.element_radiosity).max() < 1e-3 * peak


def scenes_reflectors(result) -> np.ndarray:
    return result.element_radiosity.max(axis=1) < result.element_radiosity.max()  # everything but the light


def test_colour_grey_scene_solves_one_channel_with_the_same_answer():
    spacing = 1 / 8
    scene = scenes.furnace_cube(0.5, 1.0, spacing=spacing)
    grey = bake(scene, BakeSettings(spacing=spacing, threshold=1e-3))
    rgb = bake(scene, BakeSettings(spacing=spacing, threshold=1e-3, colour="on"))
    assert not decision(grey, "colour").enabled
    np.testing.assert_allclose(grey.element_radiosity, rgb.element_radiosity, rtol=1e-12)
    coloured = bake(scenes.cornell_box(), BakeSettings(spacing=0.3, max_shots=10))
    assert decision(coloured, "colour").enabled


def test_interreflection_off_when_nothing_reflects():
    spacing = 1 / 16
    black = scenes.parallel_squares(spacing=spacing, reflectance=0.0)
    auto = bake(black, BakeSettings(spacing=spacing))
    forced = bake(black, BakeSettings(spacing=spacing, interreflection="on"))
    assert not decision(auto, "interreflection").enabled
    assert auto.report.shots == 0  # black receivers gain nothing, so even the emitter need not shoot
    np.testing.assert_array_equal(auto.element_radiosity, forced.element_radiosity)
    lit = bake(scenes.parallel_squares(spacing=spacing), BakeSettings(spacing=spacing))
    assert decision(lit, "interreflection").enabled


def test_interreflection_off_when_no_surface_faces_another():
    """A lamp over a lone floor: nothing can bounce, so nothing shoots and the answer is the lamp's."""
    spacing = 1 / 16
    floor = scenes.quad_surface("floor", [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], 0.5, 0.0, spacing)
    scene = Scene([floor], [Lamp("bulb", "point", power=10.0, position=(0, 0, 1))])
    auto = bake(scene, BakeSettings(spacing=spacing))
    forced = bake(scene, BakeSettings(spacing=spacing, interreflection="on"))
    assert not decision(auto, "interreflection").enabled and "faces another" in decision(auto, "interreflection").reason
    assert auto.report.shots == 0 and auto.report.rays_cast == 0
    np.testing.assert_array_equal(auto.element_radiosity, forced.element_radiosity)


def test_surfaces_no_light_can_reach_are_not_sampled():
    spacing = 1 / 16
    base = scenes.parallel_squares(spacing=spacing)
    # A square under the emitter facing down, away from everything that emits or reflects.
    away = scenes.quad_surface("underside", [[0, 0, -0.5], [0, 1, -0.5], [1, 1, -0.5], [1, 0, -0.5]], 0.5, 0.0, spacing)
    scene = Scene([*base.surfaces, away])
    auto = bake(scene, BakeSettings(spacing=spacing))
    full = bake(scene, BakeSettings(spacing=spacing, unreachable="on"))
    assert not decision(auto, "unreachable surfaces").enabled
    assert auto.report.vpl_count == full.report.vpl_count - 16 * 16
    assert np.all(full.element_radiosity[full.element_surface == 2] == 0.0)
    for index in (0, 1):
        np.testing.assert_array_equal(auto.element_radiosity[auto.element_surface == index], full.element_radiosity[full.element_surface == index])
    assert decision(bake(base, BakeSettings(spacing=spacing)), "unreachable surfaces").enabled


def lamp_lit_cornell_box() -> Scene:
    """The Cornell box with its ceiling panel dark and a point lamp under the ceiling instead."""
    box = scenes.cornell_box()
    box.surfaces[0].emission[:] = 0.0
    return Scene(box.surfaces, [Lamp("bulb", "point", power=60.0, position=(0, 0, 1.9))])


@pytest.mark.parametrize("make", [scenes.cornell_box, lamp_lit_cornell_box], ids=["emitting-panel", "lamp"])
def test_automatic_convergence_changes_no_texel_by_half_a_display_step(make):
    """The automatic stop leaves less than half an 8-bit step (at sRGB's steepest slope, of the
    brightest reflector) between its answer and a run converged 1000 times further; lamp light
    counts as reflected light, so a lamp-lit scene stops by the same rule."""
    spacing = 0.25
    auto = bake(make(), BakeSettings(spacing=spacing))
    tight = bake(make(), BakeSettings(spacing=spacing, threshold=1e-7))
    assert auto.report.converged and "8-bit" in auto.report.stop_reason
    assert auto.report.solve_method == tight.report.solve_method
    assert auto.report.shots + auto.report.gathers < tight.report.shots + tight.report.gathers
    reflector = scenes_reflectors(tight) if make is scenes.cornell_box else np.ones(len(tight.element_radiosity), bool)
    peak = tight.element_radiosity[reflector].max()
    assert np.abs(tight.element_radiosity - auto.element_radiosity).max() <= HALF_DISPLAY_STEP * peak
