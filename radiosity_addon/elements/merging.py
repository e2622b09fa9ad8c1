"""Solve elements of detailed meshes: pieces of surface about one spacing across, made of the mesh's
triangles whatever their number or size, so the solve's cost follows the surface area over the
spacing squared and not the triangle count or the lightmap's chart count.

Triangles larger than the spacing are first cut into a regular grid of sub-triangles no wider than
it; then every (sub-)triangle joins the element of its grid cell (cells one spacing wide) and of the
direction it faces (one of 54 bins of about 30 degrees), so the two sides of a thin wall, or a
curved surface's flanks, never share an element. An element stands where its triangles' area is
centred, faces along their vector area, and carries their area-weighted material. Its footprint, the
polygon the near field integrates over, is a square of its area in its plane: these elements serve
the bounce light, which the texels then interpolate; every texel's direct light is its own.
"""
from __future__ import annotations

import numpy as np

from ..geometry import tangent_frame, triangle_normals
from ..preparation.materials import element_colours
from ..scene import Surface
from .sampling import FOOTPRINT_CORNERS, ElementSet

NORMAL_BINS_PER_SIDE = 3  # bins across each face of the cube the normals are projected onto
# An element smaller than this share of a spacing squared joins the element of its cell, or failing
# that of a neighbouring cell, that faces most nearly its way (within MERGE_COS), so curved and
# finely cut surfaces do not break into many slivers.
SMALL_ELEMENT = 0.5
MERGE_COS = 0.5  # ~60 degrees
MERGE_ROUNDS = 4
CHAIN_COS = 0.2  # ~80 degrees: what a merged element may hold at most
LIFT_COS = 0.9  # pieces facing within ~25 degrees of their element's normal set its lift
MAX_LIFT = 0.1  # spacings: the most an element is lifted off its pieces' mean (a bin's ~30 degrees of curve over a spacing: ~0.07)


def triangles_per_texel(surface: Surface, spacing: float) -> float:
    """How many patches the surface has per texel of side `spacing`: above about one, its lightmap
    atlas at the spacing would hold far more texels than its area needs."""
    tris, _ = surface.triangles()
    _, area = triangle_normals(surface.positions[tris])
    return surface.patch_count / max(float(area.sum()) / spacing**2, 1e-300)


