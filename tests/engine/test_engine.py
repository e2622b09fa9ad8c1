"""The bake engine against ground truth (no bpy): analytic form factors, Lambert's exact
point-to-polygon factor, the furnace identity, power balance, shadows and determinism."""
from __future__ import annotations

import json

import numpy as np
import pytest

from radiosity_addon import scenes
from radiosity_addon.bake import bake
from radiosity_addon.scene import Scene
from radiosity_addon.settings import BakeSettings
from radiosity_addon.transport.form_factors import point_polygon

# Area-averaged factors from ../shared/reference/form_factors.md (Howell's catalogue).
F_PARALLEL_UNIT = 0.199825
F_PERPENDICULAR_UNIT = 0.200044
RHO, EMISSION = 0.5, 1.0


def receiver_mean(result, index: int = 1) -> float:
    """Area-weighted mean radiosity of one surface, from its VPLs (not its dilated pixels)."""
    mine = result.element_surface == index
    return float(result.element_radiosity[mine, 0].mean())


@pytest.mark.parametrize(
    "make, truth",
    [(scenes.parallel_squares, F_PARALLEL_UNIT), (scenes.perpendicular_squares, F_PERPENDICULAR_UNIT)],
    ids=["parallel", "perpendicular"],
)
def test_unit_square_pairs_match_rho_e_f_and_converge(make, truth):
    """Receiver mean = rho E F within 1% at spacing 1/32, and the error falls from 1/16 to 1/32.
    The emitter has rho = 0, so nothing comes back and the first shot is the whole answer."""
    errors = []
    for spacing in (1 / 16, 1 / 32):
        result = bake(make(spacing=spacing, emission=EMISSION, reflectance=RHO), BakeSettings(spacing=spacing))
        errors.append(abs(receiver_mean(result) / (RHO * EMISSION * truth) - 1.0))
    assert errors[1] < 0.01
    assert errors[1] < errors[0]


def test_first_shot_matches_lamberts_exact_factor_at_every_far_receiver():
    """Each receiver texel holds rho E F_Lambert(p_j -> emitter). Away from the near field, the error
    is the midpoint rule over the emitter's texels plus the disc kernel's A/(pi d^2) bias: both below
    (1/32)^2 / pi ~ 3e-4 relative at d >= 1, so 0.2% is a bound with margin."""
    spacing = 1 / 32
    scene = scenes.parallel_squares(spacing=spacing, emission=EMISSION, reflectance=RHO)
    result = bake(scene, BakeSettings(spacing=spacing, interreflection="off"))
    mine = result.element_surface == 1
    points = result.element_positions[mine]
    normals = np.tile([0.0, 0.0, -1.0], (len(points), 1))
    exact = point_polygon(points, normals, scene.surfaces[0].positions)
    got = result.element_radiosity[mine, 0]
    np.testing.assert_allclose(got, RHO * EMISSION * exact, rtol=2e-3)


def test_first_shot_perpendicular_away_from_shared_edge():
    """Perpendicular pair, receivers at least a quarter of the side from the shared edge."""
    spacing = 1 / 32
    scene = scenes.perpendicular_squares(spacing=spacing, emission=EMISSION, reflectance=RHO)
    result = bake(scene, BakeSettings(spacing=spacing, interreflection="off"))
    mine = result.element_surface == 1
    points = result.element_positions[mine]
    far = points[:, 2] >= 0.25
    normals = np.tile([1.0, 0.0, 0.0], (int(far.sum()), 1))
    exact = point_polygon(points[far], normals, scene.surfaces[0].positions)
    np.testing.assert_allclose(result.element_radiosity[mine][far, 0], RHO * EMISSION * exact, rtol=3e-3)


@pytest.mark.parametrize("exact_uv", [True, False], ids=["texel-aligned UVs", "xatlas UVs"])
def test_furnace_every_vpl_within_one_percent(exact_uv):
    """Closed unit cube, uniform rho = 0.5 and emission E: B = E / (1 - rho) at every VPL, corners
    included. Converged to a residual bound of 1e-4, far below the 1% asked."""
    spacing = 1 / 8
    scene = scenes.furnace_cube(RHO, EMISSION, spacing=spacing, exact_uv=exact_uv)
    result = bake(scene, BakeSettings(spacing=spacing, threshold=1e-4))
    assert result.report.converged
    expected = EMISSION / (1 - RHO)
    np.testing.assert_allclose(result.element_radiosity, expected, rtol=0.01)


