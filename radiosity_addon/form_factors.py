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
    clipped, new_count = clip_polygons(rel, np.asarray(counts), distance)
    a = clipped
    b = np.roll(clipped, -1, axis=1)
    # The closing edge of a polygon with padding runs from its last live vertex to vertex 0 through
    # the padding copies of vertex 0, so a plain roll is correct.
    cross = np.cross(a, b)
    cross_len = np.linalg.norm(cross, axis=2)
    theta = np.arctan2(cross_len, np.einsum("mkd,mkd->mk", a, b))
    safe = np.where(cross_len > 0, cross_len, 1.0)
    n_dot_gamma = np.einsum("mkd,md->mk", cross, normals) / safe
    total = (theta * n_dot_gamma).sum(axis=1)
    result = np.abs(total) / (2.0 * np.pi)
    result[new_count < 3] = 0.0
    return result
