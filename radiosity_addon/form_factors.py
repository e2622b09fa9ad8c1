"""Form factors from a shooting VPL to receiving points.

Far pairs use the point-disc kernel of Wallace, Elmquist & Haines (1989),
    F(j <- i) = A_i cos_i cos_j / (pi d^2 + A_i),
which is exact on the axis of a disc of area A_i. Near pairs, where one disc per texel is a poor
stand-in for the texel (the kernel undercounts at contact and in corners), use Lambert's exact
point-to-polygon factor over the shooter's footprint polygon, clipped to the receiver's tangent plane.
"""
from __future__ import annotations

import numpy as np

from .geometry import clip_polygons

# A receiver closer than this many footprint radii to the shooter gets the exact polygon factor.
# Measured on the closed unit cube at 8 texels a side: form-factor row sums are >= 0.991 with 4
# radii and >= 0.997 with 8 (1 is exact); beyond 8 the gain is under 0.1% for twice the cost.
NEAR_FIELD_RADII = 8.0
# Pairs closer than this many radii (of the larger footprint) get the exact polygon factor of the
# shooter's footprint at MID_ORDER^2 points of the receiver's, the rest the point-disc kernel.
MID_FIELD_RADII = 16.0
NEAR_ORDER = 3  # Gauss points per side over the smaller footprint of a near pair
MID_ORDER = 2  # Gauss points per side over the receiver's footprint of a mid-field pair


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
    m = len(points)
    polygons = np.asarray(polygons, dtype=np.float64)
    if polygons.ndim == 2:
        polygons = np.broadcast_to(polygons, (m,) + polygons.shape)
    k = polygons.shape[1]
    if counts is None:
        counts = np.full(m, k)
    rel = polygons - points[:, None, :]
    distance = np.einsum("mkd,md->mk", rel, normals)
    counts = np.asarray(counts)
    # Only polygons reaching behind the tangent plane need clipping (most far ones do not).
    # (a vertex a rounding error behind the plane, as on a shared edge, changes nothing measurable)
    behind = (distance < -1e-9 * np.abs(rel).max(axis=2)).any(axis=1)
    a = np.concatenate([rel, rel[:, :1]], axis=1)  # width k + 1, like the clipper's output
    new_count = counts.copy()
    if behind.any():
        clipped, clipped_count = clip_polygons(rel[behind], counts[behind], distance[behind])
        a[behind] = clipped
        new_count[behind] = clipped_count
    b = np.roll(a, -1, axis=1)
    # The closing edge of a polygon with padding runs from its last live vertex to vertex 0 through
    # the padding copies of vertex 0, so a plain roll is correct.
    cross = np.cross(a, b)
    cross_len = np.sqrt(np.einsum("mkd,mkd->mk", cross, cross))
    theta = np.arctan2(cross_len, np.einsum("mkd,mkd->mk", a, b))
    safe = np.where(cross_len > 0, cross_len, 1.0)
    n_dot_gamma = np.einsum("mkd,md->mk", cross, normals) / safe
    total = np.einsum("mk,mk->m", theta, n_dot_gamma)
    result = np.abs(total) / (2.0 * np.pi)
    result[new_count < 3] = 0.0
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
