"""The few elements much brighter than the rest light the texels by the texels' own rays
(lightmaps/hot_elements.py): a chair seat's shadow under a lampshade is as sharp as the texels."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from test_smoothing import receivers_at, square

from radiosity_addon.lightmaps.hot_elements import (
    HOT_POWER,
    HOT_RATIO,
    corrections,
    hot_elements,
    point_factors,
    texel_rays,
)
from radiosity_addon.lightmaps.stencil import Stencil
from radiosity_addon.lightmaps.texel_light import interpolation_stencil
from radiosity_addon.transport.visibility import Visibility

SPACING = 0.25
SOURCE = np.array([0.0, 0.0, 2.0])  # the hot element, facing down
SEAT = (0.5, 0.3)  # a square seat of half-width 0.3 at z = 0.5: its shadow on the floor is |x|, |y| < 0.4


class Elements(SimpleNamespace):
    def __len__(self) -> int:
        return len(self.position)


def floor_under_a_source():
    """Floor elements every SPACING over 4 m, the hot element 2 m above the middle (the last), the
    seat between them; floor texels every 5 cm over the middle 2 m."""
    g = np.arange(-2.0, 2.0 + 1e-9, SPACING)
    x, y = np.meshgrid(g, g)
    floor = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    elements = Elements(position=np.vstack([floor, SOURCE]), normal=np.vstack([np.tile([0.0, 0.0, 1.0], (len(floor), 1)), [0, 0, -1.0]]),
                        area=np.append(np.full(len(floor), SPACING**2), 0.04))
    tris = np.array(square(0.0, 2.0) + square(SEAT[0], SEAT[1]) + square(SOURCE[2], 0.1), dtype=np.float64)
    t = np.arange(-1.0, 1.0 + 1e-9, 0.05)
    tx, ty = np.meshgrid(t, t)
    texels = np.stack([tx.ravel(), ty.ravel(), np.zeros(tx.size)], axis=1)
    return elements, Visibility(tris, 6.0), receivers_at(texels, np.arange(len(texels)))


def under(points: np.ndarray) -> np.ndarray:
    """Whether the segment from each floor point to the source meets the seat (at a quarter of the way up)."""
    return (np.abs(0.75 * points[:, :2]) < SEAT[1]).all(axis=1)


def hot_light(elements, visibility, receivers, corrected: bool) -> tuple[np.ndarray, np.ndarray]:
    """Each texel's light from the hot element per unit of its radiosity: the interpolation of the
    elements' exact values (the point factor, where the seat does not hide the element), plus the
    corrections; and the exact value at the texels."""
    hot = np.array([len(elements) - 1])
    stencil, weak = interpolation_stencil(receivers, elements, SPACING, visibility)
    assert not len(weak)
    exact_elements = point_factors(elements.position, elements.normal, elements, hot)[:, 0] * ~under(elements.position)
    exact_elements[hot] = 0.0
    value = stencil.apply(exact_elements[:, None])[:, 0]
    if corrected:
        none = Stencil(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0), len(receivers.position))
        rays = texel_rays(receivers.position, receivers.shading, receivers.normal, elements, hot, visibility)
        extra = corrections(receivers.position, elements, hot, 1.5 * SPACING, visibility, stencil, none, rays)
        assert (extra.cols == hot[0]).all()
        value = value + np.bincount(extra.rows, extra.weights, minlength=len(value))
    exact = point_factors(receivers.position, receivers.normal, elements, hot)[:, 0] * ~under(receivers.position)
    return value, exact


def test_a_seat_casts_a_sharp_shadow_of_a_hot_element():
    """Interpolated from elements 25 cm apart, the seat's 80 cm shadow is blurred: texels inside it
    get a share of the light, texels beside it lose some. With each texel's own ray, inside it they
    get none, and beside it the exact light within the interpolation's own error."""
    elements, visibility, receivers = floor_under_a_source()
    inside = (np.abs(receivers.position[:, :2]) < 0.35).all(axis=1)
    ring = np.abs(receivers.position[:, :2]).max(axis=1)
    beside = (ring > 0.45) & (ring < 0.8)
    value, exact = hot_light(elements, visibility, receivers, corrected=False)
    lit = exact[beside].mean()
    assert value[inside].max() > 0.2 * lit and (value[beside] / exact[beside]).min() < 0.7
    value, exact = hot_light(elements, visibility, receivers, corrected=True)
    assert np.abs(value[inside]).max() <= 1e-12 * lit
    assert np.abs(value[beside] / exact[beside] - 1.0).max() < 0.05
    assert np.abs(value[ring > 0.9] / exact[ring > 0.9] - 1.0).max() < 0.05


def test_texels_whose_elements_all_see_the_element_take_no_correction():
    """Far from the seat, the texel and every element it interpolates see the hot element: nothing
    to correct, so no entry (the stencil stays as sparse as the shadows)."""
    elements, visibility, receivers = floor_under_a_source()
    hot = np.array([len(elements) - 1])
    stencil, _ = interpolation_stencil(receivers, elements, SPACING, visibility)
    none = Stencil(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0), len(receivers.position))
    rays = texel_rays(receivers.position, receivers.shading, receivers.normal, elements, hot, visibility)
    extra = corrections(receivers.position, elements, hot, 1.5 * SPACING, visibility, stencil, none, rays)
    ring = np.abs(receivers.position[extra.rows, :2]).max(axis=1)
    assert len(extra.rows) and ring.max() < 0.4 + 1.5 * SPACING + 1e-9


def test_a_gathering_texel_takes_a_hot_element_by_its_ray_not_its_gathering_rays():
    """A texel that gathers keeps its rays' picks of other elements and takes the hot element's
    light from its own ray instead of from the gathering rays that landed on it."""
    elements, visibility, receivers = floor_under_a_source()
    hot = np.array([len(elements) - 1])
    count = len(receivers.position)
    texel = int(np.argmin(np.linalg.norm(receivers.position - [0.8, 0.0, 0.0], axis=1)))  # lit
    empty = Stencil(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0), count)
    gathering = Stencil(np.array([texel, texel, texel]), np.array([hot[0], hot[0], 3]), np.full(3, 1 / 32), count)
    rays = texel_rays(receivers.position, receivers.shading, receivers.normal, elements, hot, visibility)
    extra = corrections(receivers.position, elements, hot, 1.5 * SPACING, visibility, empty, gathering, rays)
    mine = extra.rows == texel
    assert sorted(extra.cols[mine].tolist()) == [3, hot[0]]
    exact = point_factors(receivers.position[[texel]], receivers.normal[[texel]], elements, hot)[0, 0]
    assert extra.weights[mine & (extra.cols == hot[0])][0] == exact and extra.weights[mine & (extra.cols == 3)][0] == 1 / 32


def test_hot_elements_are_the_few_much_brighter_than_the_rest():
    """An element reflecting HOT_RATIO times the mean and HOT_POWER of the light is hot; in an evenly
    lit scene none is."""
    count = 400
    elements = Elements(area=np.full(count, 0.01), reflectance=np.full((count, 3), 0.5), position=np.zeros((count, 3)),
                        normal=np.tile([0.0, 0.0, 1.0], (count, 1)))
    even = np.ones((count, 3))
    assert len(hot_elements(elements, even)) == 0
    bright = even.copy()
    bright[7] = 4 * HOT_RATIO  # about HOT_RATIO times the new mean, and far more than HOT_POWER of the light
    assert hot_elements(elements, bright).tolist() == [7]
    assert HOT_POWER * count < 4 * HOT_RATIO
