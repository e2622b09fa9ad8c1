"""Small vectorised geometry: triangle areas and normals, polygon clipping and areas."""
from __future__ import annotations

import numpy as np


def triangle_normals(tri: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T, 3, 3) corners -> (T, 3) unit normals (zero for degenerate triangles) and (T,) areas."""
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(cross, axis=1)
    safe = np.where(length > 0, length, 1.0)
    return cross / safe[:, None], 0.5 * length


def tangent_frame(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors perpendicular to each unit `axis` (shape (..., 3)) and to each other."""
    axis = np.asarray(axis, dtype=np.float64)
    helper = np.where(np.abs(axis[..., :1]) < 0.9, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    return u, np.cross(axis, u)


def clip_polygons(poly: np.ndarray, count: np.ndarray, signed_distance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sutherland-Hodgman clip of many polygons against one half-space each, keeping distance >= 0.

    poly: (M, K, D) vertices, the first count[m] of each row in order; signed_distance: (M, K) of each
    vertex. Returns (M, K + 1, D) polygons and their new counts; unused slots repeat vertex 0, which
    adds nothing to areas or contour integrals.
    """
    m, k, d = poly.shape
    slot = np.arange(k)
    live = slot[None, :] < count[:, None]
    nxt = (slot[None, :] + 1) % np.maximum(count, 1)[:, None]
    d_here = signed_distance
    d_next = np.take_along_axis(signed_distance, nxt, axis=1)
    v_next = np.take_along_axis(poly, nxt[..., None], axis=1)
    inside = d_here >= 0
    crosses = live & (inside != (d_next >= 0))
    denom = np.where(crosses, d_here - d_next, 1.0)
    t = np.where(crosses, d_here / denom, 0.0)
    cut = poly + t[..., None] * (v_next - poly)
    # Two output slots per edge: the vertex if inside, then the crossing point if the edge crosses.
    out = np.stack([poly, cut], axis=2).reshape(m, 2 * k, d)  # d, not -1, which cannot be inferred when m = 0
    valid = np.stack([live & inside, crosses], axis=2).reshape(m, 2 * k)
    order = np.argsort(~valid, axis=1, kind="stable")
    out = np.take_along_axis(out, order[..., None], axis=1)
    new_count = valid.sum(axis=1)
    width = min(2 * k, k + 1)
    out = out[:, :width]
    filler = out[:, :1]
    unused = np.arange(width)[None, :] >= new_count[:, None]
    out = np.where(unused[..., None], filler, out)
    return out, new_count


def polygon_area_3d(poly: np.ndarray) -> np.ndarray:
    """(M, K, 3) closed polygons (padding repeats vertex 0) -> (M,) areas, assuming planarity."""
    rolled = np.roll(poly, -1, axis=1)
    return 0.5 * np.linalg.norm(np.cross(poly, rolled).sum(axis=1), axis=1)


def polygon_area_2d(poly: np.ndarray) -> np.ndarray:
    """(M, K, 2) closed polygons -> (M,) signed areas (counter-clockwise positive)."""
    x, y = poly[..., 0], poly[..., 1]
    return 0.5 * (x * np.roll(y, -1, axis=1) - np.roll(x, -1, axis=1) * y).sum(axis=1)


def polygon_centroid_3d(poly: np.ndarray) -> np.ndarray:
    """(M, K, 3) planar polygons (padding repeats vertex 0) -> (M, 3) area centroids; the vertex
    mean where a polygon has no area."""
    a = poly[:, :1]
    b = poly[:, 1:-1]
    c = poly[:, 2:]
    weight = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=2)  # (M, K - 2) fan triangle areas
    centres = (a + b + c) / 3.0
    total = weight.sum(axis=1)
    safe = np.where(total > 0, total, 1.0)
    centroid = np.einsum("mk,mkd->md", weight, centres) / safe[:, None]
    return np.where((total > 0)[:, None], centroid, poly.mean(axis=1))


def connected_components(count: int, links: np.ndarray) -> np.ndarray:
    """(count,) the connected components of `count` nodes joined by (L, 2) links, numbered 0..K-1:
    each node hooks onto the smallest label among its links, and the labels are then followed to
    their roots (pointer jumping), until nothing changes."""
    label = np.arange(count)
    links = np.asarray(links, dtype=np.int64).reshape(-1, 2)
    while len(links):
        low, high = label[links[:, 0]], label[links[:, 1]]
        differ = low != high
        if not differ.any():
            break
        links = links[differ]
        low, high = np.minimum(low[differ], high[differ]), np.maximum(low[differ], high[differ])
        np.minimum.at(label, high, low)  # roots hook onto smaller roots
        while True:
            jumped = label[label]
            if np.array_equal(jumped, label):
                break
            label = jumped
    return np.unique(label, return_inverse=True)[1].reshape(-1)
