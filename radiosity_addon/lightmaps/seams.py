"""Seams: where a mesh edge splits two lightmap charts, the lightmap is stitched so the light runs on
across it, as production lightmappers do (Bakery's and The Lightmapper's seam fixing).

A split edge is an edge of two faces (vertices welded by position) whose corners have different
lightmap UVs on the two sides. Bilinear filtering reads each side's own texels there, so two
independently baked charts show a step along the edge. Where the faces meet flat or nearly (within
SMOOTH_DEGREES), the light is continuous across the edge, and the
texels the filter reads on both sides are moved, as little as possible, until the two sides agree:
least squares over sample points along every such edge,

    minimise  sum_texels (x - x0)^2  +  STITCH_WEIGHT * sum_samples (bilinear_a(x) - bilinear_b(x))^2,

solved per channel by conjugate gradients (a texel the bake did not cover is free: it has no pull
towards its old value). At a crease each side keeps its own face's light: it is not stitched.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import triangle_normals
from ..scene import Surface

SMOOTH_DEGREES = 5.0  # faces meeting within this angle are stitched
SAMPLES_PER_TEXEL = 2.0  # sample points per texel of a split edge's length (at least 2 per edge)
STITCH_WEIGHT = 100.0
FREE_WEIGHT = 0.1  # the pull of an uncovered (dilated) texel towards its value, against a covered one's 1
CG_ITERATIONS = 200
CG_TOLERANCE = 1e-10


@dataclass
class Seams:
    """Sample points along the smooth split edges of one surface's lightmap: for each, the texel
    coordinates (x, y, in texels) of the same surface point on side a and on side b."""

    side_a: np.ndarray  # (S, 2)
    side_b: np.ndarray  # (S, 2)
    edges: int  # smooth split edges
    crease_edges: int  # split edges left alone
    chart: np.ndarray | None = None  # (P,) the chart of each patch (patches joined by unsplit edges)
    chart_a: np.ndarray | None = None  # (S,) the chart of side a's face at each sample, and of side b's
    chart_b: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.side_a)


def _welded(positions: np.ndarray) -> np.ndarray:
    """(V,) an id per vertex shared by every vertex at the same position (within 1e-9 of the size)."""
    size = float(np.ptp(positions, axis=0).max()) if len(positions) else 1.0
    key = np.rint((positions - positions.min(axis=0)) / max(size * 1e-9, 1e-300)).astype(np.int64)
    return np.unique(key, axis=0, return_inverse=True)[1].reshape(-1)


def find_seams(surface: Surface, uv: np.ndarray, size: tuple[int, int]) -> Seams:
    """The split edges of `surface` under its lightmap UVs `uv` (P, 4, 2) of an atlas `size`, and the
    sample points of those where the faces meet smoothly."""
    width, height = size
    corners = surface.patch_corners
    sides = np.where(corners[:, 3] >= 0, 4, 3)
    vertex = _welded(surface.positions)
    rows, slots = [], []
    for k in range(4):
        has = k < sides
        rows.append(np.flatnonzero(has))
        slots.append(np.full(int(has.sum()), k))
    patch = np.concatenate(rows)
    start = np.concatenate(slots)
    end = (start + 1) % sides[patch]
    a, b = vertex[corners[patch, start]], vertex[corners[patch, end]]
    forward = a < b
    key = np.where(forward, a, b) * (int(vertex.max()) + 1 if len(vertex) else 1) + np.where(forward, b, a)
    order = np.argsort(key, kind="stable")
    _, begin, uses = np.unique(key[order], return_index=True, return_counts=True)
    pair = begin[uses == 2]
    first, second = order[pair], order[pair + 1]  # edges of exactly two faces
    # Both sides' UVs at the edge's two ends, in the same vertex order.
    def ends(e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        uv0, uv1 = uv[patch[e], start[e]], uv[patch[e], end[e]]
        swap = ~forward[e]
        return np.where(swap[:, None], uv1, uv0), np.where(swap[:, None], uv0, uv1)

    a0, a1 = ends(first)
    b0, b1 = ends(second)
    scale = np.array([width, height], dtype=np.float64)
    split = (np.abs(a0 - b0) * scale > 1e-3).any(axis=1) | (np.abs(a1 - b1) * scale > 1e-3).any(axis=1)
    tris, _ = surface.triangles()
    normal, _ = triangle_normals(surface.positions[tris])
    face_normal = normal[: surface.patch_count]  # the first triangle of patch p is triangle p
    cos = np.einsum("ij,ij->i", face_normal[patch[first]], face_normal[patch[second]])
    smooth = cos >= np.cos(np.radians(SMOOTH_DEGREES))
    chart = _charts(surface.patch_count, patch[first][~split], patch[second][~split])
    stitched = split & smooth
    a0, a1, b0, b1 = (v[stitched] * scale for v in (a0, a1, b0, b1))
    length = np.maximum(np.linalg.norm(a1 - a0, axis=1), np.linalg.norm(b1 - b0, axis=1))
    count = np.maximum(np.ceil(length * SAMPLES_PER_TEXEL).astype(np.int64), 2)
    edge = np.repeat(np.arange(len(count)), count)
    within = np.arange(len(edge)) - np.repeat(np.cumsum(count) - count, count)
    t = ((within + 0.5) / np.repeat(count, count))[:, None]
    side_a = a0[edge] + t * (a1 - a0)[edge]
    side_b = b0[edge] + t * (b1 - b0)[edge]
    return Seams(side_a, side_b, int(stitched.sum()), int((split & ~smooth).sum()), chart,
                 chart[patch[first][stitched]][edge], chart[patch[second][stitched]][edge])


def _charts(count: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(count,) a label per patch, equal for patches joined through the edges (a[k], b[k])."""
    label = np.arange(count)
    while True:
        low = np.minimum(label[a], label[b])
        new = label.copy()
        np.minimum.at(new, a, low)
        np.minimum.at(new, b, low)
        new = new[new]  # jump along the chains found so far
        if np.array_equal(new, label):
            return label
        label = new


