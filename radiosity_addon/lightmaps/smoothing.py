"""The gathered texels' bounced light, filtered in texel space.

A texel that gathers its bounced light (texel_light.gather_stencil: under a table, beside a contact)
takes the estimate of GATHER_RAYS rays, whose noise would show as specks among the interpolated
texels round it. Its bounced light is instead the weighted mean of the bounced light of the texels
within SMOOTHING_TEXELS of it in its lightmap, gathering or interpolated, that lie on its surface
sheet (in its tangent plane, facing its way, as near in the scene as in the lightmap, with nothing
between them: not across the foot of a wall) and see the same surroundings (texel_light.view_distances), as lightmappers filter their final gather. The
filter is fixed weights on the texels' values, so it follows the solve at the cost of one sparse
product. Interpolated texels keep their own value.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..transport.visibility import Visibility
from .receivers import Receivers
from .stencil import Stencil
from .texel_light import NORMAL_COS, same_surroundings

SMOOTHING_TEXELS = 3  # the filter's radius, in texels of the lightmap


@dataclass
class Smoothing:
    """The texels `rows` take the weighted mean of `filter` (a Stencil over texels); the others
    keep their value."""

    rows: np.ndarray
    filter: Stencil

    def apply(self, values: np.ndarray) -> np.ndarray:
        """(T, C) `values`, the rows smoothed."""
        if not len(self.rows):
            return values
        smoothed = values.copy()
        smoothed[self.rows] = self.filter.apply(values)[self.rows]
        return smoothed


def smoothing(receivers: Receivers, sizes: list[tuple[int, int] | None], texel_sizes: np.ndarray,
              rows: np.ndarray, views: np.ndarray, visibility: Visibility | None) -> Smoothing:
    """The filter of the texels `rows` (the gathering ones): `sizes`, each surface's lightmap (width,
    height) (None: no lightmap); `texel_sizes` (T,) each texel's side in scene units; `views` (len(rows), 5)
    the view distances of the texels `rows`, and those of the others are not needed: a neighbour
    that interpolates is taken where its own distances are unknown (it interpolates because its
    elements saw what it sees); `visibility`: the tracer of what blocks a segment between two
    surface points (None: occlusion is off)."""
    count = len(receivers)
    rows = np.asarray(rows, dtype=np.int64)
    if not len(rows):
        return Smoothing(rows, Stencil(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0), count))
    width = np.array([s[0] if s else 0 for s in sizes], dtype=np.int64)
    height = np.array([s[1] if s else 0 for s in sizes], dtype=np.int64)
    base = np.concatenate([[0], np.cumsum(width * height)])
    surface = receivers.surface
    index = np.full(int(base[-1]), -1, dtype=np.int64)
    index[base[surface] + receivers.texel] = np.arange(count)
    view_of = np.full((count, views.shape[1]), np.nan)
    view_of[rows] = views
    s, w, h = surface[rows], width[surface[rows]], height[surface[rows]]
    x, y = receivers.texel[rows] % w, receivers.texel[rows] // w
    position, normal, size = receivers.position[rows], receivers.normal[rows], texel_sizes[rows]
    reach = SMOOTHING_TEXELS + 0.5
    all_rows, all_cols, all_weights = [], [], []
    for dy in range(-SMOOTHING_TEXELS, SMOOTHING_TEXELS + 1):
        for dx in range(-SMOOTHING_TEXELS, SMOOTHING_TEXELS + 1):
            r2 = dx * dx + dy * dy
            if r2 > SMOOTHING_TEXELS * SMOOTHING_TEXELS:
                continue
            nx, ny = x + dx, y + dy
            inside = np.flatnonzero((nx >= 0) & (nx < w) & (ny >= 0) & (ny < h))
            other = index[base[s[inside]] + ny[inside] * w[inside] + nx[inside]]
            found = other >= 0
            inside, other = inside[found], other[found]
            offset = receivers.position[other] - position[inside]
            distance2 = np.einsum("kd,kd->k", offset, offset)
            height_off = np.abs(np.einsum("kd,kd->k", offset, normal[inside]))
            # as near in the scene as in the lightmap (not a texel of another chart packed beside),
            # in the tangent plane and facing the same way
            sheet = ((distance2 <= (1.5 * (np.sqrt(r2) + 1.0) * size[inside]) ** 2)
                     & (height_off * height_off <= 0.25 * distance2 + 1e-12)
                     & (np.einsum("kd,kd->k", receivers.normal[other], normal[inside]) > NORMAL_COS))
            theirs = view_of[other]
            known = ~np.isnan(theirs[:, 0])
            same = np.ones(len(other), dtype=bool)
            same[known] = same_surroundings(views[inside[known]], theirs[known], 0.0)
            keep = sheet & same
            all_rows.append(rows[inside[keep]])
            all_cols.append(other[keep])
            all_weights.append(np.full(int(keep.sum()), (1.0 - r2 / (reach * reach)) ** 2))
    stencil_rows, cols, weights = np.concatenate(all_rows), np.concatenate(all_cols), np.concatenate(all_weights)
    if visibility is not None:
        apart = np.flatnonzero(stencil_rows != cols)
        ends = [visibility.lift(receivers.position[k], receivers.normal[k]) for k in (stencil_rows[apart], cols[apart])]
        weights[apart] *= visibility.visible_lifted(*ends)
    total = np.bincount(stencil_rows, weights=weights, minlength=count)
    return Smoothing(rows, Stencil(stencil_rows, cols, weights / total[stencil_rows], count))