def _sub_triangles(corners: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centroids and the owning triangle of every sub-triangle when each triangle is cut into m^2
    (m = its longest edge over the spacing, rounded up) similar triangles; and each triangle's m."""
    edges = np.linalg.norm(corners - np.roll(corners, -1, axis=1), axis=2).max(axis=1)
    cuts = np.maximum(np.ceil(edges / spacing - 1e-9), 1).astype(np.int64)
    centroids, owners = [], []
    for m in np.unique(cuts):
        rows = np.flatnonzero(cuts == m)
        i, j = np.meshgrid(np.arange(m), np.arange(m), indexing="ij")
        up = (i + j <= m - 1)
        down = (i + j <= m - 2)
        u = np.concatenate([(3 * i[up] + 1), (3 * i[down] + 2)]) / (3.0 * m)
        v = np.concatenate([(3 * j[up] + 1), (3 * j[down] + 2)]) / (3.0 * m)
        a, b, c = corners[rows, 0], corners[rows, 1], corners[rows, 2]
        points = a[:, None] + u[None, :, None] * (b - a)[:, None] + v[None, :, None] * (c - a)[:, None]
        centroids.append(points.reshape(-1, 3))
        owners.append(np.repeat(rows, len(u)))
    return np.concatenate(centroids), np.concatenate(owners), cuts


def normal_bin(normal: np.ndarray) -> np.ndarray:
    """One of 6 x NORMAL_BINS_PER_SIDE^2 direction bins for each unit normal (cube-map cells)."""
    major = np.argmax(np.abs(normal), axis=1)
    rows = np.arange(len(normal))
    sign = normal[rows, major] > 0
    other = np.stack([normal[rows, (major + 1) % 3], normal[rows, (major + 2) % 3]], axis=1) / np.abs(normal[rows, major])[:, None]
    cell = np.clip(np.floor((other + 1.0) * 0.5 * NORMAL_BINS_PER_SIDE), 0, NORMAL_BINS_PER_SIDE - 1).astype(np.int64)
    face = 2 * major + sign
    return (face * NORMAL_BINS_PER_SIDE + cell[:, 0]) * NORMAL_BINS_PER_SIDE + cell[:, 1]


def merge_elements(surface: Surface, surface_index: int, spacing: float, origin: np.ndarray) -> ElementSet:
    """The surface's solve elements (see the module's docstring), as elements that own no texel.
    `origin` anchors the grid of cells (the same for every surface of a scene)."""
    tris, patch_of_tri = surface.triangles()
    corners = surface.positions[tris]
    normal, area = triangle_normals(corners)
    live = np.flatnonzero(area > 0)
    centroid, owner, cuts = _sub_triangles(corners[live], spacing)
    reach_cuts = np.ones(len(tris), dtype=np.int64)
    reach_cuts[live] = cuts
    owner = live[owner]
    pieces = np.bincount(owner, minlength=len(tris))
    piece_area = area[owner] / pieces[owner]
    cell = np.floor((centroid - origin) / spacing).astype(np.int64)
    key = np.column_stack([cell, normal_bin(normal[owner])])
    _, element = np.unique(key, axis=0, return_inverse=True)
    element = element.reshape(-1)
    piece_normal = normal[owner]
    for _ in range(MERGE_ROUNDS):
        merged = _merge_small(element, piece_area, centroid, piece_normal, cell, spacing)
        if merged is None:
            break
        element = merged
    count = int(element.max()) + 1 if len(element) else 0

    element_area = np.bincount(element, weights=piece_area, minlength=count)
    weight = piece_area / element_area[element]
    position = np.stack([np.bincount(element, weights=weight * centroid[:, k], minlength=count) for k in range(3)], axis=1)
    vector_area = np.stack([np.bincount(element, weights=piece_area * piece_normal[:, k], minlength=count) for k in range(3)], axis=1)
    length = np.linalg.norm(vector_area, axis=1, keepdims=True)
    element_normal = np.where(length > 0, vector_area / np.where(length > 0, length, 1.0), piece_normal[np.unique(element, return_index=True)[1]])
    # On a curved surface (a bevel, a subdivided or smooth mesh) the mean of the pieces lies under
    # the surface, inside the solid, where every ray from it is blocked by the element's own faces.
    # Lift it along its normal above the highest corner of its pieces: then no ray into its
    # hemisphere can meet them. A piece's corners lie (-1,-1), (2,-1), (-1,2) / 3m of its owner's
    # edges b - a, c - a from its centroid (negated for the pieces standing on their tips).
    n = element_normal[element]
    along_b = np.einsum("ij,ij->i", corners[owner, 1] - corners[owner, 0], n)
    along_c = np.einsum("ij,ij->i", corners[owner, 2] - corners[owner, 0], n)
    reach = np.max(np.abs([along_b + along_c, 2 * along_b - along_c, 2 * along_c - along_b]), axis=0) / (3 * reach_cuts[owner])
    height = np.einsum("ij,ij->i", centroid - position[element], n) + reach
    along = np.einsum("ij,ij->i", piece_normal, n) > LIFT_COS  # the curve's own pieces, not a merged neighbour's
    lift = np.zeros(count)
    np.maximum.at(lift, element[along], height[along])
    # ... but by no more than a curved piece's sagitta: a merged element of pieces facing far apart
    # (CHAIN_COS) would otherwise float up to a spacing off the surface, into light it cannot see.
    position = position + np.minimum(lift, MAX_LIFT * spacing)[:, None] * element_normal
    patch = patch_of_tri[owner]
    reflectance, emission = element_colours(surface, patch, centroid)

    def mean(values: np.ndarray) -> np.ndarray:
        return np.stack([np.bincount(element, weights=weight * values[:, k], minlength=count) for k in range(3)], axis=1)

    # The patch holding most of the element's area names it (for the report and the probes).
    by = np.lexsort((-piece_area, element))
    first = by[np.concatenate([[True], element[by][1:] != element[by][:-1]])]
    representative = np.empty(count, dtype=np.int64)
    representative[element[first]] = patch[first]

    u, v = tangent_frame(element_normal)
    half = 0.5 * np.sqrt(element_area)[:, None]
    square = np.stack([position - half * u - half * v, position + half * u - half * v,
                       position + half * u + half * v, position - half * u + half * v], axis=1)
    footprint = np.concatenate([square, np.repeat(square[:, :1], FOOTPRINT_CORNERS - 4, axis=1)], axis=1)
    return ElementSet(
        position=position,
        normal=element_normal,
        area=element_area,
        reflectance=mean(reflectance),
        emission=mean(emission),
        surface=np.full(count, surface_index, dtype=np.int64),
        patch=representative,
        texel=np.full(count, -1, dtype=np.int64),
        footprint=footprint,
        exact_footprint=np.zeros(count, dtype=bool),
    )


def _merge_small(element: np.ndarray, area: np.ndarray, centroid: np.ndarray, normal: np.ndarray, cell: np.ndarray,
                 spacing: float) -> np.ndarray | None:
    """One round of merging: every element under SMALL_ELEMENT x spacing^2 joins the element, in
    its own cell or one of the 26 around it, whose normal is closest to its own (dot above
    MERGE_COS), preferring its own cell and, among equals, the larger; elements only ever join
    larger ones (or equal ones of higher index), so no two swap; a chain of joins ends in one
    element, which every link must face within CHAIN_COS. Returns the new labels (numbered from 0),
    or None when nothing merged."""
    count = int(element.max()) + 1
    total = np.bincount(element, weights=area, minlength=count)
    vector = np.stack([np.bincount(element, weights=area * normal[:, k], minlength=count) for k in range(3)], axis=1)
    length = np.linalg.norm(vector, axis=1)
    unit = vector / np.where(length > 0, length, 1.0)[:, None]
    centre = np.stack([np.bincount(element, weights=area * centroid[:, k], minlength=count) for k in range(3)], axis=1) / total[:, None]
    first = np.unique(element, return_index=True)[1]
    home = cell[first]  # the cell of each element (all its pieces share it until merged; the first's otherwise)
    small = np.flatnonzero(total < SMALL_ELEMENT * spacing * spacing)
    if not len(small):
        return None
    keys = (home[:, 0] * 2097152 + home[:, 1]) * 2097152 + home[:, 2]
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    rows, cols, near = [], [], []
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dz in (-1, 0, 1):
                wanted = ((home[small, 0] + dx) * 2097152 + home[small, 1] + dy) * 2097152 + home[small, 2] + dz
                start = np.searchsorted(sorted_keys, wanted, side="left")
                stop = np.searchsorted(sorted_keys, wanted, side="right")
                size = stop - start
                owner = np.repeat(np.arange(len(small)), size)
                offset = np.repeat(start - np.concatenate([[0], np.cumsum(size)[:-1]]), size)
                rows.append(owner)
                cols.append(order[offset + np.arange(int(size.sum()))])
                near.append(np.full(int(size.sum()), dx == 0 and dy == 0 and dz == 0))
    rows, cols, near = np.concatenate(rows), np.concatenate(cols), np.concatenate(near)
    me = small[rows]
    facing = np.einsum("kd,kd->k", unit[me], unit[cols])
    bigger = (total[cols] > total[me]) | ((total[cols] == total[me]) & (cols > me))
    ok = (cols != me) & bigger & (facing > MERGE_COS)
    if not ok.any():
        return None
    rows, cols, near, facing = rows[ok], cols[ok], near[ok], facing[ok]
    distance = np.linalg.norm(centre[cols] - centre[small[rows]], axis=1)
    # Own cell first, then the best facing, then the nearest.
    by = np.lexsort((distance, -facing, ~near, rows))
    rows, cols = rows[by], cols[by]
    pick = np.concatenate([[True], rows[1:] != rows[:-1]])
    target = np.arange(count)
    target[small[rows[pick]]] = cols[pick]
    for _ in range(64):  # chains (a into b into c) resolve to their end ...
        following = target[target]
        if np.array_equal(following, target):
            break
        target = following
    # ... but an element never joins one facing more than CHAIN_COS away from it.
    astray = np.einsum("kd,kd->k", unit, unit[target]) < CHAIN_COS
    target[astray] = np.flatnonzero(astray)
    if np.array_equal(target, np.arange(count)):
        return None
    _, relabel = np.unique(target[element], return_inverse=True)
    return relabel.reshape(-1)