def _bilinear(points: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """(S, 4) texel indices and weights the bilinear filter reads at texel coordinates `points`
    (texel centres at half-integers; clamped at the image's edges, as Blender's Extend does)."""
    x = points[:, 0] - 0.5
    y = points[:, 1] - 0.5
    x0, y0 = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
    fx, fy = x - x0, y - y0
    xs = np.clip(np.stack([x0, x0 + 1, x0, x0 + 1], axis=1), 0, width - 1)
    ys = np.clip(np.stack([y0, y0, y0 + 1, y0 + 1], axis=1), 0, height - 1)
    weights = np.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy], axis=1)
    return ys * width + xs, weights


def seam_texels(seams: Seams, width: int, height: int) -> np.ndarray:
    """Flat indices (y * width + x) of every texel the seams' bilinear reads touch: those `stitch` may move."""
    if not len(seams):
        return np.zeros(0, dtype=np.int64)
    return np.unique(np.concatenate([_bilinear(points, width, height)[0].ravel() for points in (seams.side_a, seams.side_b)]))


def seam_mismatch(image: np.ndarray, seams: Seams) -> tuple[np.ndarray, np.ndarray]:
    """(S, C) the bilinear reads of `image` (h, w, C) on side a and on side b of every sample."""
    height, width = image.shape[:2]
    flat = image.reshape(height * width, -1).astype(np.float64)
    ia, wa = _bilinear(seams.side_a, width, height)
    ib, wb = _bilinear(seams.side_b, width, height)
    return np.einsum("sk,skc->sc", wa, flat[ia]), np.einsum("sk,skc->sc", wb, flat[ib])


def stitch(image: np.ndarray, covered: np.ndarray, seams: Seams, texel_patch: np.ndarray | None = None) -> np.ndarray:
    """`image` (h, w, C) with the texels read along the seams moved so both sides agree (the
    module's least squares); covered (h, w) texels are pulled towards their value, others are free.
    texel_patch (h * w,): the patch whose light each texel holds (-1: none, a dilated texel). A
    sample whose filter reads a texel of another chart on either side (charts a texel or two
    across, packed close) is left out: stitching it would pull that chart's light into this seam."""
    height, width = image.shape[:2]
    ia, wa = _bilinear(seams.side_a, width, height)
    ib, wb = _bilinear(seams.side_b, width, height)
    if texel_patch is not None and len(seams):
        def own(taps: np.ndarray, chart: np.ndarray) -> np.ndarray:
            owner = texel_patch[taps]
            return ((owner < 0) | (seams.chart[np.maximum(owner, 0)] == chart[:, None])).all(axis=1)

        keep = own(ia, seams.chart_a) & own(ib, seams.chart_b)
        ia, wa, ib, wb = ia[keep], wa[keep], ib[keep], wb[keep]
    if not len(ia):
        return image
    index = np.concatenate([ia, ib], axis=1)  # (S, 8)
    weight = np.concatenate([wa, -wb], axis=1)
    touched, local = np.unique(index, return_inverse=True)
    local = local.reshape(index.shape)
    pull = np.where(covered.reshape(-1)[touched], 1.0, FREE_WEIGHT)
    flat = image.reshape(height * width, -1).astype(np.float64)
    x0 = flat[touched]

    def normal_matrix(x: np.ndarray) -> np.ndarray:
        residual = np.einsum("sk,skc->sc", weight, x[local])  # (S, C)
        back = np.zeros_like(x)
        np.add.at(back, local.reshape(-1), (weight[..., None] * residual[:, None, :]).reshape(-1, x.shape[1]))
        return pull[:, None] * x + STITCH_WEIGHT * back

    rhs = pull[:, None] * x0
    x = x0.copy()
    r = rhs - normal_matrix(x)
    p = r.copy()
    rr = np.einsum("ic,ic->c", r, r)
    stop = CG_TOLERANCE * np.maximum(np.einsum("ic,ic->c", rhs, rhs), 1e-300)
    for _ in range(CG_ITERATIONS):
        if (rr <= stop).all():
            break
        q = normal_matrix(p)
        alpha = rr / np.maximum(np.einsum("ic,ic->c", p, q), 1e-300)
        x += alpha * p
        r -= alpha * q
        new = np.einsum("ic,ic->c", r, r)
        p = r + (new / np.maximum(rr, 1e-300)) * p
        rr = new
    # Each texel stays within the values its samples' eight taps held before: where the seams ask
    # for more than the texels can give (several seams on one texel of a tiny chart, free texels
    # barely held), the least squares would otherwise overshoot.
    taps = x0[local]  # (S, 8, C)
    low, high = np.full_like(x0, np.inf), np.full_like(x0, -np.inf)
    np.minimum.at(low, local.reshape(-1), np.repeat(taps.min(axis=1), local.shape[1], axis=0))
    np.maximum.at(high, local.reshape(-1), np.repeat(taps.max(axis=1), local.shape[1], axis=0))
    flat = flat.copy()
    flat[touched] = np.clip(np.nan_to_num(x, nan=0.0, posinf=0.0, neginf=0.0), low, high)
    return flat.reshape(image.shape).astype(image.dtype)
