"""element placement through the lightmap parametrisation: one element per covered texel.

Each element stands for its texel's footprint on the surface: the texel square, clipped to the patch
in UV space and mapped to world space through the triangle it falls in; the element sits at the
footprint's centroid. The footprint gives the element's area and is the polygon the near-field form
factor integrates over.

A patch edge inside a chart (shared with, or covered by, edges of neighbours of the same material
lying in the same plane: quads of one mesh, n-gon fans, T-junctions) does not clip: a texel
straddling it stands for its whole square, since no other texel covers the part across the edge.
Clipping there would leave a strip up to half a texel wide unsampled along every such edge, a hole
the near field sees (a wall texel next to one lost 20% of a floor's factor). Areas are rescaled so
the elements of each region of patches joined by such edges add up to the region's area exactly.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import clip_polygons, connected_components, polygon_area_2d, polygon_area_3d, polygon_centroid_3d
from ..lightmaps.atlas import barycentric, cover_texels, ragged_texels
from ..rows import Rows
from ..scene import Surface

EDGE_TOLERANCE = 1e-3  # texels; UV edge endpoints this close are one point (float32 UVs of ~1e4 texels)
COPLANAR_COS = 0.999  # neighbours whose normals are within ~2.6 degrees lie in one plane for a footprint
SPILL_TOLERANCE = 1e-3  # texel areas; a merged footprint may differ this much from the region it covers (float32 UVs)
FOOTPRINT_CORNERS = 8
# A quad folded along its diagonal by more than ~30 degrees (a twisted strip's; xatlas cuts such
# quads apart) has its footprints clipped to each triangle: lying flat on one triangle, a footprint
# hangs off the fold, inside the object under a convex fold (a twisted bar's quads folded 46 and 69
# degrees: furnace elements 50% off -> 6% and 11%). Below, a flat footprint's overhang costs less than
# the strip along the diagonal that clipping leaves unsampled (a 22-degree fold: walls 1.8% off flat,
# 4.2% clipped).
FOLDED_COS = 0.866


@dataclass
class ElementSet(Rows):
    """All elements of a scene, float64 arrays, one row per element.

    position, normal (N, 3); area (N,); reflectance, emission (N, 3);
    surface (N,) index into scene.surfaces; patch (N,) patch index within its surface;
    texel (N,) flat texel index y * width + x in its surface's lightmap, -1 if it owns none;
    footprint (N, 8, 3) world-space polygon it stands for (unused corners repeat corner 0);
    exact_footprint (N,) whether that polygon is the surface itself (a texel's or a patch's) rather
    than a square standing in for a merged element's area (merging.py).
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
    exact_footprint: np.ndarray

    @property
    def stand_in(self) -> np.ndarray:
        """(N,) the merged elements, whose footprint only stands in for their area."""
        return ~np.asarray(self.exact_footprint, dtype=bool)


