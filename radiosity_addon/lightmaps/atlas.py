"""Lightmap UV parametrisation with xatlas, and its mapping back to a mesh's face corners."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import connected_components, polygon_area_2d, triangle_normals
from ..preparation.winding import wound_parts
from ..scene import Surface
from ..settings import BakeInputError
from .atlas_worker import AtlasMesh, AtlasRequest, AtlasWorker

INSIDE_TOLERANCE = 1e-4  # texels; a centre on an edge counts as inside (xatlas puts chart borders on
# texel centres, and its float32 UVs land within ~1e-6 texel of them)


# Texels per scene unit given to xatlas, as a share of 1 / spacing. xatlas stretches every chart to a
# whole number of texels between its border texel centres, rounding its extent up; a face whose side
# is an exact multiple of the spacing (as modelled scenes often are) sits on the edge of that rounding,
# where a rounding error of 1e-7 adds a row of texels (10% more on a 10-texel wall). 0.1% less keeps
# such charts at their exact count for position errors up to 1e-3 texel on a chart of a few texels.
TEXEL_DENSITY = 0.999
# Triangles smaller than this many texels of area (after float32 rounding) are left out of the atlas:
# xatlas drops faces below float32's epsilon itself and returns NaN UVs for exactly flat ones, and
# such a triangle carries a millionth of a texel's light.
SMALLEST_TRIANGLE = 1e-6


def parametrize(surface: Surface, spacing: float, padding: int,
                worker: AtlasWorker | None = None) -> tuple[np.ndarray, tuple[int, int]]:
    """Make lightmap UVs for one surface with xatlas at 1/spacing texels per scene unit, in `worker`'s
    child process (atlas_worker.py; a worker of its own for this call if None).

    Returns (P, 4, 2) UVs per patch corner and the atlas (width, height). Degenerate triangles (under
    SMALLEST_TRIANGLE texels of area) are left out of the atlas and get UV (0, 0); they carry no elements.

    A quad holds one UV per corner, so its two triangles must lie in one chart. xatlas may cut a
    non-planar quad's two triangles apart (a twisted strip folds 30 degrees or more across each
    quad); such quads are then laid flat (each triangle unfolded about their shared diagonal, so
    texels keep their size on both) and charted apart from the rest, in the same atlas.
    """
    if worker is None:
        with AtlasWorker() as own:
            return parametrize(surface, spacing, padding, own)
    tris, patch_of_tri = surface.triangles()
    # xatlas sees the surface recentred (float32 keeps the precision a far-from-origin object would
    # lose) and measured in texels: its absolute epsilons (degenerate-face area, vertex welding) are
    # then fractions of a texel at every scene size, and the atlas is the same at every scale.
    positions = ((surface.positions - surface.positions.mean(axis=0)) * (TEXEL_DENSITY / spacing)).astype(np.float32)
    _, area = triangle_normals(positions.astype(np.float64)[tris])
    keep = area > SMALLEST_TRIANGLE
    if not keep.any():
        raise BakeInputError(f"object '{surface.name}' is too small for a lightmap at {spacing:g} per texel: its largest "
                             f"face covers {float(area.max(initial=0.0)):.1e} of a texel")
    apart = np.zeros(surface.patch_count, dtype=bool)
    while True:
        patch_uv, size, split = _atlas(surface, positions, tris, patch_of_tri, keep, apart, spacing, padding, worker)
        if not split.any():
            return patch_uv, size
        if apart[split].all():  # a flat quad split: cannot happen, both triangles share its plane
            face = int(surface.patch_source[np.flatnonzero(split)[0]])
            raise BakeInputError(f"object '{surface.name}': the lightmap atlas split face {face} across two charts; "
                                 "triangulate that face")
        apart |= split


def _atlas(surface: Surface, positions: np.ndarray, tris: np.ndarray, patch_of_tri: np.ndarray, keep: np.ndarray,
           apart: np.ndarray, spacing: float, padding: int,
           worker: AtlasWorker) -> tuple[np.ndarray, tuple[int, int], np.ndarray]:
    """One xatlas run over the surface's triangles of `keep` at `positions` (float32, in texels),
    except the quads marked `apart`, which go in laid flat (`_flat_quads`). Returns the patch UVs,
    the atlas size and (P,) the quads whose two triangles landed in different charts."""
    together = keep & ~apart[patch_of_tri]
    meshes, rows_of = [], []
    if together.any():
        pieces = wound_parts(surface).pieces
        if pieces is None:
            meshes.append(AtlasMesh(positions, tris[together].astype(np.uint32)))
            rows_of.append(np.flatnonzero(together))
        else:  # a mesh of its own for each piece: xatlas welds by position, and would chart across the cut
            for rows, mesh in _piece_meshes(positions, tris, np.flatnonzero(together), pieces[patch_of_tri]):
                meshes.append(mesh)
                rows_of.append(rows)
    flat = np.flatnonzero(apart)
    if len(flat):
        flat_positions, faces, rows = _flat_quads(surface, flat, keep, TEXEL_DENSITY / spacing)
        meshes.append(AtlasMesh(flat_positions.astype(np.float32), faces.astype(np.uint32)))
        rows_of.append(rows)
    atlas = worker.make(AtlasRequest(meshes, int(padding)), surface.name)
    size = np.array([atlas.width, atlas.height], dtype=np.float64)
    tri_uv = np.zeros((len(tris), 3, 2))
    for mesh, rows, corner_uv, chart in zip(meshes, rows_of, atlas.corner_uv, atlas.chart):
        corner_uv[~np.isfinite(corner_uv).all(axis=(1, 2))] = 0.0  # a triangle xatlas found degenerate after all
        xyz = mesh.positions.astype(np.float64)[mesh.faces.astype(np.int64)]
        tri_uv[rows] = unstretch(corner_uv * size, xyz, chart) / size
    patch_uv = np.zeros((surface.patch_count, 4, 2))
    patch_uv[patch_of_tri[:, None], surface.triangle_corner_slots()] = tri_uv
    # A quad's two triangles must agree on the corners they share, or one UV per corner cannot hold them.
    split = np.zeros(surface.patch_count, dtype=bool)
    quad_tri = np.flatnonzero(keep & (np.arange(len(tris)) >= surface.patch_count))
    if len(quad_tri):
        first = patch_of_tri[quad_tri]  # the first triangle of patch p is triangle p
        gap = np.abs(tri_uv[first][:, [0, 2]] - tri_uv[quad_tri][:, [0, 1]]).max(axis=(1, 2)) * max(atlas.width, atlas.height)
        split[first[keep[first] & (gap > 1e-3)]] = True
    return patch_uv, (int(atlas.width), int(atlas.height)), split


# xatlas stretches each chart along its two axes to whole numbers of texels (so that its corners lie
# on texel centres): a chart a tenth of a texel wide becomes one texel wide, ten times its area. A
# chart stretched by more than this along an axis is shrunk back along it (`unstretch`).
STRETCH_KEPT = 1.1


def unstretch(st: np.ndarray, xyz: np.ndarray, chart: np.ndarray) -> np.ndarray:
    """(F, 3, 2) corner texel coordinates with each chart that xatlas stretched by over STRETCH_KEPT
    along an atlas axis scaled back along it, about its lowest corner (which stays on its texel
    centre), to one texel per unit of `xyz` (F, 3, 3), the corners' positions in texels.

    The stretch along an axis is measured by the length in space of one texel step along it (the
    columns of each triangle's Jacobian), the largest over the chart's triangles (but slivers under
    a thousandth of its largest one), so that no triangle ends up coarser than asked. A chart of many small
    pieces (a decimated scan cut into 26,000 charts) would otherwise hold 1.5 times the texels its
    area needs; shrunk, it holds about as many (a chart smaller than a texel still gets one: the
    receivers give a triangle that holds no texel centre the texel nearest its middle)."""
    edges_uv = np.stack([st[:, 1] - st[:, 0], st[:, 2] - st[:, 0]], axis=2)  # (F, 2, 2)
    edges_xyz = np.stack([xyz[:, 1] - xyz[:, 0], xyz[:, 2] - xyz[:, 0]], axis=2)  # (F, 3, 2)
    det = edges_uv[:, 0, 0] * edges_uv[:, 1, 1] - edges_uv[:, 0, 1] * edges_uv[:, 1, 0]
    ok = np.abs(det) > 1e-12
    inverse = np.zeros_like(edges_uv)
    inverse[ok] = np.linalg.inv(edges_uv[ok])
    jacobian = edges_xyz @ inverse  # (F, 3, 2): space per texel step along u and v
    step2 = (jacobian**2).sum(axis=1)  # (F, 2)
    _, chart = np.unique(chart, return_inverse=True)
    chart = chart.reshape(-1)
    charts = int(chart.max()) + 1 if len(chart) else 0
    area = np.where(ok, 0.5 * np.linalg.norm(np.cross(edges_xyz[:, :, 0], edges_xyz[:, :, 1]), axis=1), 0.0)
    largest = np.zeros(charts)
    np.maximum.at(largest, chart, area)
    counted = ok & (area > 0) & (area >= 1e-3 * largest[chart])
    step = np.zeros((charts, 2))
    np.maximum.at(step, chart[counted], np.sqrt(step2[counted]))
    factor = np.where((step > 0) & (step < 1.0 / STRETCH_KEPT), step, 1.0)
    if (factor == 1.0).all():
        return st
    low = np.full((charts, 2), np.inf)
    np.minimum.at(low, chart, st.min(axis=1))
    return low[chart][:, None] + (st - low[chart][:, None]) * factor[chart][:, None]


def _piece_meshes(positions: np.ndarray, tris: np.ndarray, rows: np.ndarray, piece: np.ndarray) -> list[tuple[np.ndarray, AtlasMesh]]:
    """The triangles `rows` of (T, 3) `tris` as one mesh per piece (`piece` (T,)), each with only its
    own vertices: the rows of each, and its mesh."""
    rows = rows[np.argsort(piece[rows], kind="stable")]
    count = len(positions)
    key = piece[rows][:, None] * count + tris[rows]  # a vertex of a piece, numbered across pieces
    used, local = np.unique(key, return_inverse=True)
    local = local.reshape(-1, 3)
    bounds = np.flatnonzero(np.diff(piece[rows])) + 1
    first_vertex = np.searchsorted(used, piece[rows][np.concatenate([[0], bounds])] * count)
    out = []
    for index, (block, start) in enumerate(zip(np.split(np.arange(len(rows)), bounds), first_vertex)):
        stop = first_vertex[index + 1] if index + 1 < len(first_vertex) else len(used)
        faces = (local[block] - start).astype(np.uint32)
        out.append((rows[block], AtlasMesh(positions[used[start:stop] % count], faces)))
    return out


def _flat_quads(surface: Surface, quads: np.ndarray, keep: np.ndarray, unit: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The quads laid flat in the plane z = 0, each apart from the others on a grid (xatlas charts
    only connected faces together): corners 0 and 2 on the x axis, corner 1 below it and corner 3
    above it, at their true distances from both, so each triangle keeps its shape and the quad its
    winding. Returns (4n, 3) positions in texels, their triangles (0, 1, 2), (0, 2, 3) where kept,
    and those triangles' rows in `Surface.triangles` order."""
    xyz = surface.positions[surface.patch_corners[quads]]  # (n, 4, 3)
    diagonal = xyz[:, 2] - xyz[:, 0]
    length = np.linalg.norm(diagonal, axis=1)
    axis = diagonal / np.where(length > 0, length, 1.0)[:, None]
    flat = np.zeros((len(quads), 4, 2))
    flat[:, 2, 0] = length
    for corner, side in ((1, -1.0), (3, 1.0)):
        offset = xyz[:, corner] - xyz[:, 0]
        along = np.einsum("nd,nd->n", offset, axis)
        across = np.linalg.norm(offset - along[:, None] * axis, axis=1)
        flat[:, corner] = np.stack([along, side * across], axis=1)
    flat *= unit
    flat -= flat.min(axis=1, keepdims=True)
    cell = float(flat.max()) + 4.0  # texels; the quads never touch
    side = int(np.ceil(np.sqrt(len(quads))))
    slot = np.arange(len(quads))
    flat += cell * np.stack([slot % side, slot // side], axis=1)[:, None, :]
    positions = np.concatenate([flat.reshape(-1, 2), np.zeros((4 * len(quads), 1))], axis=1)
    base = 4 * slot
    # Triangle rows: the first triangle of patch p is row p; its second follows the patches, in order.
    second_row = np.full(surface.patch_count, -1)
    second_row[np.flatnonzero(surface.is_quad)] = surface.patch_count + np.arange(int(surface.is_quad.sum()))
    rows = np.concatenate([quads, second_row[quads]])
    faces = np.concatenate([np.stack([base, base + 1, base + 2], axis=1), np.stack([base, base + 2, base + 3], axis=1)])
    kept = keep[rows]
    return positions, faces[kept], rows[kept]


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


def uv_charts(cover: TexelCover) -> np.ndarray:
    """(T,) a chart label per triangle of `cover`: triangles that share a corner in the atlas (to
    1e-3 texel; xatlas gives a chart's triangles one UV per shared vertex) are in one chart."""
    key = np.rint(cover.corner_st * 1e3).astype(np.int64).reshape(-1, 2)
    _, vertex = np.unique(key, axis=0, return_inverse=True)
    vertex = vertex.reshape(-1)
    triangle = np.repeat(np.arange(len(cover.corner_st)), 3)
    order = np.argsort(vertex, kind="stable")
    same = vertex[order][1:] == vertex[order][:-1]
    links = np.stack([triangle[order][1:][same], triangle[order][:-1][same]], axis=1)
    return connected_components(len(cover.corner_st), links)
