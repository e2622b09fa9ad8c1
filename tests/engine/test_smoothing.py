"""The bounced light of texels beside a shadow: the elements a texel interpolates see what it sees
(texel_light.view_distances), and the texels that gather instead are filtered in texel space
(lightmaps/smoothing.py)."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from radiosity_addon.lightmaps.receivers import Receivers
from radiosity_addon.lightmaps.smoothing import SMOOTHING_TEXELS, smoothing
from radiosity_addon.lightmaps.texel_light import interpolation_stencil, view_distances
from radiosity_addon.transport.visibility import Visibility

UP = np.array([0.0, 0.0, 1.0])


class Elements(SimpleNamespace):
    def __len__(self) -> int:
        return len(self.position)


def square(z: float, half: float) -> list:
    """Two triangles of the square |x|, |y| <= half at height z, wound to face up."""
    a, b, c, d = (-half, -half, z), (half, -half, z), (half, half, z), (-half, half, z)
    return [[a, b, c], [a, c, d]]


def receivers_at(position: np.ndarray, texel: np.ndarray, normal: np.ndarray | None = None) -> Receivers:
    count = len(position)
    normal = np.tile(UP, (count, 1)) if normal is None else normal
    zeros = np.zeros(count, dtype=np.int64)
    return Receivers(position=position, normal=normal, shading=normal, surface=zeros, patch=zeros, texel=texel,
                     reflectance=np.zeros((count, 3)), emission=np.zeros((count, 3)),
                     rotation=np.random.default_rng(1).random((count, 2)))


def test_a_texel_under_a_table_takes_no_light_from_the_open_floor_beside_it():
    """A 4 m floor and a 1 m table top 0.5 m above its middle. Elements every 0.25 m on the floor,
    interpolated over 1.5 spacings: a texel under the table near its edge has elements in the open
    within reach, and the ray between them is clear (both on the floor). Their surroundings differ
    (the table 0.5 m above the texel, the open sky above the element), so with the view distances
    the texel interpolates only elements under the table; without them it takes open-floor ones too
    (the brightening of a table's shadow this rule removes). Texels whose tilted views meet the table
    where no element's do gather instead."""
    tracer = Visibility(np.array(square(0.0, 2.0) + square(0.5, 0.5)), 6.0)
    g = np.arange(-1.875, 2.0, 0.25)
    x, y = (a.ravel() for a in np.meshgrid(g, g, indexing="ij"))
    element_position = np.column_stack([x, y, np.zeros(len(x))])
    elements = Elements(position=element_position, normal=np.tile(UP, (len(x), 1)))
    t = np.linspace(-0.45, 0.45, 19)
    tx, ty = (a.ravel() for a in np.meshgrid(t, t, indexing="ij"))
    texels = receivers_at(np.column_stack([tx, ty, np.zeros(len(tx))]), np.arange(len(tx)))
    under = (np.abs(x) < 0.5) & (np.abs(y) < 0.5)
    views = (tracer, view_distances(tracer, elements.position, elements.normal))
    plain, _ = interpolation_stencil(texels, elements, 0.25, tracer)
    seeing, weak = interpolation_stencil(texels, elements, 0.25, tracer, views=views)
    assert (~under[plain.cols]).any()  # without the rule the open floor reaches under the table
    assert under[seeing.cols].all()
    assert len(np.unique(seeing.rows)) + len(weak) == len(tx)  # the rest gather
    assert len(weak) < len(tx) / 2


def plane(width: int, height: int, size: float, shift: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Texel centres of a width x height lightmap laid flat at `size` a texel, and their indices."""
    y, x = np.divmod(np.arange(width * height), width)
    position = np.column_stack([(x + 0.5) * size, (y + 0.5) * size, np.zeros(width * height)])
    if shift is not None:
        position = position + shift
    return position, np.arange(width * height)


def test_the_filter_keeps_constant_and_linear_light():
    """Every texel gathers, on one flat chart: the filter is a normalised weighted mean, so a
    constant comes back exactly everywhere, and its weights are symmetric about the texel, so a
    linear gradient comes back exactly wherever the whole radius lies on the chart."""
    width = height = 16
    size = 0.1
    position, texel = plane(width, height, size)
    receivers = receivers_at(position, texel)
    rows = np.arange(width * height)
    views = np.full((len(rows), 5), 2.0)
    filtered = smoothing(receivers, [(width, height)], np.full(len(rows), size), rows, views, None)
    constant = np.full((len(rows), 3), 0.7)
    assert np.allclose(filtered.apply(constant), 0.7, rtol=1e-12)
    ramp = np.column_stack([position[:, 0], position[:, 1], position[:, 0] - 2 * position[:, 1]])
    y, x = np.divmod(texel, width)
    inner = (x >= SMOOTHING_TEXELS) & (x < width - SMOOTHING_TEXELS) & (y >= SMOOTHING_TEXELS) & (y < height - SMOOTHING_TEXELS)
    assert np.allclose(filtered.apply(ramp)[inner], ramp[inner], atol=1e-12)
    noise = np.random.default_rng(2).normal(size=(len(rows), 1))
    assert filtered.apply(noise)[inner].std() < 0.5 * noise[inner].std()  # a mean of 29 texels


def test_the_filter_does_not_mix_charts_sides_or_surroundings():
    """Four charts side by side in one lightmap, each 8 texels wide, all gathering: the second lies
    far from the first in the scene (packed beside it), the third faces another way, the fourth
    sees other surroundings (a ceiling near above it); and texels that do not gather keep their
    value. Each chart's light stays its own."""
    width, height, size = 32, 8, 0.1
    position, texel = plane(width, height, size)
    y, x = np.divmod(texel, width)
    chart = x // 8
    position[chart == 1] += np.array([0.0, 0.0, 5.0])
    normal = np.tile(UP, (len(texel), 1))
    normal[chart == 2] = np.array([0.0, 1.0, 0.0])
    views = np.full((len(texel), 5), 2.0)
    views[chart == 3, 0] = 0.3
    receivers = receivers_at(position, texel, normal)
    gathering = np.flatnonzero(x % 8 != 7)  # each chart's last column interpolates
    values = np.repeat(chart.astype(float)[:, None], 3, axis=1) + 10.0 * (x % 8 == 7)[:, None]
    filtered = smoothing(receivers, [(width, height)], np.full(len(texel), size), gathering, views[gathering], None)
    out = filtered.apply(values)
    assert np.array_equal(out[x % 8 == 7], values[x % 8 == 7])
    lone = gathering[(x[gathering] % 8) < 7 - SMOOTHING_TEXELS]  # out of the interpolating column's reach
    assert np.allclose(out[lone], values[lone], rtol=1e-12)


def test_the_filter_does_not_reach_across_the_foot_of_a_wall():
    """One floor chart with a thin wall standing across it: texels on either side of its foot are
    neighbours in the lightmap, in one plane and facing one way, but the wall stands between them,
    so the light of one side never reaches the other (without the rays between them it would)."""
    width, height, size = 16, 8, 0.1
    position, texel = plane(width, height, size)
    receivers = receivers_at(position, texel)
    a, b, c, d = (0.8, -1.0, 0.0), (0.8, 1.0, 0.0), (0.8, 1.0, 1.0), (0.8, -1.0, 1.0)
    wall = Visibility(np.array([[a, b, c], [a, c, d]]), 3.0)
    right = position[:, 0] > 0.8
    values = np.repeat(right.astype(float)[:, None], 3, axis=1)
    rows, views = np.arange(len(texel)), np.full((len(texel), 5), 2.0)
    sizes = np.full(len(texel), size)
    assert not np.allclose(smoothing(receivers, [(width, height)], sizes, rows, views, None).apply(values), values)
    assert np.allclose(smoothing(receivers, [(width, height)], sizes, rows, views, wall).apply(values), values, rtol=0, atol=1e-12)
