"""Lightmap UV parametrisation with xatlas, and its mapping back to a mesh's face corners."""
from __future__ import annotations

import numpy as np

from dataclasses import dataclass

from .geometry import polygon_area_2d, triangle_normals
from .scene import Surface
from .settings import BakeInputError

INSIDE_TOLERANCE = 1e-4  # texels; a centre on an edge counts as inside (xatlas puts chart borders on
# texel centres, and its float32 UVs land within ~1e-6 texel of them)


def parametrize(surface: Surface, spacing: float, padding: int) -> tuple[np.ndarray, tuple[int, int]]:
    """Make lightmap UVs for one surface with xatlas at 1/spacing texels per scene unit.

    Returns (P, 4, 2) UVs per patch corner and the atlas (width, height). Degenerate (zero-area)
    triangles are left out of the atlas and get UV (0, 0); they carry no VPLs.
    """
    import xatlas

    tris, patch_of_tri = surface.triangles()
    slots = surface.triangle_corner_slots()
    corners = surface.positions[tris]
    _, area = triangle_normals(corners)
    scale = float(np.ptp(surface.positions, axis=0).max()) if len(surface.positions) else 0.0
    keep = area > (1e-12 * scale * scale)
    if not keep.any():
        raise BakeInputError(f"object '{surface.name}' has no face with a non-zero area")
    # Recentre so float32 keeps the precision a far-from-origin object would lose.
    centre = surface.positions.mean(axis=0)
    positions = (surface.positions - centre).astype(np.float32)
    atlas = xatlas.Atlas()
    atlas.add_mesh(positions, tris[keep].astype(np.uint32))
    chart_options = xatlas.ChartOptions()
    pack_options = xatlas.PackOptions()
    pack_options.texels_per_unit = float(1.0 / spacing)
    pack_options.padding = int(padding)
    pack_options.bilinear = True
    atlas.generate(chart_options, pack_options)
    _, indices, uvs = atlas.get_mesh(0)
    tri_uv = np.zeros((len(tris), 3, 2))
    tri_uv[keep] = uvs.astype(np.float64)[indices]
    patch_uv = np.zeros((surface.patch_count, 4, 2))
    patch_uv[patch_of_tri[:, None], slots] = tri_uv
    # A quad's two triangles must agree on the corners they share, or one UV per corner cannot hold them.
    quad_tri = np.flatnonzero(keep & (np.arange(len(tris)) >= surface.patch_count))
    if len(quad_tri):
        patch = patch_of_tri[quad_tri]
        first = patch  # the first triangle of patch p is triangle p
        shared_first = tri_uv[first][:, [0, 2]]
        shared_second = tri_uv[quad_tri][:, [0, 1]]
        both = keep[first]
        gap = np.abs(shared_first - shared_second).max(axis=(1, 2)) * max(atlas.width, atlas.height)
        split = both & (gap > 1e-3)
        if split.any():
            face = int(surface.patch_source[patch[split][0]])
            raise BakeInputError(
                f"object '{surface.name}': the lightmap atlas split face {face} across two charts; "
                "triangulate that face or make it planar"
            )
    return patch_uv, (int(atlas.width), int(atlas.height))


def polygon_loop_uvs(polygon_sizes: np.ndarray, patch_uv: np.ndarray, patch_source: np.ndarray) -> np.ndarray:
    """One lightmap UV per face corner (loop), faces in order and corners in order.

    Inverts `scene.triangulate_polygons`: triangles and quads map slot k to corner k; an n-gon's fan
    patch (0, k, k + 1) gives corners 0, k and k + 1.
    """
    polygon_sizes = np.asarray(polygon_sizes, dtype=np.int64)
    loop_start = np.concatenate([[0], np.cumsum(polygon_sizes)[:-1]])
    uv = np.zeros((int(polygon_sizes.sum()), 2))
    first_patch_of = np.full(len(polygon_sizes), -1)
    order = np.arange(len(patch_source))
    first_patch_of[patch_source[::-1]] = order[::-1]
    for_small = polygon_sizes[patch_source] <= 4
    # triangles and quads
    small = np.flatnonzero(for_small)
    for slot in range(4):
        has = small[polygon_sizes[patch_source[small]] > slot]
        loops = loop_start[patch_source[has]] + slot
        uv[loops] = patch_uv[has, slot]
    # n-gon fans: patch k of a face covers corners 0, k + 1, k + 2
    fan = np.flatnonzero(~for_small)
    if len(fan):
        k = fan - first_patch_of[patch_source[fan]]
        base = loop_start[patch_source[fan]]
        first = first_patch_of[patch_source[fan]]
        later = k > 0
        # Fan patches of one face share corner 0 with the first patch and corner k + 1 with patch k - 1.
        gap = np.maximum(
            np.abs(patch_uv[fan, 0] - patch_uv[first, 0]).max(axis=1),
            np.where(later, np.abs(patch_uv[fan, 1] - patch_uv[np.maximum(fan - 1, 0), 2]).max(axis=1), 0.0),
        )
        if (gap > 1e-6).any():
            face = int(patch_source[fan[gap > 1e-6][0]])
            raise BakeInputError(f"the lightmap atlas split n-gon face {face} across charts; triangulate it")
        for slot, corner in ((0, np.zeros_like(k)), (1, k + 1), (2, k + 2)):
            uv[base + corner] = patch_uv[fan, slot]
    return uv


