"""Stand-in elements (merged elements of detailed meshes) take their direct light and their form
factors from the texels they cover (lightmaps/stand_ins.py). Each test states the rule and derives
its tolerance in its docstring."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from radiosity_addon import scenes
from radiosity_addon.bake import bake
from radiosity_addon.elements.sampling import ElementSet
from radiosity_addon.lightmaps import stand_ins
from radiosity_addon.lightmaps.receivers import Receivers
from radiosity_addon.lightmaps.stand_ins import StandInTexels, measured_factors, restricted_light
from radiosity_addon.lightmaps.texel_light import GATHER_RAYS
from radiosity_addon.scene import Scene
from radiosity_addon.settings import BakeSettings
from radiosity_addon.stages import lighting
from radiosity_addon.transport.visibility import Visibility

UP, SIDE, DOWN = np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, -1.0])


def element_set(position: np.ndarray, normal: np.ndarray, exact: np.ndarray) -> ElementSet:
    count = len(position)
    return ElementSet(position=position, normal=normal, area=np.ones(count), reflectance=np.zeros((count, 3)),
                      emission=np.zeros((count, 3)), surface=np.zeros(count, dtype=np.int64),
                      patch=np.zeros(count, dtype=np.int64), texel=np.full(count, -1), footprint=np.zeros((count, 8, 3)),
                      exact_footprint=exact)


def test_merged_elements_take_the_mean_direct_light_of_the_texels_nearest_them():
    """A merged element's one point may sit in shadow while most of its area is lit: its direct
    light becomes the mean over the texels it is the nearest of (of its surface, facing its way).
    Two merged elements on a floor, a texel-exact one beside them (no texel's owner), one far off,
    and a wall's texels (facing across: nobody's): each merged element takes the mean of the floor
    texels on its side; the exact one, and the one no texel is nearest to, keep their own."""
    position = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [9.0, 9.0, 0.0]])
    elements = element_set(position, np.tile(UP, (4, 1)), np.array([False, False, True, False]))
    own = np.arange(1.0, 5.0)[:, None] * np.ones(3)
    xs = np.linspace(-0.4, 2.4, 15)  # floor texels, each nearest to the merged element at x = 0 or 1 (within 1.5)
    floor = np.column_stack([xs, np.zeros_like(xs), np.zeros_like(xs)])
    wall = np.array([[0.2, 0.0, 0.5], [0.3, 0.0, 0.6]])  # facing +x: never an element facing up
    receivers = SimpleNamespace(position=np.vstack([floor, wall]), normal=np.vstack([np.tile(UP, (15, 1)), np.tile(SIDE, (2, 1))]),
                                surface=np.zeros(17, dtype=np.int64))
    direct = np.vstack([np.column_stack([xs] * 3), np.full((2, 3), 100.0)])
    lit = restricted_light(own, direct, StandInTexels.of(receivers, elements, spacing=1.0))
    nearest = (xs > 0.5).astype(int)
    for element in (0, 1):
        assert lit[element] == pytest.approx(np.full(3, xs[nearest == element].mean()))
    assert (lit[2:] == own[2:]).all()


def closed_boxes(*corners) -> Visibility:
    """A tracer of closed boxes wound outwards, each given by its (low, high) corners."""
    triangles = []
    for low, high in corners:
        for a, b, c, d in scenes.box_faces(low, high, inward=False):
            triangles += [[a, b, c], [a, c, d]]
    return Visibility(np.asarray(triangles, dtype=float))


def test_a_stand_in_takes_its_light_and_its_rays_from_its_texels_outside_closed_objects():
    """A ray can only land on a stand-in's open part, so it stands for that part's light: given
    the scene's tracer, its texels inside a closed object (a floor's under a block standing on it:
    Visibility.enclosed) are left out of it, unless it has no other (then it keeps them, and
    stays nearest to its texels). Two stand-ins on a floor with texels every 0.2 m (those at
    x < 0.5 nearest the first), a block over x < 0.25 holding four of the first's five, and a third
    stand-in whose only texels are inside a block of their own: the first keeps its one texel
    outside, the second all of its own, the third both of its."""
    position = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [9.0, 9.0, 0.0]])
    elements = element_set(position, np.tile(UP, (3, 1)), np.zeros(3, dtype=bool))
    xs = np.linspace(-0.4, 2.4, 15)
    floor = np.column_stack([xs, np.zeros_like(xs), np.zeros_like(xs)])
    buried = np.array([[8.9, 9.0, 0.0], [9.1, 9.0, 0.0]])
    receivers = SimpleNamespace(position=np.vstack([floor, buried]), normal=np.tile(UP, (17, 1)),
                                surface=np.zeros(17, dtype=np.int64))
    tracer = closed_boxes(((-0.5, -0.5, -0.1), (0.25, 0.5, 0.5)), ((8.5, 8.5, -0.1), (9.5, 9.5, 0.5)))
    every = StandInTexels.of(receivers, elements, spacing=1.0)
    opened = StandInTexels.of(receivers, elements, spacing=1.0, tracer=tracer)
    assert sorted(every.texel[every.element == 0]) == [0, 1, 2, 3, 4]
    assert sorted(opened.texel[opened.element == 0]) == [4]
    assert sorted(opened.texel[opened.element == 1]) == sorted(every.texel[every.element == 1]) == list(range(5, 15))
    assert sorted(opened.texel[opened.element == 2]) == [15, 16]


def test_a_stand_in_no_texel_covers_takes_the_mean_direct_light_of_its_faces():
    """A back sheet's stand-in has no texel, and its own point may lie off its faces (inside a
    lampshade, nearer the bulb): its direct light becomes the area-weighted mean over the centres
    of the faces nearest it (FACE_POINTS at most). A 1 m floor of two triangles under a stand-in
    0.3 m above it: a light of 1 at the first face's centre and 3 at the second's gives 2; a
    covered stand-in, and one with no face near it, keep their own."""
    position = np.array([[0.0, 0.0, 0.3], [5.0, 5.0, 0.0], [0.45, 0.45, 0.0]])
    elements = element_set(position, np.tile(UP, (3, 1)), np.array([False, False, False]))
    a, b, c, d = (-0.5, -0.5, 0.0), (0.5, -0.5, 0.0), (0.5, 0.5, 0.0), (-0.5, 0.5, 0.0)
    triangles = np.array([[a, b, c], [a, c, d]])
    covered = StandInTexels(np.array([0]), np.array([2]))  # element 2 has a texel
    faces = stand_ins.FacePoints.of(triangles, np.zeros(2, dtype=np.int64), elements, covered, spacing=0.5)
    assert sorted(faces.element.tolist()) == [0, 0]
    np.testing.assert_allclose(faces.normal, np.tile(UP, (2, 1)))
    np.testing.assert_allclose(np.sort(faces.position, axis=0), np.sort(triangles.mean(axis=1), axis=0))
    own = np.arange(1.0, 4.0)[:, None] * np.ones(3)
    light = np.where((faces.position[:, 0] > faces.position[:, 1])[:, None], 1.0, 3.0) * np.ones(3)
    lit = faces.restricted(own, light)
    np.testing.assert_allclose(lit[0], 2.0)
    assert (lit[1:] == own[1:]).all()


def point_to_rectangle(a: float, b: float, c: float) -> float:
    """Lambert's factor from a point to an a x b rectangle parallel to it, its normal through a
    corner, at distance c (form_factors.md)."""
    x, y = a / c, b / c
    return (x / np.sqrt(1 + x * x) * np.arctan(y / np.sqrt(1 + x * x))
            + y / np.sqrt(1 + y * y) * np.arctan(x / np.sqrt(1 + y * y))) / (2 * np.pi)


def stand_in_under_ceiling() -> tuple[ElementSet, Visibility]:
    """A stand-in at the origin facing up (element 0), and a 2 x 2 m ceiling square 1 m above it
    facing down, tiled by 8 x 8 exact elements; the tracer of that square."""
    grid = (np.arange(8) + 0.5) / 8 * 2.0 - 1.0
    gx, gy = (g.ravel() for g in np.meshgrid(grid, grid, indexing="ij"))
    ceiling = np.column_stack([gx, gy, np.ones(len(gx))])
    elements = element_set(np.vstack([[0.0, 0.0, 0.0], ceiling]), np.vstack([UP, np.tile(DOWN, (len(ceiling), 1))]),
                           np.array([False] + [True] * len(ceiling)))
    square = np.array([[-1.0, -1.0, 1.0], [1.0, -1.0, 1.0], [1.0, 1.0, 1.0], [-1.0, 1.0, 1.0]])
    return elements, Visibility(np.stack([square[[0, 1, 2]], square[[0, 2, 3]]]), scene_diagonal=4.0)


def test_a_stand_in_receives_what_its_texels_see(monkeypatch):
    """A stand-in on a floor under a 2 x 2 m ceiling square 1 m up, its texels spread over the unit
    square below the ceiling's centre. Its measured row must sum to the share of its texels' cosine
    rays that meet the ceiling: the mean over the texels of Lambert's factor to the square (each the
    sum over the square's four corner rectangles, form_factors.md), each ray's share going to the
    ceiling element nearest where it lands. 256 texels x GATHER_RAYS rays make a binomial share with
    a standard deviation of sqrt(F (1 - F) / 8192) = 0.0055 at F = 0.5 (the rays are stratified, so
    less): four of them bound it. Every landing ray finds a ceiling element (they tile the square
    at 0.25 m, well within the landing radius), so the floor element itself takes nothing."""
    monkeypatch.setattr(stand_ins, "TEXELS_PER_STAND_IN", 256)
    side = 16
    s = (np.arange(side) + 0.5) / side
    u, v = (g.ravel() for g in np.meshgrid(s, s, indexing="ij"))
    count = len(u)
    texels = np.column_stack([u - 0.5, v - 0.5, np.zeros(count)])  # the unit square under the ceiling's centre
    zeros = np.zeros(count, dtype=np.int64)
    receivers = Receivers(position=texels, normal=np.tile(UP, (count, 1)), shading=np.tile(UP, (count, 1)), surface=zeros,
                          patch=zeros, texel=np.arange(count), reflectance=np.zeros((count, 3)), emission=np.zeros((count, 3)),
                          rotation=np.random.default_rng(5).random((count, 2)))
    elements, tracer = stand_in_under_ceiling()
    covered = StandInTexels.of(receivers, elements, spacing=1.0)
    assert len(covered.texel) == count and (covered.element == 0).all()
    shares = []
    measured = measured_factors(receivers, covered, elements, spacing=1.0, tracer=tracer, progress=shares.append)
    assert shares and shares[-1] == 1.0 and shares == sorted(shares)  # the bar follows the rays' blocks to their end
    assert list(measured.receivers) == [0] and (measured.rows == 0).all() and (measured.cols > 0).all()
    exact = np.mean([sum(point_to_rectangle(abs(cx - x), abs(cy - y), 1.0) for cx in (-1, 1) for cy in (-1, 1))
                     for x, y, _ in texels])
    assert measured.factors.sum() == pytest.approx(exact, abs=4 * np.sqrt(exact * (1 - exact) / (count * 32)))


def test_a_stand_in_no_texel_covers_measures_its_factors_from_its_own_point():
    """A back sheet has no lightmap, so no texel is nearest to its stand-ins; each casts its rays from
    its own point instead (where its direct light is taken), TEXELS_PER_STAND_IN x GATHER_RAYS of
    them. One such stand-in 1 m under the centre of a 2 x 2 m ceiling square, with no texel at all:
    its row sums to the share of its cosine rays that meet the square, Lambert's factor from that
    point (the sum over the square's four corner rectangles, form_factors.md). 1024 stratified rays
    make a binomial share with a standard deviation of at most sqrt(F (1 - F) / 1024) = 0.016;
    four of them bound it. The analytic kernel it had before gave a sheet's stand-ins about half
    the light their rays see on the decimated Sponza."""
    elements, tracer = stand_in_under_ceiling()
    none = np.zeros(0, dtype=np.int64)
    receivers = Receivers(position=np.zeros((0, 3)), normal=np.zeros((0, 3)), shading=np.zeros((0, 3)), surface=none,
                          patch=none, texel=none, reflectance=np.zeros((0, 3)), emission=np.zeros((0, 3)),
                          rotation=np.zeros((0, 2)))
    measured = measured_factors(receivers, StandInTexels(none, none), elements, spacing=1.0, tracer=tracer)
    assert measured is not None and list(measured.receivers) == [0] and (measured.cols > 0).all()
    exact = 4 * point_to_rectangle(1.0, 1.0, 1.0)
    rays = stand_ins.TEXELS_PER_STAND_IN * GATHER_RAYS
    assert measured.factors.sum() == pytest.approx(exact, abs=4 * np.sqrt(exact * (1 - exact) / rays))


def test_a_closed_mesh_of_stand_ins_measures_rows_summing_to_one(monkeypatch):
    """The furnace of irregular triangles (test_real_meshes.py): every element is a stand-in, and in
    a closed cube every ray from a texel meets a face and lands on an element facing it, so each
    measured row sums to 1 (float64 rounding of 1 / 32 shares) where the analytic kernel's
    square footprints err near the edges."""
    from test_real_meshes import jittered_grid

    faces = scenes.box_faces((0, 0, 0), (1, 1, 1), inward=True)
    surfaces = [jittered_grid(f[0], f[1] - f[0], f[3] - f[0], 24, seed=k, name=f"face{k}", reflectance=(0.5,) * 3,
                              emission=(1.0,) * 3) for k, f in enumerate(faces)]
    caught = {}

    def stop(kernel, *args, **kwargs):
        caught["kernel"] = kernel
        raise KeyboardInterrupt

    monkeypatch.setattr(lighting, "solve", stop)
    with pytest.raises(KeyboardInterrupt):
        bake(Scene(surfaces), BakeSettings(spacing=1 / 8, texel_size=1 / 16))
    kernel = caught["kernel"]
    measured = kernel.measured
    assert not kernel.elements.exact_footprint.any() and measured.replaced.all()
    sums = np.bincount(measured.rows, weights=measured.factors, minlength=measured.count)
    np.testing.assert_allclose(sums, 1.0, rtol=1e-12)
