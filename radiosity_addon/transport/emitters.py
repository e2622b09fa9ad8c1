"""The scene's emitting faces as light sources: their polygons, mean exitance and grouping, for the
direct light of emitting surfaces (direct.emitter_irradiance) and for orientation's light test."""
from __future__ import annotations

import numpy as np

from ..elements.merging import normal_bin
from ..preparation.materials import element_colours
from ..scene import Scene, Surface
from .direct import EmitterSet
from .visibility import RAY_OFFSET

MAX_EMITTER_PATCHES = 256  # emitting faces lit one by one; beyond, in groups (direct.emitter_irradiance)


def emitter_set(scene: Scene, spacing: float) -> EmitterSet:
    """The scene's emitting faces as polygons for `direct.emitter_irradiance`, each with its mean
    exitance (an emission texture averaged over the face). Beyond MAX_EMITTER_PATCHES faces (an
    emissive sign of many triangles) they are grouped as solve elements are (a cell one spacing wide
    and the way they face), and each group shoots as one source. Points within a ray offset of an
    emitter's plane are flush with it and get none of its light (`EmitterSet.flush`)."""
    polygons, counts, exitance, sides, centres = [], [], [], [], []
    for surface in scene.surfaces:
        emits, xyz, is_tri, mean = emitting_faces(surface)
        polygons.append(xyz)
        counts.append(np.where(is_tri, 3, 4))
        centres.append(np.where(is_tri[:, None], xyz[:, :3].mean(axis=1), xyz.mean(axis=1)))
        exitance.append(mean)
        sides.append(np.full(len(emits), surface.emission_sides))
    if not polygons:
        return EmitterSet.empty()
    polygons, counts, exitance, sides, centres = (np.concatenate(x) for x in (polygons, counts, exitance, sides, centres))
    vector_area = 0.5 * np.cross(polygons, np.roll(polygons, -1, axis=1)).sum(axis=1)
    area = np.linalg.norm(vector_area, axis=1)
    keep = area > 0
    normal = vector_area[keep] / area[keep, None]
    group = None
    if keep.sum() > MAX_EMITTER_PATCHES:
        cell = np.floor((centres[keep] - centres[keep].min(axis=0)) / spacing).astype(np.int64)
        _, group = np.unique(np.column_stack([cell, normal_bin(normal)]), axis=0, return_inverse=True)
        group = group.reshape(-1)
    positions = np.concatenate([s.positions for s in scene.surfaces])
    flush = RAY_OFFSET * float(np.linalg.norm(positions.max(axis=0) - positions.min(axis=0)))
    return EmitterSet(polygons[keep], counts[keep], exitance[keep], normal, area[keep], sides[keep], group, flush)


def emitting_faces(surface: Surface) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The surface's patches that emit: their indices, (n, 4, 3) corners (a triangle's first corner
    repeated), whether each is a triangle, and (n, 3) mean exitance (an emission texture averaged
    over the face). A face whose texture is black over it emits nothing and is left out (a glTF
    emissive map lights a few faces of a mesh whose every face has the emissive factor)."""
    emits = np.flatnonzero(surface.emission.max(axis=1) > 0)
    corners = surface.patch_corners[emits]
    is_tri = corners[:, 3] < 0
    xyz = surface.positions[np.where(is_tri[:, None], np.concatenate([corners[:, :3], corners[:, :1]], axis=1), corners)]
    mean = surface.emission[emits].copy()
    textured = surface.emission_texture[emits] >= 0
    if textured.any():
        mean[textured] = _mean_over_faces(surface, emits[textured], xyz[textured], is_tri[textured])
    lit = mean.max(axis=1) > 0
    return emits[lit], xyz[lit], is_tri[lit], mean[lit]


def _mean_over_faces(surface, patches: np.ndarray, corners: np.ndarray, is_tri: np.ndarray) -> np.ndarray:
    """(n, 3) mean emission over each face, from its texture at 16 points (a 4 x 4 grid of its
    triangle or quad)."""
    t = (np.arange(4) + 0.5) / 4
    u, v = (g.ravel() for g in np.meshgrid(t, t))
    quad_points = (((1 - u) * (1 - v))[None, :, None] * corners[:, None, 0] + (u * (1 - v))[None, :, None] * corners[:, None, 1]
                   + (u * v)[None, :, None] * corners[:, None, 2] + ((1 - u) * v)[None, :, None] * corners[:, None, 3])
    fold = u + v > 1  # triangles: fold the square onto the triangle (0, 1, 2)
    a, b = np.where(fold, 1 - v, u), np.where(fold, 1 - u, v)
    tri_points = corners[:, None, 0] + a[None, :, None] * (corners[:, None, 1] - corners[:, None, 0]) + b[None, :, None] * (corners[:, None, 2] - corners[:, None, 0])
    points = np.where(is_tri[:, None, None], tri_points, quad_points)
    _, emission = element_colours(surface, np.repeat(patches, 16), points.reshape(-1, 3))
    return emission.reshape(len(patches), 16, 3).mean(axis=1)
