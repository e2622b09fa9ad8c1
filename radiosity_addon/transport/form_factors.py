"""Form factors between elements: the kernels and quadratures (ShotKernel.pair_factors chooses).

Far pairs use the point-disc kernel of Wallace, Elmquist & Haines (1989),
    F(j <- i) = A_i cos_i cos_j / (pi d^2 + A_i),
which is exact on the axis of a disc of area A_i. Near pairs, where one disc per texel is a poor
stand-in for the texel (the kernel undercounts at contact and in corners), use Lambert's exact
point-to-polygon factor over the larger footprint polygon, clipped to each quadrature point's
tangent plane. Mid-field pairs use the point-to-point kernel cos cos / (pi d^2) integrated by Gauss
points over both footprints: beyond 8 radii it is as accurate as the exact polygon and about 5x cheaper.
"""
from __future__ import annotations

import numpy as np

from ..geometry import clip_polygons

# A receiver closer than this many footprint radii to the shooter gets the exact polygon factor.
# Measured on the closed unit cube at 8 texels a side: form-factor row sums are >= 0.991 with 4
# radii and >= 0.997 with 8 (1 is exact); beyond 8 the gain is under 0.1% for twice the cost.
NEAR_FIELD_RADII = 8.0
# Pairs closer than this many radii (of the larger footprint) get the point-to-point kernel
# integrated over both footprints by MID_ORDER^2 Gauss points each, the rest the point-disc kernel.
# The product rule's error at R radii is about 0.006 (1.77 / R)^4 of a factor (the fourth derivative
# of 1 / d^2 over a footprint 1.77 radii wide): 1e-5 at 8 radii, below the exact polygon's own
# receiver quadrature. Measured on the Cornell box at spacing 0.1 against the exact polygon at 2x2
# receiver points: radiosity within 3e-5 of the peak, mean +2.5e-5, assembly 1.9x faster.
MID_FIELD_RADII = 16.0
# Gauss points per side over the smaller footprint of a near pair. Even, so no point lies on the
# footprint's centre lines: texel grids aligned with an object's base put its contact line there,
# where a point's inside/outside test (ShotKernel, Visibility.enclosed) would be a coin flip.
NEAR_ORDER = 4
MID_ORDER = 2  # Gauss points per side over each footprint of a mid-field pair
# A polygon whose vertices all lie this close to a point's tangent plane, relative to their distance
# from it, lies in that plane. Positions carry float64 rounding of about 1e-16 of the scene's size,
# which is below 1e-11 of a footprint's size for any spacing down to 1e-5 of the scene's size; a
# point at 0.1 texel from a polygon lying across its plane loses at most ~1e-7 of that factor.
COPLANAR_TOLERANCE = 1e-8


def point_disc(area: float | np.ndarray, cos_shooter: np.ndarray, cos_receiver: np.ndarray, distance2: np.ndarray) -> np.ndarray:
    """The point-disc kernel F(j <- i); zero where either cosine is negative."""
    cos_product = np.clip(cos_shooter, 0.0, None) * np.clip(cos_receiver, 0.0, None)
    return area * cos_product / (np.pi * distance2 + area)


def point_polygon(points: np.ndarray, normals: np.ndarray, polygons: np.ndarray, counts: np.ndarray | None = None) -> np.ndarray:
    """Lambert's exact form factor from differential areas (points, unit normals) to polygons.

    points, normals: (M, 3); polygons: (M, K, 3) (or (K, 3) shared by all points), first counts[m]
    vertices in order, unused ones repeating vertex 0. The part of each polygon behind the point's
    tangent plane is clipped away first. Unoccluded; one-sided only through the clipping.
    """
    points = np.asarray(points, dtype=np.float64)
    polygons = np.asarray(polygons, dtype=np.float64)
    if polygons.ndim == 2:
        polygons = polygons[None]
    return point_polygon_relative(polygons - points[:, None, :], np.asarray(normals, dtype=np.float64), counts)