def ragged_texels(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All integer (x, y) in each triangle's box [lo, hi]: returns owner triangle, x, y."""
    size = np.maximum(hi - lo + 1, 0)
    count = size[:, 0] * size[:, 1]
    owner = np.repeat(np.arange(len(lo)), count)
    start = np.concatenate([[0], np.cumsum(count)[:-1]])
    local = np.arange(int(count.sum())) - start[owner]
    x = lo[owner, 0] + local % np.maximum(size[owner, 0], 1)
    y = lo[owner, 1] + local // np.maximum(size[owner, 0], 1)
    return owner, x, y


def barycentric(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """(M, 2) points in (M, 2) triangles -> (M, 3) barycentric coordinates (degenerate -> -1s)."""
    v0, v1, v2 = b - a, c - a, p - a
    den = v0[:, 0] * v1[:, 1] - v1[:, 0] * v0[:, 1]
    ok = np.abs(den) > 1e-300
    safe = np.where(ok, den, 1.0)
    beta = (v2[:, 0] * v1[:, 1] - v1[:, 0] * v2[:, 1]) / safe
    gamma = (v0[:, 0] * v2[:, 1] - v2[:, 0] * v0[:, 1]) / safe
    bary = np.stack([1.0 - beta - gamma, beta, gamma], axis=1)
    bary[~ok] = -1.0
    return bary



@dataclass
class TexelCover:
    """Which lightmap texels a surface covers: each covered texel's centre lies on one triangle.

    texel (M,) flat index y * width + x; owner (M,) the triangle holding its centre (a centre on an
    edge shared by two triangles belongs to the first); bary (M, 3) the centre's barycentric
    coordinates in it. Per triangle (`Surface.triangles` order): patch_of_tri, corner_st (T, 3, 2)
    texel coordinates (texel centres on integers), corner_xyz (T, 3, 3), unit normal, area, and
    usable (non-degenerate in space and in the atlas).
    """

    texel: np.ndarray
    owner: np.ndarray
    bary: np.ndarray
    triangles: np.ndarray
    patch_of_tri: np.ndarray
    corner_st: np.ndarray
    corner_xyz: np.ndarray
    normal: np.ndarray
    area: np.ndarray
    usable: np.ndarray


def cover_texels(surface: Surface) -> TexelCover:
    """The texels of `surface.lightmap_uv` (size `surface.lightmap_size`) whose centres fall on a triangle."""
    width, height = surface.lightmap_size
    tris, patch_of_tri = surface.triangles()
    slots = surface.triangle_corner_slots()
    corner_xyz = surface.positions[tris]  # (T, 3, 3)
    texel_space = np.array([width, height], dtype=np.float64)
    corner_st = surface.lightmap_uv[patch_of_tri[:, None], slots] * texel_space - 0.5  # (T, 3, 2)
    normal, area3d = triangle_normals(corner_xyz)
    area_st = np.abs(polygon_area_2d(corner_st))
    scale = max(float(np.ptp(surface.positions, axis=0).max()), 1e-300)
    usable = (area3d > 1e-12 * scale * scale) & (area_st > 1e-12)
    lo = np.ceil(corner_st.min(axis=1) - INSIDE_TOLERANCE).astype(np.int64)
    hi = np.floor(corner_st.max(axis=1) + INSIDE_TOLERANCE).astype(np.int64)
    lo = np.clip(lo, 0, [width - 1, height - 1])
    hi = np.clip(hi, 0, [width - 1, height - 1])
    hi[~usable] = lo[~usable] - 1
    owner, x, y = ragged_texels(lo, hi)
    centre = np.stack([x, y], axis=1).astype(np.float64)
    bary = barycentric(centre, corner_st[owner, 0], corner_st[owner, 1], corner_st[owner, 2])
    inside = (bary >= -INSIDE_TOLERANCE).all(axis=1)
    owner, x, y, bary = owner[inside], x[inside], y[inside], bary[inside]
    texel, first = np.unique(y * width + x, return_index=True)
    return TexelCover(texel, owner[first], bary[first], tris, patch_of_tri, corner_st, corner_xyz, normal, area3d, usable)
