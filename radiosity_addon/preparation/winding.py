"""The consistently wound parts of a surface, and which of them are closed.

Two patches sharing an edge are wound consistently when they run along it in opposite directions;
a part is a connected set of patches joined by such edges. A part with no open edge (every edge of
its patches joined to another patch of the part) is closed: it bounds a solid, or a room, with its
fronts all on one side. Corners at one place are one vertex (imported meshes split vertices along
UV seams and hard edges).

An edge shared by more than two patches (two rooms whose wall is two back-to-back faces on the
same corners, boxes touching along an edge) joins each patch to the one beside it around the edge
on its front side: the patches are sorted by the angle at which they leave the edge, and a patch
whose front looks into the wedge towards the next one is joined to it if that one's front looks
back into the same wedge. Two patches leaving at the same angle (back-to-back faces) are ordered so
that each closes the wedge its front looks into, so each room of the two keeps its own wall. (Two
solids wound outwards that touch along an edge become one closed part through the space between
them: still closed, still consistently wound.)
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import connected_components, tangent_frame
from ..scene import Surface

WELD = 1e-7  # corners this close, relative to their surface's size, are one vertex
SAME_ANGLE = 1e-9  # radians: patches leaving an edge this close in angle leave it together


@dataclass
class Parts:
    """part: (P,) the part of each patch, numbered 0..K-1; closed: (K,) whether each part is closed;
    pieces: (P,) where some edge is shared by more than two patches, the pieces the surface falls
    into when it is cut there (patches joined by edges of two, wound either way, and around those
    edges as the parts are), else None: a lightmap chart must not run across such an edge, where a
    wall stands on a floor or two rooms meet (atlas.py)."""

    part: np.ndarray
    closed: np.ndarray
    pieces: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.closed)


def welded_corners(surface: Surface) -> np.ndarray:
    """(P, 4) patch corners with corners at one place (within WELD of the surface's size) made one
    vertex; a triangle's slot 3 stays -1."""
    extent = float(np.ptp(surface.positions, axis=0).max()) if len(surface.positions) else 1.0
    grid = np.rint(surface.positions / (WELD * max(extent, 1e-300))).astype(np.int64)
    order = np.lexsort(grid.T[::-1])
    step = np.concatenate([[True], (np.diff(grid[order], axis=0) != 0).any(axis=1)]) if len(grid) else np.zeros(0, dtype=bool)
    welded = np.empty(len(grid), dtype=np.int64)
    welded[order] = np.cumsum(step) - 1
    return np.where(surface.patch_corners >= 0, welded[np.maximum(surface.patch_corners, 0)], -1)


def wound_parts(surface: Surface) -> Parts:
    """The surface's consistently wound parts (module docstring)."""
    corners = welded_corners(surface)
    count = len(corners)
    size = np.where(corners[:, 3] >= 0, 4, 3)
    slot = np.arange(4)
    live = slot[None, :] < size[:, None]
    following = np.where(slot[None, :] + 1 < size[:, None], np.roll(corners, -1, axis=1), corners[:, :1])
    face = np.broadcast_to(np.arange(count)[:, None], (count, 4))[live]
    a, b = corners[live], following[live]
    real = a != b  # an edge collapsed by the weld is no edge
    face, a, b = face[real], a[real], b[real]
    forward = a < b  # runs from its lower vertex to its higher one
    low, high = np.minimum(a, b), np.maximum(a, b)
    key = low * (int(corners.max(initial=0)) + 2) + high
    order = np.lexsort((face, key))
    key, face, forward, low, high = key[order], face[order], forward[order], low[order], high[order]
    _, start, uses = np.unique(key, return_index=True, return_counts=True)
    # Edges of two patches: joined when wound consistently.
    two = start[uses == 2]
    consistent = forward[two] != forward[two + 1]
    joined = np.stack([two[consistent], two[consistent] + 1], axis=1)
    # Edges of more: each patch joined to its neighbour on its front side around the edge.
    many = np.flatnonzero(uses > 2)
    around = (_around_edges(surface, corners, face, forward, low, high, start[many], uses[many]) if len(many)
              else np.zeros((0, 2), dtype=np.int64))
    joined = np.concatenate([joined, around])
    paired_uses = np.zeros(len(face), dtype=bool)
    paired_uses[joined.reshape(-1)] = True
    part = connected_components(count, face[joined])
    open_edges = np.bincount(part[face[~paired_uses]], minlength=int(part.max(initial=-1)) + 1)
    pieces = connected_components(count, face[np.concatenate([np.stack([two, two + 1], axis=1), around])]) if len(many) else None
    return Parts(part, open_edges == 0, pieces)


def _around_edges(surface: Surface, corners: np.ndarray, face: np.ndarray, forward: np.ndarray, low: np.ndarray,
                  high: np.ndarray, start: np.ndarray, uses: np.ndarray) -> np.ndarray:
    """(J, 2) rows of the edge uses (sorted by edge) joined around edges used by more than two
    patches (`start`, `uses`: each such edge's first row and its number of uses)."""
    rows = np.repeat(start, uses) + np.arange(int(uses.sum())) - np.repeat(np.cumsum(uses) - uses, uses)
    edge = np.repeat(np.arange(len(start)), uses)
    # Any vertex carrying each welded corner gives the edge's ends.
    vertex = np.zeros(int(corners.max()) + 1, dtype=np.int64)
    live = surface.patch_corners >= 0
    vertex[corners[live]] = surface.patch_corners[live]
    p0, p1 = surface.positions[vertex[low[rows]]], surface.positions[vertex[high[rows]]]
    axis = p1 - p0
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    patch = face[rows]
    idx = surface.patch_corners[patch]
    tri = idx[:, 3] < 0
    xyz = surface.positions[np.where(idx < 0, idx[:, :1], idx)]
    centre = np.where(tri[:, None], xyz[:, :3].mean(axis=1), xyz.mean(axis=1))
    leaving = centre - p0
    leaving -= np.einsum("nd,nd->n", leaving, axis)[:, None] * axis
    u, v = tangent_frame(axis)  # the same frame for every use of an edge: its ends are the same
    angle = np.arctan2(np.einsum("nd,nd->n", leaving, v), np.einsum("nd,nd->n", leaving, u))
    # A patch running along the edge's axis faces towards increasing angle (its normal is the axis
    # times the direction it leaves in); it is joined to the next patch round if that one runs against it.
    by_angle = np.lexsort((angle, edge))
    step = np.diff(angle[by_angle]) > SAME_ANGLE
    tie = np.concatenate([[0], np.cumsum(step | (np.diff(edge[by_angle]) != 0))])
    tied = np.empty(len(rows), dtype=np.int64)
    tied[by_angle] = tie
    ring = np.lexsort((forward[rows], tied))  # at one angle, the patch closing the wedge below comes first
    ring_edge = edge[ring]
    first = np.searchsorted(ring_edge, ring_edge)
    last = np.searchsorted(ring_edge, ring_edge, side="right") - 1
    position = np.arange(len(ring))
    after = ring[np.where(position == last, first, position + 1)]
    join = forward[rows[ring]] & ~forward[rows[after]]
    return np.stack([rows[ring[join]], rows[after[join]]], axis=1)