def point_polygon_relative(rel: np.ndarray, normals: np.ndarray, counts: np.ndarray | None = None) -> np.ndarray:
    """`point_polygon` given the polygons' vertices relative to their points, rel: (M, K, 3)."""
    m, k = rel.shape[:2]
    counts = np.full(m, k) if counts is None else np.asarray(counts)
    nx, ny, nz = normals[:, 0:1], normals[:, 1:2], normals[:, 2:3]
    distance = rel[..., 0] * nx + rel[..., 1] * ny + rel[..., 2] * nz
    # A polygon lying in the point's tangent plane is seen edge-on: it subtends nothing. Lambert's sum
    # would give 1 when it surrounds the point (its limit from in front), so the two layers of a
    # back-to-back wall, or a face and its duplicate, would exchange everything on a rounding error.
    flat = (np.abs(distance) <= COPLANAR_TOLERANCE * np.abs(rel).max(axis=(1, 2))[:, None]).all(axis=1)
    # Only polygons reaching behind the tangent plane need clipping (most far ones do not).
    # (a vertex a rounding error behind the plane, as on a shared edge, changes nothing measurable)
    behind = (distance < -1e-9 * np.abs(rel).max(axis=2)).any(axis=1)
    a = np.empty((m, k + 1, 3))  # closed: width k + 1, like the clipper's output
    a[:, :k] = rel
    a[:, k] = rel[:, 0]
    new_count = counts.copy()
    if behind.any():
        clipped, clipped_count = clip_polygons(rel[behind], counts[behind], distance[behind])
        a[behind] = clipped
        new_count[behind] = clipped_count
    # Edges a -> b, b the next vertex. The closing edge of a polygon with padding runs from its last
    # live vertex to vertex 0 through the padding copies of vertex 0, so a plain roll is correct.
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = np.roll(ax, -1, axis=1), np.roll(ay, -1, axis=1), np.roll(az, -1, axis=1)
    cx = ay * bz - az * by
    cy = az * bx - ax * bz
    cz = ax * by - ay * bx
    cross_len = np.sqrt(cx * cx + cy * cy + cz * cz)
    theta = np.arctan2(cross_len, ax * bx + ay * by + az * bz)
    n_dot_gamma = (cx * nx + cy * ny + cz * nz) / np.where(cross_len > 0, cross_len, 1.0)
    result = np.abs(np.einsum("mk,mk->m", theta, n_dot_gamma)) / (2.0 * np.pi)
    result[(new_count < 3) | flat] = 0.0
    return result


def footprint_quadrature(footprint: np.ndarray, order: int) -> tuple[np.ndarray, np.ndarray]:
    """Points and weights (summing to 1) that average a function over each footprint polygon.

    footprint: (N, K, 3), unused corners repeating corner 0. Quadrilaterals (corners 4.. unused) get
    order x order Gauss-Legendre points of their bilinear map, exact for polynomials of degree
    2 order - 1 on a parallelogram; other polygons (texels clipped by a patch edge) get the centroid
    of each fan triangle weighted by its area, padded with zero weights to the same count.
    Returns (N, P, 3) points and (N, P) weights, P = order^2 if all are quadrilaterals, else max(order^2, K - 2).
    """
    footprint = np.asarray(footprint, dtype=np.float64)
    n, k, _ = footprint.shape
    x, w = np.polynomial.legendre.leggauss(order)
    x, w = 0.5 * (x + 1.0), 0.5 * w
    u, v = (g.ravel() for g in np.meshgrid(x, x))
    weight = np.outer(w, w).ravel()
    quad = np.all(footprint[:, 4:] == footprint[:, :1], axis=(1, 2)) if k > 4 else np.ones(n, dtype=bool)
    slots = order * order if quad.all() else max(order * order, k - 2)
    points = np.zeros((n, slots, 3))
    weights = np.zeros((n, slots))
    c = footprint[quad, :4]
    points[quad, : order * order] = (
        ((1 - u) * (1 - v))[None, :, None] * c[:, None, 0]
        + (u * (1 - v))[None, :, None] * c[:, None, 1]
        + (u * v)[None, :, None] * c[:, None, 2]
        + ((1 - u) * v)[None, :, None] * c[:, None, 3]
    )
    # Bilinear Jacobian: for a non-parallelogram the Gauss weights are scaled by it.
    du = (1 - v)[None, :, None] * (c[:, None, 1] - c[:, None, 0]) + v[None, :, None] * (c[:, None, 2] - c[:, None, 3])
    dv = (1 - u)[None, :, None] * (c[:, None, 3] - c[:, None, 0]) + u[None, :, None] * (c[:, None, 2] - c[:, None, 1])
    jac = np.linalg.norm(np.cross(du, dv), axis=2) * weight[None, :]
    weights[quad, : order * order] = jac
    other = ~quad
    if other.any():
        poly = footprint[other]
        a, b, cc = poly[:, :1], poly[:, 1:-1], poly[:, 2:]
        area = 0.5 * np.linalg.norm(np.cross(b - a, cc - a), axis=2)
        points[other, : k - 2] = (a + b + cc) / 3.0
        weights[other, : k - 2] = area
    total = weights.sum(axis=1, keepdims=True)
    degenerate = total[:, 0] <= 0
    weights = np.where(total > 0, weights / np.where(total > 0, total, 1.0), 0.0)
    if degenerate.any():  # no area: one point at the corner mean
        points[degenerate, 0] = footprint[degenerate].mean(axis=1)
        weights[degenerate, 0] = 1.0
    # Unused slots sit on the first point (zero weight), not at the origin, so they cost no clipping.
    points = np.where((weights == 0)[..., None], points[:, :1], points)
    return points, weights
