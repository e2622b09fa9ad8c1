"""VPL placement through the lightmap parametrisation: one VPL per covered texel.

Each VPL stands for its texel's footprint on the surface: the texel square, clipped to the patch
in UV space and mapped to world space through the triangle it falls in; the VPL sits at the
footprint's centroid. The footprint gives the
VPL's area (rescaled so a patch's VPLs add up to the patch's area exactly) and is the polygon the
near-field form factor integrates over.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import clip_polygons, polygon_area_2d, polygon_area_3d, polygon_centroid_3d, triangle_normals
from .scene import Surface

INSIDE_TOLERANCE = 1e-4  # texels; a centre on an edge counts as inside (xatlas puts chart borders on
# texel centres, and its float32 UVs land within ~1e-6 texel of them)
FOOTPRINT_CORNERS = 8


@dataclass
class VPLSet:
    """All VPLs of a scene, float64 arrays, one row per VPL.

    position, normal (N, 3); area (N,); reflectance, emission (N, 3);
    surface (N,) index into scene.surfaces; patch (N,) patch index within its surface;
    texel (N,) flat texel index y * width + x in its surface's lightmap, -1 if it owns none;
    footprint (N, 8, 3) world-space polygon it stands for (unused corners repeat corner 0).
    """

    position: np.ndarray
    normal: np.ndarray
    area: np.ndarray
    reflectance: np.ndarray
    emission: np.ndarray
    surface: np.ndarray
    patch: np.ndarray
    texel: np.ndarray
    footprint: np.ndarray

    def __len__(self) -> int:
        return len(self.area)

    @staticmethod
    def concatenate(parts: list["VPLSet"]) -> "VPLSet":
        return VPLSet(**{name: np.concatenate([getattr(p, name) for p in parts]) for name in VPLSet.__dataclass_fields__})


def _ragged_texels(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All integer (x, y) in each triangle's box [lo, hi]: returns owner triangle, x, y."""
    size = np.maximum(hi - lo + 1, 0)
    count = size[:, 0] * size[:, 1]
    owner = np.repeat(np.arange(len(lo)), count)
    start = np.concatenate([[0], np.cumsum(count)[:-1]])
    local = np.arange(int(count.sum())) - start[owner]
    x = lo[owner, 0] + local % np.maximum(size[owner, 0], 1)
    y = lo[owner, 1] + local // np.maximum(size[owner, 0], 1)
    return owner, x, y


