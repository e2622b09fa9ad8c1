"""Lightmap UV parametrisation with xatlas, and its mapping back to a mesh's face corners."""
from __future__ import annotations

import numpy as np

from .geometry import triangle_normals
from .scene import Surface
from .settings import BakeInputError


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