def closed_coloured_box(spacing: float) -> Scene:
    """A closed box of differently coloured walls lit by a quad just under the ceiling: the
    power-balance scene. The light's edges lie on ceiling texel edges (at spacings 1/8 and 1/16), so
    no ceiling texel is half in the light's shadow: a point sample there would book its whole area
    as dark, an O(spacing) discretisation error that is not what this test measures."""
    colours = [(0.7, 0.1, 0.1), (0.1, 0.6, 0.1), (0.6, 0.6, 0.6), (0.5, 0.5, 0.8), (0.8, 0.8, 0.8), (0.3, 0.3, 0.3)]
    faces = scenes.box_faces((0, 0, 0), (1, 1, 1), inward=True)
    surfaces = [scenes.quad_surface(f"wall{k}", f, colours[k], 0.0, spacing) for k, f in enumerate(faces)]
    light = np.array([[0.375, 0.375, 0.999], [0.375, 0.625, 0.999], [0.625, 0.625, 0.999], [0.625, 0.375, 0.999]])
    surfaces.append(scenes.quad_surface("light", light, 0.4, (10.0, 9.0, 8.0), spacing / 2))
    return Scene(surfaces)


def test_power_balance_in_a_closed_scene():
    """Absorbed = emitted: sum (1 - rho)(B - E) A / rho = sum E A within 0.5%, converged to a
    residual bound of 1e-5. Every surface reflects, so B records what each one absorbs."""
    spacing = 1 / 16
    result = bake(closed_coloured_box(spacing), BakeSettings(spacing=spacing, threshold=1e-5))
    from radiosity_addon.elements.sampling import ElementSet, place_elements

    # The same VPLs, in the engine's order, for their areas and materials.
    elements = ElementSet.concatenate([place_elements(s, k) for k, s in enumerate(closed_coloured_box(spacing).surfaces)])
    b = result.element_radiosity
    rho = elements.reflectance
    absorbed = float((elements.area[:, None] * (1 - rho) * (b - elements.emission) / rho).sum())
    emitted = float((elements.area[:, None] * elements.emission).sum())
    assert result.report.converged
    assert absorbed == pytest.approx(emitted, rel=0.005)


def test_no_shot_delivers_more_than_rho_max_times_what_it_sent():
    from radiosity_addon.elements.sampling import ElementSet, place_elements
    from radiosity_addon.solvers.kernel import ShotKernel

    spacing = 1 / 8
    scene = closed_coloured_box(spacing)
    elements = ElementSet.concatenate([place_elements(s, k) for k, s in enumerate(scene.surfaces)])
    kernel = ShotKernel(elements, None)
    rho_max = float(elements.reflectance.max())
    for shooter in range(len(elements)):
        receivers, factor = kernel.shot(shooter)
        delivered = elements.reflectance[receivers] * (elements.area[receivers] * factor)[:, None]
        assert (delivered.sum(axis=0) <= rho_max * elements.area[shooter] * (1 + 1e-6)).all()


def shadow_scene(spacing: float) -> Scene:
    """A 0.2-wide emitter centred under a unit receiver at height 1; at height 0.5 a black plate
    covers x < 0.5. Receivers at x < 0.4 see none of the emitter, x > 0.6 all of it, x ~ 0.5 half."""
    emitter = scenes.quad_surface("emitter", [[0.4, 0.4, 0], [0.6, 0.4, 0], [0.6, 0.6, 0], [0.4, 0.6, 0]], 0.0, 1.0, spacing)
    receiver = scenes.quad_surface("receiver", [[0, 0, 1], [0, 1, 1], [1, 1, 1], [1, 0, 1]], 0.5, 0.0, spacing)
    plate = scenes.quad_surface("plate", [[-1, -1, 0.5], [0.5, -1, 0.5], [0.5, 2, 0.5], [-1, 2, 0.5]], 0.0, 0.0, spacing * 4)
    return Scene([emitter, receiver, plate])