def _barycentric(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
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


def place_vpls(surface: Surface, surface_index: int) -> VPLSet:
    """One VPL per lightmap texel whose centre falls on a patch of the surface, plus one at the
    centroid of any non-degenerate patch too small to contain a texel centre."""
    width, height = surface.lightmap_size
    tris, patch_of_tri = surface.triangles()
    slots = surface.triangle_corner_slots()
    corner_xyz = surface.positions[tris]  # (T, 3, 3)
    texel_space = np.array([width, height], dtype=np.float64)
    # Texel coordinates with texel centres on integers.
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
    owner, x, y = _ragged_texels(lo, hi)
    centre = np.stack([x, y], axis=1).astype(np.float64)
    bary = _barycentric(centre, corner_st[owner, 0], corner_st[owner, 1], corner_st[owner, 2])
    inside = (bary >= -INSIDE_TOLERANCE).all(axis=1)
    owner, x, y, bary = owner[inside], x[inside], y[inside], bary[inside]
    texel = y * width + x
    # A texel centre on an edge shared by two triangles belongs to the first one.
    texel, first = np.unique(texel, return_index=True)
    owner, bary = owner[first], bary[first]
    centre_st = np.stack([texel % width, texel // width], axis=1).astype(np.float64)

    patch = patch_of_tri[owner]
    footprint, fp_area = _footprints(surface, centre_st, owner, patch, corner_st, corner_xyz)
    # A VPL sits at the centroid of what it stands for: the texel centre inside a chart, pulled in
    # from a chart border (xatlas puts borders on texel centres). Shooting from the border itself
    # would misplace a quarter-texel footprint by a quarter texel, and a VPL on a concave edge would
    # lie on the other wall's plane.
    position = polygon_centroid_3d(footprint)

    # Patches with no texel centre on them still get one VPL at their centroid.
    has_vpl = np.zeros(surface.patch_count, dtype=bool)
    has_vpl[patch] = True
    tiny_tri = np.flatnonzero(usable & ~has_vpl[patch_of_tri])
    tiny_patch, first_tri = np.unique(patch_of_tri[tiny_tri], return_index=True)
    if len(tiny_patch):
        tri_of_tiny = tiny_tri[first_tri]
        tiny_position, tiny_footprint, tiny_area = _patch_polygons(surface, tiny_patch)
        uv_centre = surface.lightmap_uv[tiny_patch, :3].mean(axis=1) * texel_space - 0.5
        tiny_x = np.clip(np.rint(uv_centre[:, 0]), 0, width - 1).astype(np.int64)
        tiny_y = np.clip(np.rint(uv_centre[:, 1]), 0, height - 1).astype(np.int64)
        tiny_texel = tiny_y * width + tiny_x
        tiny_texel[np.isin(tiny_texel, texel)] = -1
        texel = np.concatenate([texel, tiny_texel])
        owner = np.concatenate([owner, tri_of_tiny])
        patch = np.concatenate([patch, tiny_patch])
        position = np.concatenate([position, tiny_position])
        footprint = np.concatenate([footprint, tiny_footprint])
        fp_area = np.concatenate([fp_area, tiny_area])

    # Rescale so each patch's VPLs stand for exactly the patch's area (energy is conserved per patch).
    patch_area = np.zeros(surface.patch_count)
    np.add.at(patch_area, patch_of_tri[usable], area3d[usable])
    weight = np.where(fp_area > 0, fp_area, 0.0)
    total_weight = np.zeros(surface.patch_count)
    np.add.at(total_weight, patch, weight)
    even_split = patch_area[patch] / np.bincount(patch, minlength=surface.patch_count)[patch]
    area = np.where(total_weight[patch] > 0, weight * patch_area[patch] / np.where(total_weight[patch] > 0, total_weight[patch], 1.0), even_split)

    count = len(area)
    return VPLSet(
        position=position,
        normal=normal[owner],
        area=area,
        reflectance=surface.reflectance[patch],
        emission=surface.emission[patch],
        surface=np.full(count, surface_index, dtype=np.int64),
        patch=patch,
        texel=texel,
        footprint=footprint,
    )


def _footprints(surface, centre_st, owner, patch, corner_st, corner_xyz) -> tuple[np.ndarray, np.ndarray]:
    """Texel squares clipped to their patch's UV polygon, mapped to world space through the
    VPL's triangle. Returns (N, 8, 3) polygons and their (N,) areas."""
    count = len(centre_st)
    square = centre_st[:, None, :] + np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])
    poly = np.zeros((count, FOOTPRINT_CORNERS, 2))
    poly[:, :4] = square
    poly[:, 4:] = square[:, :1]
    vertex_count = np.full(count, 4)
    width, height = surface.lightmap_size
    patch_st = surface.lightmap_uv[patch] * np.array([width, height]) - 0.5  # (N, 4, 2)
    is_tri = surface.patch_corners[patch, 3] < 0
    patch_st[is_tri, 3] = patch_st[is_tri, 0]
    orientation = np.sign(polygon_area_2d(patch_st))
    orientation[orientation == 0] = 1.0
    for edge in range(4):
        a = patch_st[:, edge]
        b = patch_st[:, (edge + 1) % 4]
        direction = b - a
        degenerate = np.abs(direction).sum(axis=1) < 1e-12
        # Inward normal of the edge for a polygon of the given orientation.
        inward = orientation[:, None] * np.stack([-direction[:, 1], direction[:, 0]], axis=1)
        distance = np.einsum("nkd,nd->nk", poly - a[:, None, :], inward)
        distance[degenerate] = 1.0
        clipped, new_count = clip_polygons(poly, vertex_count, distance + 1e-12)
        poly = np.zeros((count, FOOTPRINT_CORNERS, 2))
        keep = min(clipped.shape[1], FOOTPRINT_CORNERS)
        poly[:, :keep] = clipped[:, :keep]
        poly[:, keep:] = clipped[:, :1]
        vertex_count = np.minimum(new_count, FOOTPRINT_CORNERS)
    # Map UV polygon corners to world space through the affine map of the VPL's triangle.
    tri_st = corner_st[owner]
    flat = poly.reshape(-1, 2)
    rep = np.repeat(np.arange(count), FOOTPRINT_CORNERS)
    bary = _barycentric(flat, tri_st[rep, 0], tri_st[rep, 1], tri_st[rep, 2])
    world = np.einsum("mk,mkd->md", bary, corner_xyz[owner][rep]).reshape(count, FOOTPRINT_CORNERS, 3)
    return world, polygon_area_3d(world)


def _patch_polygons(surface: Surface, patches: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centroid, (n, 8, 3) polygon and area of whole patches (for patches smaller than a texel)."""
    corners = surface.patch_corners[patches]
    is_tri = corners[:, 3] < 0
    idx = np.where(is_tri[:, None], np.concatenate([corners[:, :3], corners[:, :1]], axis=1), corners)
    xyz = surface.positions[idx]  # (n, 4, 3)
    poly = np.concatenate([xyz, np.repeat(xyz[:, :1], FOOTPRINT_CORNERS - 4, axis=1)], axis=1)
    area = polygon_area_3d(poly)
    centroid = xyz[:, :3].mean(axis=1)
    centroid[~is_tri] = xyz[~is_tri].mean(axis=1)
    return centroid, poly, area