def place_elements(surface: Surface, surface_index: int) -> ElementSet:
    """One element per lightmap texel whose centre falls on a patch of the surface, plus one at the
    centroid of every non-degenerate patch of a region (patches joined inside a chart) too small to
    contain a texel centre."""
    width, height = surface.lightmap_size
    cover = cover_texels(surface)
    texel, owner = cover.texel, cover.owner
    patch_of_tri, corner_st, corner_xyz = cover.patch_of_tri, cover.corner_st, cover.corner_xyz
    normal, area3d, usable = cover.normal, cover.area, cover.usable
    texel_space = np.array([width, height], dtype=np.float64)
    centre_st = np.stack([texel % width, texel // width], axis=1).astype(np.float64)

    patch = patch_of_tri[owner]
    patch_st = surface.lightmap_uv * texel_space - 0.5  # (P, 4, 2)
    is_tri = surface.patch_corners[:, 3] < 0
    patch_st[is_tri, 3] = patch_st[is_tri, 0]
    # Footprints are clipped to flat convex cells: a patch, or each triangle of a quad that is concave
    # in the atlas (the half-planes of a concave quad's edges cut away part of it) or folded.
    cell_st, cell_of_tri, cell_patch = _convex_cells(patch_st, patch_of_tri, corner_st, normal)
    cell_normal = np.zeros((len(cell_st), 3))
    cell_normal[cell_of_tri[::-1]] = normal[::-1]  # each cell's first triangle
    internal, region = _internal_edges(_materials(surface)[cell_patch], cell_st, cell_normal)
    cell = cell_of_tri[owner]
    footprint, fp_area = _footprints(centre_st, owner, cell, texel, (width, height), cell_st, internal, region, corner_st, corner_xyz)
    # An element sits at the centroid of what it stands for: the texel centre inside a chart, pulled in
    # from a chart border (xatlas puts borders on texel centres). Shooting from the border itself
    # would misplace a quarter-texel footprint by a quarter texel, and an element on a concave edge would
    # lie on the other wall's plane.
    position = polygon_centroid_3d(footprint)

    # Patches with no texel centre on them still get one element at their centroid, unless their region
    # has texels: those stand for the whole region, and their footprints reach across the edges
    # into such a patch (a needle between two texel centres would otherwise count twice).
    has_element = np.zeros(len(cell_st), dtype=bool)
    has_element[region[cell]] = True
    tiny_tri = np.flatnonzero(usable & ~has_element[region[cell_of_tri]])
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
        cell = np.concatenate([cell, cell_of_tri[tri_of_tiny]])
        position = np.concatenate([position, tiny_position])
        footprint = np.concatenate([footprint, tiny_footprint])
        fp_area = np.concatenate([fp_area, tiny_area])

    # Rescale so the elements of each region stand for exactly its area (energy is conserved per region
    # of one material, so per emitter).
    regions = len(cell_st)
    region_area = np.zeros(regions)
    np.add.at(region_area, region[cell_of_tri[usable]], area3d[usable])
    element_region = region[cell]
    weight = np.where(fp_area > 0, fp_area, 0.0)
    total_weight = np.zeros(regions)
    np.add.at(total_weight, element_region, weight)
    even_split = region_area[element_region] / np.bincount(element_region, minlength=regions)[element_region]
    has_weight = total_weight[element_region] > 0
    area = np.where(has_weight, weight * region_area[element_region] / np.where(has_weight, total_weight[element_region], 1.0), even_split)

    count = len(area)
    return ElementSet(
        position=position,
        normal=normal[owner],
        area=area,
        reflectance=surface.reflectance[patch],
        emission=surface.emission[patch],
        surface=np.full(count, surface_index, dtype=np.int64),
        patch=patch,
        texel=texel,
        footprint=footprint,
        exact_footprint=np.ones(count, dtype=bool),
    )


def _convex_cells(patch_st: np.ndarray, patch_of_tri: np.ndarray, corner_st: np.ndarray,
                  normal: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The flat convex pieces footprints are clipped to: every patch whose corners in the atlas
    ((P, 4, 2), a triangle's corner 3 repeating corner 0) all turn its way, and each triangle of a
    quad with a corner turning against it (concave in the atlas) or folded along its diagonal (its
    triangles' unit normals, (T, 3), further apart than FOLDED_COS). Returns (C, 4, 2) cell corners
    (a triangle's corner 3 repeating corner 0), (T,) each triangle's cell in `Surface.triangles`
    order (a quad's first triangle is row p, its second follows the patches) and (C,) each cell's
    patch."""
    count = len(patch_st)
    edge = np.roll(patch_st, -1, axis=1) - patch_st  # edge k runs from corner k to k + 1
    before = np.roll(edge, 1, axis=1)  # the edge arriving at corner k
    turn = before[..., 0] * edge[..., 1] - before[..., 1] * edge[..., 0]
    tolerance = 1e-9 * np.linalg.norm(before, axis=2) * np.linalg.norm(edge, axis=2)
    against = (np.sign(polygon_area_2d(patch_st))[:, None] * turn < -tolerance).any(axis=1)
    second_rows = np.arange(count, len(patch_of_tri))
    folded = np.einsum("td,td->t", normal[patch_of_tri[second_rows]], normal[second_rows]) < FOLDED_COS
    split = np.zeros(count, dtype=bool)
    split[patch_of_tri[second_rows]] = against[patch_of_tri[second_rows]] | folded
    first_rows = np.flatnonzero(split)
    second_rows = second_rows[split[patch_of_tri[second_rows]]]
    cells = patch_st.copy()
    cells[first_rows] = np.concatenate([corner_st[first_rows], corner_st[first_rows][:, :1]], axis=1)
    extra = np.concatenate([corner_st[second_rows], corner_st[second_rows][:, :1]], axis=1)
    cell_of_tri = patch_of_tri.copy()
    cell_of_tri[second_rows] = count + np.arange(len(second_rows))
    return np.concatenate([cells, extra]), cell_of_tri, np.concatenate([np.arange(count), patch_of_tri[second_rows]])


def _clip_to_patches(poly: np.ndarray, vertex_count: np.ndarray, patch_st: np.ndarray, open_edges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Clip UV polygons ((M, 8, 2), first vertex_count corners live) to the half-planes of their
    patches' edges ((M, 4, 2) corners, ccw or cw), except edges marked open ((M, 4) bool)."""
    count = len(poly)
    orientation = np.sign(polygon_area_2d(patch_st))
    orientation[orientation == 0] = 1.0
    for edge in range(4):
        a = patch_st[:, edge]
        direction = patch_st[:, (edge + 1) % 4] - a
        skip = (np.abs(direction).sum(axis=1) < 1e-12) | open_edges[:, edge]
        # Inward normal of the edge for a polygon of the given orientation.
        inward = orientation[:, None] * np.stack([-direction[:, 1], direction[:, 0]], axis=1)
        distance = np.einsum("nkd,nd->nk", poly - a[:, None, :], inward)
        distance[skip] = 1.0
        clipped, new_count = clip_polygons(poly, vertex_count, distance + 1e-12)
        poly = np.zeros((count, FOOTPRINT_CORNERS, 2))
        keep = min(clipped.shape[1], FOOTPRINT_CORNERS)
        poly[:, :keep] = clipped[:, :keep]
        poly[:, keep:] = clipped[:, :1]
        vertex_count = np.minimum(new_count, FOOTPRINT_CORNERS)
    return poly, vertex_count


def _footprints(centre_st, owner, patch, texel, size, patch_st, internal, region, corner_st, corner_xyz) -> tuple[np.ndarray, np.ndarray]:
    """Each element's texel square in UV, clipped to its patch, mapped to world space through the element's
    triangle. Returns (N, 8, 3) polygons and their (N,) areas.

    Across its patch's internal edges the square is clipped instead to the boundary edges of every
    patch of its region it touches, which is exact where the region is locally convex; where that
    polygon's area differs from what the region really covers of the square (a reflex chart corner),
    the square keeps the clip to its own patch, losing the part across the edge as before.
    """
    count = len(centre_st)
    square = centre_st[:, None, :] + np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])
    start = np.zeros((count, FOOTPRINT_CORNERS, 2))
    start[:, :4] = square
    start[:, 4:] = square[:, :1]
    four = np.full(count, 4)
    none_open = np.zeros((count, 4), dtype=bool)
    own, _ = _clip_to_patches(start, four, patch_st[patch], none_open)
    poly = own
    crossing = internal[patch].any(axis=1)
    if crossing.any():
        # Patches of the same region whose UV box reaches into the square of a crossing element.
        # Clipped to the atlas, so a box reaching past its edge never names a texel of the next row.
        width, height = size
        lo = np.clip(np.ceil(patch_st.min(axis=1) - 0.5).astype(np.int64), 0, [width - 1, height - 1])
        hi = np.clip(np.floor(patch_st.max(axis=1) + 0.5).astype(np.int64), 0, [width - 1, height - 1])
        toucher, x, y = ragged_texels(lo, hi)
        key = y * width + x
        sorted_texel = np.argsort(texel)
        at = np.clip(np.searchsorted(texel[sorted_texel], key), 0, count - 1)
        element = sorted_texel[at]
        hit = (texel[element] == key) & crossing[element] & (region[toucher] == region[patch[element]]) & (toucher != patch[element])
        element, toucher = element[hit], toucher[hit]
        # What the region covers of each square: its own piece plus every touching patch's piece.
        pieces, _ = _clip_to_patches(start[element], four[element], patch_st[toucher], none_open[element])
        covered = np.abs(polygon_area_2d(own)) + np.bincount(element, weights=np.abs(polygon_area_2d(pieces)), minlength=count)
        merged, merged_count = _clip_to_patches(start, four, patch_st[patch], internal[patch])
        order = np.argsort(element, kind="stable")
        element, toucher = element[order], toucher[order]
        rank = np.arange(len(element)) - np.searchsorted(element, element)
        for r in range(int(rank.max()) + 1 if len(rank) else 0):
            take = rank == r
            rows, q = element[take], toucher[take]
            merged[rows], merged_count[rows] = _clip_to_patches(merged[rows], merged_count[rows], patch_st[q], internal[q])
        exact = crossing & (np.abs(np.abs(polygon_area_2d(merged)) - covered) < SPILL_TOLERANCE)
        poly = np.where(exact[:, None, None], merged, own)
    poly = _drop_redundant_corners(poly)
    # Map UV polygon corners to world space through the affine map of the element's triangle.
    tri_st = corner_st[owner]
    flat = poly.reshape(-1, 2)
    rep = np.repeat(np.arange(count), FOOTPRINT_CORNERS)
    bary = barycentric(flat, tri_st[rep, 0], tri_st[rep, 1], tri_st[rep, 2])
    world = np.einsum("mk,mkd->md", bary, corner_xyz[owner][rep]).reshape(count, FOOTPRINT_CORNERS, 3)
    return world, polygon_area_3d(world)


def _drop_redundant_corners(poly: np.ndarray) -> np.ndarray:
    """Remove repeated and collinear corners of (N, K, 2) polygons (padding repeats corner 0), so a
    rectangle clipped along its own side stays a 4-corner quad (the footprint quadrature integrates
    quads by Gauss points and other polygons far more coarsely)."""
    n, k, _ = poly.shape
    rows = np.arange(n)[:, None]

    def pack(keep: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        order = np.argsort(~keep, axis=1, kind="stable")
        packed = poly_now[rows, order]
        count = keep.sum(axis=1)
        slot = np.arange(k)[None, :]
        packed = np.where((slot < count[:, None])[..., None], packed, packed[:, :1])
        return packed, count

    poly_now = poly
    same_as_previous = np.all(poly_now == np.roll(poly_now, 1, axis=1), axis=2)
    same_as_first = np.all(poly_now == poly_now[:, :1], axis=2)
    keep = ~(same_as_previous | same_as_first)
    keep[:, 0] = True
    poly_now, count = pack(keep)
    slot = np.arange(k)[None, :]
    safe = np.maximum(count, 1)[:, None]
    previous = poly_now[rows, (slot - 1) % safe]
    following = poly_now[rows, (slot + 1) % safe]
    a, b = poly_now - previous, following - poly_now
    cross = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    collinear = np.abs(cross) <= 1e-9 * np.linalg.norm(a, axis=2) * np.linalg.norm(b, axis=2)
    keep = (slot < count[:, None]) & ~(collinear & (count[:, None] > 3))
    keep[:, 0] |= ~keep.any(axis=1)
    poly_now, _ = pack(keep)
    return poly_now


def _materials(surface: Surface) -> np.ndarray:
    """(P,) a label per patch, equal for patches of the same material."""
    _, material = np.unique(
        np.column_stack([surface.reflectance, surface.emission, surface.reflectance_texture, surface.emission_texture]),
        axis=0, return_inverse=True)
    return material.reshape(-1)


def _internal_edges(material: np.ndarray, patch_st: np.ndarray, patch_normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Which edges of the cells (patches, or triangles of concave or folded quads: `_convex_cells`)
    lie inside a chart, and the regions they join.

    An edge is internal when edges of other cells of the same material, in the same plane and on
    its other side, cover it in UV: either one edge with the same endpoints (a shared edge) or
    several collinear ones (a T-junction). Returns (C, 4) bool, edge k running from corner k to
    k + 1, and (C,) region labels (cells joined through internal edges share one).
    """
    count = len(patch_st)
    a = patch_st.reshape(-1, 2)
    b = np.roll(patch_st, -1, axis=1).reshape(-1, 2)
    edge_patch = np.repeat(np.arange(count), 4)
    direction = b - a
    length = np.linalg.norm(direction, axis=1)
    live = length > EDGE_TOLERANCE
    orientation = np.sign(polygon_area_2d(patch_st))

    def compatible(e: np.ndarray, f: np.ndarray) -> np.ndarray:
        """Edges e and f (index arrays) bound neighbours that may share footprints."""
        p, q = edge_patch[e], edge_patch[f]
        facing = np.einsum("nd,nd->n", patch_normal[p], patch_normal[q]) > COPLANAR_COS
        # Neighbours in a consistently oriented chart run along a shared line in opposite directions.
        opposite = np.einsum("nd,nd->n", direction[e], direction[f]) < 0
        return (p != q) & (material[p] == material[q]) & facing & opposite & (orientation[p] == orientation[q]) & (orientation[p] != 0)

    internal = np.zeros(4 * count, dtype=bool)
    joined: list[np.ndarray] = []
    # Shared edges: the same two endpoints.
    ka, kb = np.rint(a / EDGE_TOLERANCE).astype(np.int64), np.rint(b / EDGE_TOLERANCE).astype(np.int64)
    a_first = (ka[:, 0] < kb[:, 0]) | ((ka[:, 0] == kb[:, 0]) & (ka[:, 1] < kb[:, 1]))
    key = np.where(a_first[:, None], np.hstack([ka, kb]), np.hstack([kb, ka]))
    edges = np.flatnonzero(live)
    _, group, size = np.unique(key[edges], axis=0, return_inverse=True, return_counts=True)
    group = group.reshape(-1)
    order = np.argsort(group, kind="stable")
    in_pair = size[group[order]] == 2
    pair = edges[order[in_pair]].reshape(-1, 2)
    ok = compatible(pair[:, 0], pair[:, 1])
    internal[pair[ok].reshape(-1)] = True
    joined.append(edge_patch[pair[ok]])
    # T-junctions: collinear edges whose union covers the edge. Only edges still open are tested.
    unit = direction / np.where(length > 0, length, 1.0)[:, None]
    flip = (unit[:, 0] < 0) | ((unit[:, 0] == 0) & (unit[:, 1] < 0))
    canonical = np.where(flip[:, None], -unit, unit)
    angle = np.rint(np.arctan2(canonical[:, 1], canonical[:, 0]) / 1e-3).astype(np.int64)
    offset = np.rint((canonical[:, 0] * a[:, 1] - canonical[:, 1] * a[:, 0]) / (10 * EDGE_TOLERANCE)).astype(np.int64)
    _, line, line_size = np.unique(np.stack([angle[edges], offset[edges]], axis=1), axis=0, return_inverse=True, return_counts=True)
    line = line.reshape(-1)
    by_line = np.argsort(line, kind="stable")
    starts = np.concatenate([[0], np.cumsum(line_size)])
    for position in np.flatnonzero(~internal[edges] & (line_size[line] > 2)):
        e = edges[position]
        members = edges[by_line[starts[line[position]]: starts[line[position] + 1]]]
        others = members[compatible(np.full(len(members), e), members)]
        if not len(others):
            continue
        t = np.sort(np.stack([(a[others] - a[e]) @ unit[e], (b[others] - a[e]) @ unit[e]], axis=1), axis=1)
        t = t[np.argsort(t[:, 0])]
        reach = 0.0
        for low, high in t:
            if low > reach + EDGE_TOLERANCE:
                break
            reach = max(reach, high)
        if reach >= length[e] - EDGE_TOLERANCE:
            internal[e] = True
            overlapping = others[(t[:, 1] > EDGE_TOLERANCE) & (t[:, 0] < length[e] - EDGE_TOLERANCE)]
            joined.append(np.stack([np.full(len(overlapping), edge_patch[e]), edge_patch[overlapping]], axis=1))
    # Regions: connected components of the joined patches.
    region = connected_components(count, np.concatenate(joined) if joined else np.zeros((0, 2), dtype=np.int64))
    return internal.reshape(count, 4), region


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


