"""Faces lying on other faces: the two halves of a zero-thickness wall (two faces back to back), an
emitting panel laid flush on the ceiling it belongs to, duplicated faces.

Layers closer than the ray offset cannot hide each other from rays (visibility.py), so they are
one place: a face side that lies against another face is closed off by it, and light the scene
sends there lands on the other face. Found with rays: a short segment through each face's centroid
along its normal, one ray offset to either side, meets any face of another patch lying there
(nearly parallel to it). A ray cannot be told to pass its own face, so the faces are split in two
by each bit of their numbers and each half is traced against the other half: any two faces differ
in some bit, so each pair is tested once at least.
"""
from __future__ import annotations

import numpy as np

from .visibility import RAY_OFFSET, Visibility

PARALLEL_COS = 0.999  # faces whose normals are within ~2.6 degrees lie in one plane (sampling.COPLANAR_COS)


def lying_on(triangles: np.ndarray, triangle_patch: np.ndarray, centres: np.ndarray, normals: np.ndarray,
             diagonal: float) -> tuple[np.ndarray, np.ndarray]:
    """For each patch (its centroid `centres` (P, 3) and unit normal `normals` (P, 3), numbered as
    `triangle_patch` numbers the (T, 3, 3) `triangles`): the patch of another face lying on it
    within RAY_OFFSET * diagonal at its centroid, or -1, and whether that face faces the same way."""
    count = len(centres)
    other = np.full(count, -1, dtype=np.int64)
    same_way = np.zeros(count, dtype=bool)
    live = np.flatnonzero(np.linalg.norm(normals, axis=1) > 0)
    if count < 2 or not len(live):
        return other, same_way
    reach = RAY_OFFSET * diagonal
    tri_normal = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    tri_normal /= np.maximum(np.linalg.norm(tri_normal, axis=1, keepdims=True), 1e-300)
    for bit in range(max(1, int(count - 1).bit_length())):
        side = (triangle_patch >> bit) & 1
        for half in (0, 1):
            traced = side != half  # trace the faces of this half against those of the other
            asking = live[((live >> bit) & 1) == half]
            asking = asking[other[asking] < 0]
            if not len(asking) or not traced.any():
                continue
            tracer = Visibility(triangles[traced], diagonal)
            start = centres[asking] - 2.0 * reach * normals[asking]
            prim, _, distance = tracer.first_hits(start, np.zeros((len(asking), 3)), normals[asking])
            past = distance - reach  # first_hits counts one ray offset more
            found = (prim >= 0) & (past >= reach) & (past <= 3.0 * reach)  # within one offset of the face
            rows = asking[found]
            hit = np.flatnonzero(traced)[prim[found]]
            facing = np.einsum("nd,nd->n", tri_normal[hit], normals[rows])
            parallel = np.abs(facing) > PARALLEL_COS
            other[rows[parallel]] = triangle_patch[hit[parallel]]
            same_way[rows[parallel]] = facing[parallel] > 0
    return other, same_way