def test_occluder_casts_the_shadow_it_should():
    spacing = 1 / 32
    settings = dict(spacing=spacing, interreflection="off")
    shadowed = bake(shadow_scene(spacing), BakeSettings(visibility="auto", **settings))
    open_sky = bake(shadow_scene(spacing), BakeSettings(visibility="off", **settings))
    assert next(e for e in shadowed.report.effects if e.name == "occlusion").enabled  # auto saw the plate
    mine = shadowed.element_surface == 1
    x = shadowed.element_positions[mine, 0]
    lit = shadowed.element_radiosity[mine, 0]
    unblocked = open_sky.element_radiosity[mine, 0]
    assert (unblocked > 0).all()
    assert np.all(lit[x < 0.38] == 0.0)
    np.testing.assert_allclose(lit[x > 0.62], unblocked[x > 0.62], rtol=1e-12)
    half = np.abs(x - 0.5) < 1 / 32
    ratio = lit[half] / unblocked[half]
    assert half.any() and np.all((ratio > 0.35) & (ratio < 0.65))


def test_same_input_gives_bit_identical_textures():
    first = bake(scenes.cornell_box(), BakeSettings(spacing=0.25))
    second = bake(scenes.cornell_box(), BakeSettings(spacing=0.25))
    for a, b in zip(first.lightmaps, second.lightmaps):
        assert a.pixels.tobytes() == b.pixels.tobytes()


def test_report_says_what_happened_and_is_json():
    result = bake(scenes.cornell_box(), BakeSettings(spacing=0.25, max_shots=50))
    report = result.report
    assert report.shots == 50 and not report.converged and "shot cap" in report.stop_reason
    assert report.vpl_count == len(result.element_positions) and report.rays_cast > 0
    assert 0 < report.residual and set(report.seconds) >= {"lightmap", "sampling", "solve", "textures"}
    data = json.loads(report.to_json())
    assert data["shots"] == 50 and {e["name"] for e in data["effects"]} >= {"occlusion", "colour", "interreflection"}


def test_lightmaps_are_finite_radiance_with_dilated_borders():
    result = bake(scenes.cornell_box(), BakeSettings(spacing=0.2))
    for lightmap in result.lightmaps:
        pixels = lightmap.pixels
        assert pixels.dtype == np.float32 and pixels.shape == (lightmap.height, lightmap.width, 4)
        assert np.isfinite(pixels).all() and (pixels >= 0).all()
    # Radiance = radiosity / pi at each VPL's own texel.
    room = result.lightmaps[0]
    mine = result.element_surface == 0
    flat = room.pixels.reshape(-1, 4)
    # Texels written by VPLs and the ring grown around them are opaque; the rest stays transparent.
    assert 0 < flat[:, 3].sum() < len(flat)
    assert np.isclose(flat[:, :3].max(), result.element_radiosity[mine].max() / np.pi, rtol=1e-6)


def test_matrix_and_shooting_bake_the_same_light():
    """The factor matrix is used for small scenes; a shot cap (which counts shots) makes the bake
    shoot. Both solve the same equations with the same factors to a residual bound t, so their
    radiosities differ by at most what the two bounds allow: the power difference
    sum_j A_j |B_j - B'_j| <= 2 t x the emitted power (plus float32 factor rounding, 1e-6)."""
    spacing, t = 0.25, 1e-4
    matrix = bake(scenes.cornell_box(), BakeSettings(spacing=spacing, threshold=t))
    # A cap far above the shots needed: the threshold stops the shooting.
    shooting = bake(scenes.cornell_box(), BakeSettings(spacing=spacing, threshold=t, max_shots=10**9))
    assert matrix.report.solve_method == "accelerated" and matrix.report.gathers > 0 and matrix.report.shots == 0
    assert shooting.report.solve_method == "southwell" and shooting.report.shots > 0 and shooting.report.gathers == 0
    assert matrix.report.converged and shooting.report.converged
    difference = np.abs(matrix.element_radiosity - shooting.element_radiosity).sum(axis=1)
    # Texel areas are spacing^2 except clipped border texels (smaller), so spacing^2 bounds each area.
    power_difference = spacing**2 * float(difference.sum())
    assert power_difference <= (2 * t + 1e-6) * matrix.report.emitted_power
